"""The fused numba state read (interprior.sim._fused_state) equals HoiVecEnv.read_state's torch path.

Random backend-like MuJoCo arrays (bodies inside the object, inside the SDF grid box but outside the object, beyond
the grid box, on its corners), hand-computed values (origin velocities, SDF of a box, contact flags), the real
C-backend env over steps and resets for the SMPL-X humanoid and the G1, states kept across steps, NaN positions,
the fallbacks and the index/shape checks.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
import torch

from interprior.geometry import rotations as R
from interprior.sim import observations as O
from interprior.sim.control import action_map_for
from interprior.sim.env import EnvConfig, HoiVecEnv
from interprior.sim.reset import MotionLibrary
from interprior.sim.scene import BoxObject, build_embodiment_scene
from interprior.sim.state import HoiState

pytest.importorskip("numba")

from interprior.sim._fused_state import FusedStateReader  # noqa: E402

ATOL, RTOL = 1e-5, 1e-6  # float32 inputs combined in float32: a few ulps of |v| (cvel up to ~60 m/s after resets)
HALF = 0.2  # the G1 scene's box half extent (m); BoxObject grids have PAD = 0.1 m padding around the box
PAD = 0.1


@pytest.fixture(scope="module")
def g1_env():
    from tests.test_sim_env import g1_reference

    scene = build_embodiment_scene("g1_39", BoxObject((HALF, HALF, HALF)))
    lib = MotionLibrary.from_sequences([g1_reference(scene, 12)], scene, "hinge")
    return HoiVecEnv(scene, lib, EnvConfig(num_envs=6, nthread=1, seed=3),
                     action_map_for(scene, "joint", offset=lib.qpos[0, scene.actuator_qpos_adr]))


@pytest.fixture(scope="module")
def humanoid_env():
    from interprior.procedural import walk_and_lift

    seq, mesh, _ = walk_and_lift()
    half = tuple(float(x) for x in (mesh.vertices.max(0) - mesh.vertices.min(0)) / 2)
    scene = build_embodiment_scene("smplx_humanoid", BoxObject(half))
    lib = MotionLibrary.from_sequences([seq], scene, "body_quat")
    return HoiVecEnv(scene, lib, EnvConfig(num_envs=5, nthread=1, seed=1), action_map_for(scene, "joint"))


def assert_states_close(a: HoiState, b: HoiState, atol=ATOL, rtol=RTOL) -> None:
    for f in fields(HoiState):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.shape == y.shape and x.dtype == y.dtype == torch.float32, f.name
        torch.testing.assert_close(x, y, atol=atol, rtol=rtol, equal_nan=True, msg=lambda m, n=f.name: f"{n}: {m}")


def fake_fields(env: HoiVecEnv, n: int, seed: int = 0) -> tuple[dict, np.ndarray]:
    """Random float64 backend arrays shaped like MjData's, read-only like MuJoCo's batch views.

    Body origins are placed at object-frame points of three kinds (by body index mod 3): inside the box, inside the
    grid box but outside the object, and up to 1 m out (mostly beyond the grid box).  Env 0 has the object at the
    origin with the identity rotation and bodies 0..2 on the grid's upper corner, lower corner and a face.
    Returns (fields, object-frame points (n, B, 3))."""
    rng = np.random.default_rng(seed)
    sc, m = env.scene, env.scene.model
    nb, nbody = sc.num_bodies, m.nbody
    unit = lambda *s: R.quat_normalize(rng.normal(size=(*s, 4)))  # noqa: E731
    xpos, xquat = rng.normal(size=(n, nbody, 3)), unit(n, nbody)
    cvel, com = 3.0 * rng.normal(size=(n, nbody, 6)), xpos + 0.3 * rng.normal(size=(n, nbody, 3))
    sensor = rng.normal(size=(n, m.nsensordata))
    oid, bids = sc.object_body_id, np.asarray(sc.body_ids)
    hi = np.asarray(sc.sdf.upper, dtype=np.float64)  # grid box half extents (the box grid is centred)
    scale = np.stack([0.95 * (hi - PAD), 0.97 * hi, np.ones(3)])[np.arange(nb) % 3]  # (B, 3)
    local = rng.uniform(-1, 1, (n, nb, 3)) * scale[None]
    xpos[0, oid], xquat[0, oid] = 0.0, [1.0, 0.0, 0.0, 0.0]
    local[0, :3] = [hi, -hi, [hi[0], 0.0, 0.25 * (hi[2] - PAD)]]
    xpos[:, bids] = xpos[:, oid, None] + R.quat_rotate(np.repeat(xquat[:, oid, None], nb, 1), local)
    f = {"xpos": xpos, "xquat": xquat, "cvel": cvel, "subtree_com": com, "sensordata": sensor}
    for a in f.values():
        a.setflags(write=False)
    return f, local


@pytest.mark.parametrize("which", ["g1_env", "humanoid_env"])
def test_fused_read_equals_torch_on_random_backend_arrays(which, request, monkeypatch):
    env = request.getfixturevalue(which)
    assert env._fused_read is not None  # the env's default read is the fused one here
    for n, seed in ((env.num_envs, 0), (env.num_envs, 1)):
        f, local = fake_fields(env, n, seed)
        monkeypatch.setattr(env.backend, "fields", lambda f=f: f)
        fused, ref = env.read_state(), env.read_state(fused=False)
        assert_states_close(fused, ref)
        # the three kinds of points were all there: inside the object, between object and grid edge, beyond
        inside_grid = np.all(np.abs(local) <= np.asarray(env.scene.sdf.upper), -1)
        assert (ref.body_obj_dist < 0).any() and ((ref.body_obj_dist > 0) & torch.from_numpy(inside_grid)).any()
        assert (~inside_grid).sum() > 10
    # the grid-corner / face points of env 0 (identity object pose): exact box distances (PAD off each face)
    torch.testing.assert_close(fused.body_obj_dist[0, :3], torch.tensor([PAD * 3 ** 0.5, PAD * 3 ** 0.5, PAD]),
                               atol=1e-3, rtol=0)
    torch.testing.assert_close(fused.body_obj_vec[0, 2], torch.tensor([-PAD, 0.0, 0.0]), atol=1e-3, rtol=0)


def test_hand_computed_state(g1_env, monkeypatch):
    """One env: object at (1, 2, 0.5) turned 90 deg about +z; velocities, contacts and box distances by hand."""
    env, sc = g1_env, g1_env.scene
    m, n = sc.model, g1_env.num_envs
    f = {k: np.zeros((n, m.nbody, w)) for k, w in (("xpos", 3), ("cvel", 6), ("subtree_com", 3))}
    f["xquat"] = np.tile([1.0, 0.0, 0.0, 0.0], (n, m.nbody, 1))
    f["sensordata"] = np.zeros((n, m.nsensordata))
    oid, b = sc.object_body_id, np.asarray(sc.body_ids)
    qz = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # object local x -> world y
    f["xpos"][:, oid], f["xquat"][:, oid] = [1.0, 2.0, 0.5], qz
    # body 0: 0.5 m above the object's centre (0.3 m above its top face; beyond the grid box)
    # body 1: 0.5 m along the object's local x (= world +y); body 2: 0.1 m below the top face (inside)
    f["xpos"][:, b[0]] = [1.0, 2.0, 1.0]
    f["xpos"][:, b[1]] = [1.0, 2.5, 0.5]
    f["xpos"][:, b[2]] = [1.0, 2.0, 0.6]
    # body 3 spins at 1 rad/s about +z around its subtree CoM 1 m behind it (-x), CoM at rest: origin moves +y
    root3 = m.body_rootid[b[3]]
    f["xpos"][:, b[3]] = f["subtree_com"][:, root3] + [1.0, 0.0, 0.0]
    f["cvel"][:, b[3]] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    f["sensordata"][:, sc.contact_adr[[0, 2]]] = [2.5, -1.0]  # force > 0 -> contact; body 2 not (<= 0)
    monkeypatch.setattr(env.backend, "fields", lambda: f)
    st = env.read_state()
    assert_states_close(st, env.read_state(fused=False))
    torch.testing.assert_close(st.body_obj_dist[:, :3], torch.tensor([0.3, 0.3, -0.1]).expand(n, 3), atol=1e-3, rtol=0)
    want_vec = torch.tensor([[0.0, 0.0, -0.3], [0.0, -0.3, 0.0], [0.0, 0.0, 0.1]])
    torch.testing.assert_close(st.body_obj_vec[:, :3], want_vec.expand(n, 3, 3), atol=1e-3, rtol=0)
    torch.testing.assert_close(st.body_lin_vel[:, 3], torch.tensor([0.0, 1.0, 0.0]).expand(n, 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(st.body_ang_vel[:, 3], torch.tensor([0.0, 0.0, 1.0]).expand(n, 3))
    assert torch.equal(st.contact[:, :3], torch.tensor([1.0, 0.0, 0.0]).expand(n, 3))
    torch.testing.assert_close(st.obj_quat, torch.tensor(qz, dtype=torch.float32).expand(n, 4))


@pytest.mark.parametrize("which", ["g1_env", "humanoid_env"])
def test_env_steps_fused_read_equals_torch(which, request):
    """The real C-backend env over steps and the resets of the end of the clip: fused read == torch read, and
    states kept across steps are not overwritten (each read returns new arrays)."""
    env = request.getfixturevalue(which)
    env.reset(seed=0)
    kept, copies = [], []
    lib, act = env.lib, env.scene.actuator_qpos_adr
    for _ in range(14 if which == "g1_env" else 4):
        s = env.read_state()
        assert_states_close(s, env.read_state(fused=False))
        assert_states_close(env._state, env.read_state(fused=False))  # what step() stored
        kept.append(s)
        copies.append(s.clone())
        idx = lib.global_index(env.seq, env.t + 1).numpy()
        env.step(torch.as_tensor(lib.qpos[idx][:, act], dtype=torch.float32))
    for s, c in zip(kept, copies, strict=True):
        assert_states_close(s, c, atol=0, rtol=0)
    assert not torch.equal(kept[0].body_pos, kept[-1].body_pos)


def test_nan_positions_give_nan_interaction_terms(g1_env, monkeypatch):
    f, _ = fake_fields(g1_env, 3, seed=4)
    f = {k: v.copy() for k, v in f.items()}
    f["xpos"][1, g1_env.scene.body_ids[5]] = np.nan
    monkeypatch.setattr(g1_env.backend, "fields", lambda: f)
    st = g1_env.read_state()
    assert torch.isnan(st.body_obj_dist[1, 5]) and torch.isnan(st.body_obj_vec[1, 5]).all()
    assert torch.isfinite(st.body_obj_dist[[0, 2]]).all() and torch.isfinite(st.body_obj_dist[1, :5]).all()


def test_fallbacks(g1_env, monkeypatch):
    sc = g1_env.scene
    reader = g1_env._fused_read
    f, _ = fake_fields(g1_env, 2)
    # torch tensors (the Warp backend's fields) or float32 arrays: the reader declines, read_state uses torch
    assert reader({k: torch.from_numpy(v.copy()) for k, v in f.items()}) is None
    assert reader({k: v.astype(np.float32) for k, v in f.items()}) is None
    monkeypatch.setattr(g1_env.backend, "fields", lambda: {k: torch.from_numpy(v.copy()) for k, v in f.items()})
    ref = g1_env.read_state(fused=False)
    assert_states_close(g1_env.read_state(), ref)
    # no numba / INTERPRIOR_SIM_FUSED=0: the env is built without the fused reader and reads with torch
    monkeypatch.setattr(O, "_FUSED", False)
    env = HoiVecEnv(sc, g1_env.lib, EnvConfig(num_envs=2, nthread=1))
    assert env._fused_read is None
    monkeypatch.setattr(env.backend, "fields", lambda: f)
    assert_states_close(env.read_state(), ref)


def test_bad_tables_and_shapes_raise(g1_env):
    sc, m = g1_env.scene, g1_env.scene.model
    read = list(sc.body_ids) + [sc.object_body_id]
    args = (read, m.body_rootid[read], sc.num_bodies, m.nbody, m.nsensordata)
    with pytest.raises(IndexError, match="read_ids"):
        FusedStateReader(read[:-1] + [m.nbody], *args[1:])
    with pytest.raises(IndexError, match="contact_adr"):
        FusedStateReader(*args, np.full(sc.num_bodies, m.nsensordata))
    with pytest.raises(ValueError, match="contact_adr"):
        FusedStateReader(*args, sc.contact_adr[:-1])
    with pytest.raises(ValueError, match="read_ids"):
        FusedStateReader(read[:-1], m.body_rootid[read[:-1]], *args[2:])
    reader = FusedStateReader(*args, sc.contact_adr, sc.sdf)
    f, _ = fake_fields(g1_env, 2)
    with pytest.raises(ValueError, match="xquat"):
        reader({**f, "xquat": f["xquat"][:, :-1]})
    with pytest.raises(ValueError, match="sensordata"):
        reader({**f, "sensordata": f["sensordata"][:, :3]})
    assert_states_close(reader(f), FusedStateReader(*args, sc.contact_adr, sc.sdf.to("cpu"))(f), atol=0, rtol=0)


# ------------------------------------------------------------------------ tracking errors (rewards.py)
def random_pair(n: int, b: int, seed: int) -> tuple[HoiState, HoiState]:
    from tests.test_sim_fused import random_state

    g = torch.Generator().manual_seed(seed)
    return random_state((n,), b, g), random_state((n,), b, g)


@pytest.mark.parametrize("b", [52, 39])
def test_fused_tracking_errors_equal_torch(b):
    from interprior.sim import rewards as RW

    sim, ref = random_pair(33, b, seed=b)
    ref.body_quat[:3] = -sim.body_quat[:3]  # q and -q: the same rotation (angle 0)
    ref.obj_quat[3] = sim.obj_quat[3]
    fused, torch_ = RW.tracking_errors(sim, ref), RW.tracking_errors(sim, ref, fused=False)
    assert fused.keys() == torch_.keys()
    for k in torch_:
        assert fused[k].shape == (33,) and fused[k].dtype == torch.float32, k
        torch.testing.assert_close(fused[k], torch_[k], atol=1e-5, rtol=1e-5, msg=lambda m, k=k: f"{k}: {m}")
    assert fused["body_rot"][:3].abs().max() < 1e-10 and fused["obj_rot"][3] < 1e-10
    # hand-computed: every body turned by 0.5 rad about a random axis and moved 0.1 m -> 0.25 rad^2, 0.01 m^2
    axis = torch.nn.functional.normalize(torch.randn(33, b, 3, generator=torch.Generator().manual_seed(0)), dim=-1)
    ref2 = sim.clone()
    ref2.body_quat = R.quat_mul(sim.body_quat, R.axis_angle_to_quat(0.5 * axis))
    ref2.body_pos = sim.body_pos + 0.1 * axis
    e = RW.tracking_errors(sim, ref2)
    torch.testing.assert_close(e["body_rot"], torch.full((33,), 0.25), atol=2e-6, rtol=0)
    torch.testing.assert_close(e["body_pos"], torch.full((33,), 0.01), atol=1e-7, rtol=0)
    torch.testing.assert_close(e["key_body_pos"], torch.full((33,), 0.1), atol=1e-6, rtol=0)
    assert e["obj_pos"].abs().max() == 0 and e["interaction"].abs().max() == 0


def test_fused_tracking_errors_fallbacks_and_shapes(monkeypatch):
    from interprior.sim import rewards as RW

    sim, ref = random_pair(4, 39, seed=7)
    want = RW.tracking_errors(sim, ref, fused=False)
    assert RW.tracking_errors(sim.to(torch.float64), ref.to(torch.float64))["body_rot"].dtype == torch.float64
    monkeypatch.setattr(O, "_FUSED", False)
    torch.testing.assert_close(RW.tracking_errors(sim, ref)["body_rot"], want["body_rot"])
    monkeypatch.undo()
    sim.body_pos.requires_grad_(True)
    assert RW.tracking_errors(sim, ref)["body_pos"].requires_grad  # autograd takes the torch path
    # states of different leading shapes (broadcasting a single reference) take the torch code too
    sim = sim.map(torch.Tensor.detach)
    one = ref.index(slice(0, 1))
    torch.testing.assert_close(RW.tracking_errors(sim, one)["body_rot"],
                               RW.tracking_errors(sim, one.map(lambda t: t.expand(4, *t.shape[1:])))["body_rot"])


def test_env_rewards_with_fused_tracking_equal_torch(g1_env, monkeypatch):
    """The env's reward terms (expert reward) and terminations with the fused kernels equal the torch path's."""
    from interprior.sim import rewards as RW

    env = g1_env
    env.reset(seed=5)
    env.step(torch.zeros(env.num_envs, env.num_actions))
    st = env.read_state()
    f = env.backend.fields()
    tq = torch.as_tensor(f["qfrc_actuator"][:, env._act_dof], dtype=torch.float32)
    qv = torch.as_tensor(f["qvel"][:, env._act_dof], dtype=torch.float32)
    missing = env.missing.clone()
    rew_f, term_f, parts_f = env._rewards(st, tq, qv)
    env.missing = missing
    import interprior.sim.env as E

    orig, orig_term = RW.tracking_reward, E.compute_terminations
    monkeypatch.setattr(RW, "tracking_reward", lambda *a, **k: orig(*a, **k, fused=False))
    monkeypatch.setattr(E, "compute_terminations", lambda *a, **k: orig_term(*a, **k, fused=False))
    rew_t, term_t, parts_t = env._rewards(st, tq, qv)
    torch.testing.assert_close(rew_f, rew_t, atol=1e-5, rtol=1e-5)
    assert all(torch.equal(term_f[k], term_t[k]) for k in term_t)
    for k in parts_t:
        torch.testing.assert_close(parts_f[k], parts_t[k], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("b", [52, 39])
def test_fused_termination_distances_equal_torch(b):
    from interprior.sim import terminations as T
    from interprior.sim.state import vec_norm

    sim, ref = random_pair(40, b, seed=b + 1)
    ref.body_pos = sim.body_pos + 0.3 * torch.randn(sim.body_pos.shape, generator=torch.Generator().manual_seed(2))
    ref.obj_pos = sim.obj_pos + 0.5 * torch.randn(sim.obj_pos.shape, generator=torch.Generator().manual_seed(3))
    key = torch.rand(b, generator=torch.Generator().manual_seed(4)) < 0.4
    fe = T._fused_errors(sim, ref, key)
    kb = key.float()
    want = [(vec_norm(sim.body_pos - ref.body_pos) * kb).sum(-1) / kb.sum(), vec_norm(sim.obj_pos - ref.obj_pos),
            vec_norm(sim.body_obj_vec).mean(-1), vec_norm(ref.body_obj_vec).mean(-1)]
    for got, w in zip(fe[:4], want, strict=True):
        torch.testing.assert_close(got, w, atol=1e-5, rtol=1e-5)
    # the flags and the counter through compute_terminations, with thresholds that split the batch
    g = torch.Generator().manual_seed(5)
    labels = torch.randint(-1, 2, (40, b), generator=g).float()
    hands = torch.zeros(2, b, dtype=torch.bool)
    hands[0, :4], hands[1, 4:8] = True, True
    counter = torch.randint(0, 12, (40,), generator=g)
    split = lambda x: float(x.sort().values[19:21].mean())  # noqa: E731 - between two values: no ulp ties
    cfg = T.TerminationConfig(fall_height=split(sim.body_pos[:, 0, 2]), max_body_error=split(want[0]),
                              max_object_error=split(want[1]), max_interaction_ratio=split(want[2] / want[3]))
    out_f, cnt_f = T.compute_terminations(sim, ref, labels, hands, key, counter, cfg)
    out_t, cnt_t = T.compute_terminations(sim, ref, labels, hands, key, counter, cfg, fused=False)
    assert torch.equal(cnt_f, cnt_t)
    for k in out_t:
        assert torch.equal(out_f[k], out_t[k]), k
    assert all(0 < int(out_t[k].sum()) < 40 for k in ("fall", "body", "object", "interaction"))
    # all keys off: no division by zero (the torch code clamps the count to 1)
    none = torch.zeros(b, dtype=torch.bool)
    assert torch.equal(T._fused_errors(sim, ref, none)[0], torch.zeros(40))
    assert T._fused_errors(sim, ref, key[:-1]) is None  # a mask of another embodiment: the torch code decides


def library_case(n: int, b: int, frames: int, seed: int):
    """Simulated states (n,), a reference library (frames,) with labels (frames, B) and each env's frame (n,)."""
    from tests.test_sim_fused import random_state

    g = torch.Generator().manual_seed(seed)
    sim, lib = random_state((n,), b, g), random_state((frames,), b, g)
    ridx = torch.randint(0, frames, (n,), generator=g)
    lib.body_pos[ridx] = sim.body_pos + 0.2 * torch.randn(sim.body_pos.shape, generator=g)  # errors near thresholds
    labels = torch.randint(-1, 2, (frames, b), generator=g).float()
    return sim, lib, labels, ridx


@pytest.mark.parametrize("b", [52, 39])
def test_fused_rewards_read_the_library_by_index(b):
    """tracking_reward / tracking_errors / compute_terminations with ``ref_index``: the kernels read library frames in
    place and equal the torch code on the gathered reference (contact errors and hand criteria included)."""
    from interprior.sim import rewards as RW
    from interprior.sim import terminations as T

    sim, lib, labels, ridx = library_case(29, b, 60, seed=b)
    sim.contact[:5] = 0.0  # envs whose hands touch nothing: missing hand contacts where the reference has one
    ref, lab = lib.index(ridx), labels[ridx]
    hand = torch.zeros(b, dtype=torch.bool)
    hand[:6] = True
    hands = torch.zeros(2, b, dtype=torch.bool)
    hands[0, :3], hands[1, 3:6] = True, True
    want = RW.tracking_reward(sim, ref, lab, hand, fused=False)
    for got in (RW.tracking_reward(sim, lib, labels, hand, ref_index=ridx), RW.tracking_reward(sim, ref, lab, hand),
                RW.tracking_reward(sim, lib, labels, hand, ref_index=ridx, fused=False)):
        for k in want:
            torch.testing.assert_close(got[k], want[k], atol=1e-6, rtol=1e-5, msg=lambda m, k=k: f"{k}: {m}")
    e_t = RW.tracking_errors(sim, ref, fused=False)
    e_f = RW.tracking_errors(sim, lib, ref_index=ridx)
    assert e_f.keys() == e_t.keys()
    for k in e_t:
        torch.testing.assert_close(e_f[k], e_t[k], atol=1e-5, rtol=1e-5)
    c = RW.contact_errors(sim.contact, lab, hand)  # the fused contact-graph errors are exact (sums of 0/1 terms)
    got = RW._fused_tracking(sim, lib, ridx, labels, hand)
    for k in ("hand", "other", "all"):
        assert torch.equal(got["contact_" + k], c[k]), k
    key = torch.rand(b, generator=torch.Generator().manual_seed(1)) < 0.5
    counter = torch.randint(0, 12, (29,), generator=torch.Generator().manual_seed(2))
    cfg = T.TerminationConfig(max_body_error=0.3, max_interaction_ratio=1.0, max_missing_hand_contact=5)
    out_t, cnt_t = T.compute_terminations(sim, ref, lab, hands, key, counter, cfg, fused=False)
    out_f, cnt_f = T.compute_terminations(sim, lib, labels, hands, key, counter, cfg, ref_index=ridx)
    assert torch.equal(cnt_f, cnt_t)
    for k in out_t:
        assert torch.equal(out_f[k], out_t[k]), k
    assert 0 < int(T.missing_hand_contact(sim.contact, lab, hands).sum()) < 29  # the case has both outcomes
    assert 0 < int(out_t["body"].sum()) < 29


def test_fused_reward_hand_computed_contact_errors_and_bounds():
    """Hand-computed contact errors through the fused kernel, and out-of-range frames raise (no wild reads)."""
    from interprior.sim import rewards as RW
    from interprior.sim import terminations as T

    sim, lib, labels, ridx = library_case(2, 4, 3, seed=0)
    labels[:] = torch.tensor([1.0, -1.0, 0.0, 1.0])  # body 2 unknown
    sim.contact[:] = torch.tensor([[1.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    hand = torch.tensor([True, True, False, False])
    got = RW._fused_tracking(sim, lib, ridx, labels, hand)
    # env 0: hand errors |1-1|, |1-0| -> 1/2; other: body 3 |0-1| -> 1/1; all 2/3.  env 1: 1/2, 1/1, 2/3
    torch.testing.assert_close(got["contact_hand"], torch.tensor([0.5, 0.5]), atol=0, rtol=0)
    torch.testing.assert_close(got["contact_other"], torch.tensor([1.0, 1.0]), atol=0, rtol=0)
    torch.testing.assert_close(got["contact_all"], torch.tensor([2 / 3, 2 / 3]), atol=1e-7, rtol=0)
    fe = T._fused_errors(sim, lib, torch.ones(4, dtype=torch.bool), labels, hand[None], ridx)
    assert fe[4].tolist() == [0.0, 1.0] and fe[5].tolist() == [1.0, 1.0]  # env 1's hand touches nothing
    with pytest.raises(IndexError):
        RW.tracking_errors(sim, lib, ref_index=torch.tensor([0, 3]))
    with pytest.raises(IndexError):
        T.compute_terminations(sim, lib, labels, hand, hand, torch.zeros(2, dtype=torch.long),
                               ref_index=torch.tensor([-1, 0]))
