"""Scene, backend, control, playback and vector env on real models (G1, SMPL-X humanoid) and a real reference."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from interprior.geometry import rotations as R
from interprior.sim import rewards as RW
from interprior.sim.backend import MujocoCBackend, make_backend
from interprior.sim.control import action_map_for, expmap_to_hinge_angles, pd_torque
from interprior.sim.env import EnvConfig, HoiVecEnv
from interprior.sim.perturbations import G1_TABLE_D, ImpulseConfig, sample_dynamics
from interprior.sim.playback import kinematic_playback, record_rollout, simulated_states
from interprior.sim.reset import MotionLibrary, ResetNoise
from interprior.sim.scene import BoxObject, build_embodiment_scene
from tests.conftest import fixture_path

BOX = BoxObject((0.2, 0.2, 0.2))


@pytest.fixture(scope="module")
def g1_scene():
    return build_embodiment_scene("g1_39", BOX)


@pytest.fixture(scope="module")
def humanoid_scene():
    # a small box stands in for the fixture's table (no asset build in fast tests): it cannot interpenetrate the
    # human at the reference poses, which would make the first physics steps explode
    return build_embodiment_scene("smplx_humanoid", BoxObject((0.05, 0.05, 0.05)))


@pytest.fixture(scope="module")
def real_sequence():
    from interprior.datasets.common import ConvertOptions
    from interprior.datasets.intermimic import convert_tensor, load_tensor

    p = fixture_path("intermimic", "OMOMO_retarget", "sub2_largetable_000.pt")
    return convert_tensor(load_tensor(p), p, ConvertOptions(), None, sequence_id="retarget_largetable").sequences[0]


def standing_qpos(scene, n: int, box_x: float = 1.5) -> np.ndarray:
    """The G1's published stand pose (root 0.79 m) with the box resting ``box_x`` m in front."""
    from interprior.embodiments import g1_constants as C

    q = np.tile(scene.model.qpos0, (n, 1))
    q[:, scene.root_qpos_adr + 2] = C.STAND_ROOT_HEIGHT
    q[:, scene.actuator_qpos_adr] = [C.STAND_JOINT_POS.get(j, 0.0) for j in C.JOINT_NAMES]
    q[:, scene.object_qpos_adr:scene.object_qpos_adr + 3] = [box_x, 0.0, 0.2]
    return q


def test_scene_tables_and_contact_filtering(g1_scene, humanoid_scene):
    for sc, b, nu in ((g1_scene, 39, 29), (humanoid_scene, 52, 153)):
        m = sc.model
        assert sc.num_bodies == b and m.nu == nu and len(sc.contact_adr) == b
        assert sc.config.control_dt == pytest.approx(1 / 30)
        assert m.opt.timestep == pytest.approx(1 / 60 if b == 39 else 1 / 120)
        # grasping humanoid: elliptic friction cone, impratio 10 (scene.EMBODIMENT_SCENE_DEFAULTS); G1: MuJoCo's default
        assert (m.opt.cone, m.opt.impratio) == ((mujoco.mjtCone.mjCONE_PYRAMIDAL, 1.0) if b == 39
                                                else (mujoco.mjtCone.mjCONE_ELLIPTIC, 10.0))
        robot = np.isin(m.geom_bodyid, sc.body_ids) & (m.geom_contype > 0)
        # robot geoms never collide with each other, but do with the object and the floor
        ct, ca = m.geom_contype[robot], m.geom_conaffinity[robot]
        assert not np.any((ct[:, None] & ca[None, :]) | (ca[:, None] & ct[None, :]))
        obj = m.geom_bodyid == sc.object_body_id
        assert np.all((ct & m.geom_conaffinity[obj][0]) > 0)
    # a box of density 200 and 0.4 m sides weighs 12.8 kg
    assert g1_scene.model.body_mass[g1_scene.object_body_id] == pytest.approx(200 * 0.4**3)


def test_scene_config_rejects_an_unknown_friction_cone():
    from interprior.sim.scene import SceneConfig

    with pytest.raises(ValueError, match="cone"):
        build_embodiment_scene("g1", BOX, SceneConfig(cone="round"))


def test_dropped_object_rests_stably(g1_scene):
    be = MujocoCBackend(g1_scene, 2, nthread=1)
    q = standing_qpos(g1_scene, 2, box_x=3.0)
    q[:, g1_scene.object_qpos_adr + 2] = [0.6, 1.0]  # dropped from 0.4 m and 0.8 m above resting height
    be.set_state([0, 1], q, np.zeros((2, g1_scene.model.nv)))
    hold = q[:, g1_scene.actuator_qpos_adr]
    oa, od = g1_scene.object_qpos_adr, g1_scene.object_dof_adr
    for _ in range(60):  # 2 s
        be.step(hold)
    z1 = be.fields()["qpos"][:, oa + 2].copy()
    for _ in range(60):
        be.step(hold)
    f = be.fields()
    np.testing.assert_allclose(f["qpos"][:, oa + 2], 0.2, atol=5e-3)  # resting on its face
    np.testing.assert_allclose(f["qpos"][:, oa + 2], z1, atol=1e-4)  # not sinking or jittering
    assert np.abs(f["qvel"][:, od:od + 6]).max() < 1e-2
    up = R.quat_rotate(f["qpos"][:, oa + 3:oa + 7], np.array([0.0, 0.0, 1.0]))
    assert np.all(up[:, 2] > math.cos(0.01))  # still flat: a straight drop does not tip it


def test_perturbation_changes_state(g1_scene):
    be = make_backend(g1_scene, 2, "cpu", nthread=1)
    q = standing_qpos(g1_scene, 2)
    be.set_state([0, 1], q, np.zeros((2, g1_scene.model.nv)))
    be.add_velocity([0], g1_scene.object_dof_adr, np.array([[1.0, 0.0, 0.0]]))
    be.add_velocity([0], g1_scene.root_dof_adr, np.array([[0.0, 0.5, 0.0]]))
    be.step(q[:, g1_scene.actuator_qpos_adr])
    f = be.fields()
    oa, ra = g1_scene.object_qpos_adr, g1_scene.root_qpos_adr
    dx = f["qpos"][0, oa] - f["qpos"][1, oa]
    assert 0.02 < dx < 1.0 / 30 + 1e-3  # pushed 1 m/s for one 1/30 s control step, friction slows it
    assert f["qpos"][0, ra + 1] - f["qpos"][1, ra + 1] > 0.005


def test_dynamics_randomisation_is_per_simulation(g1_scene):
    be = MujocoCBackend(g1_scene, 3, nthread=1)
    p = sample_dynamics(3, G1_TABLE_D, torch.Generator().manual_seed(0))
    be.apply_dynamics(p)
    root = g1_scene.body_ids[0]
    mass = be.batch.expanded("body_mass")
    np.testing.assert_allclose(mass[:, root], g1_scene.model.body_mass[root] + p["base_mass_offset"].numpy(), rtol=1e-6)
    fr = be.batch.expanded("geom_friction")[:, g1_scene.model.geom_bodyid == g1_scene.object_body_id, 0]
    np.testing.assert_allclose(fr[:, 0], p["friction"].numpy(), rtol=1e-6)


def test_pd_control_matches_reference_law(g1_scene):
    m = g1_scene.model
    be = MujocoCBackend(g1_scene, 1, nthread=1)
    rng = np.random.default_rng(0)
    q = standing_qpos(g1_scene, 1)
    v = np.zeros((1, m.nv))
    v[0, g1_scene.actuator_dof_adr] = rng.normal(0, 0.5, m.nu)
    be.set_state([0], q, v)
    target = q[:, g1_scene.actuator_qpos_adr] + rng.normal(0, 0.2, (1, m.nu))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = q[0], v[0], target[0]
    mujoco.mj_forward(m, d)
    kp, kd = m.actuator_gainprm[:, 0], -m.actuator_biasprm[:, 2]
    lim = m.jnt_actfrcrange[m.actuator_trnid[:, 0], 1]
    want = pd_torque(target[0], q[0, g1_scene.actuator_qpos_adr], v[0, g1_scene.actuator_dof_adr], kp, kd, lim)
    np.testing.assert_allclose(d.qfrc_actuator[g1_scene.actuator_dof_adr], want, rtol=1e-6, atol=1e-6)


def test_expmap_targets_reproduce_the_rotation_in_mujoco(humanoid_scene):
    sc, m = humanoid_scene, humanoid_scene.model
    rng = np.random.default_rng(1)
    aa = rng.normal(0, 0.6, (51, 3))
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[sc.actuator_qpos_adr] = expmap_to_hinge_angles(aa)
    mujoco.mj_kinematics(m, d)
    parents = np.asarray(sc.meta["parents"])
    xq = d.xquat[sc.body_ids]
    local = R.quat_mul(R.quat_conjugate(xq[parents[1:]]), xq[1:])
    err = R.quat_angle_between(local, R.axis_angle_to_quat(aa))
    assert err.max() < 1e-6
    # also equal to scipy's intrinsic XYZ decomposition
    np.testing.assert_allclose(expmap_to_hinge_angles(aa).reshape(51, 3),
                               R.quat_to_euler(R.axis_angle_to_quat(aa), "XYZ"), atol=1e-9)
    amap = action_map_for(sc, "expmap")
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]  # finger hinges are limited
    np.testing.assert_allclose(amap(torch.as_tensor(aa[None], dtype=torch.float32)).numpy()[0],
                               np.clip(expmap_to_hinge_angles(aa), lo, hi), atol=1e-5)


def test_kinematic_playback_of_real_reference_is_near_maximal(humanoid_scene, real_sequence):
    res = kinematic_playback(humanoid_scene, real_sequence, dof_format="body_quat")
    assert res.obs_shape == (real_sequence.num_frames, 52, 3)
    assert res.body_rot_error_rad < 1e-4  # rotations are reproduced exactly
    # positions differ only by the bone lengths of the beta = 0 humanoid vs the subject (a few cm)
    assert res.body_pos_error_m < 0.06 and res.obj_pos_error_m < 1e-5
    assert res.reward.min() > 0.9
    # control: the same frames scored against a reference 20 frames later lose clearly
    lib = MotionLibrary.from_sequences([real_sequence], humanoid_scene, "body_quat")
    sim = simulated_states(humanoid_scene, lib.qpos[:-20], lib.qvel[:-20])
    ref = lib.state.index(slice(20, None))
    sim.contact = (lib.labels[20:] > 0).float()
    lagged = RW.tracking_reward(sim, ref, lib.labels[20:], torch.zeros(52, dtype=torch.bool))["track"]
    assert lagged.mean() < res.reward.mean() - 0.2


def g1_reference(scene, frames: int = 40):
    """A physically recorded G1 reference: the robot holds its stand pose next to the resting box."""
    q = standing_qpos(scene, 1)[0]
    seq = record_rollout(scene, q, q[scene.actuator_qpos_adr], frames, "g1_hold", "g1_39")
    assert seq.num_frames == frames and np.isclose(seq.fps, 30.0)
    return seq


@pytest.mark.parametrize("task", ["random", "snapshot"])
def test_env_g1_reset_step_and_shapes(g1_scene, task):
    seq = g1_reference(g1_scene)
    lib = MotionLibrary.from_sequences([seq], g1_scene, "hinge")
    cfg = EnvConfig(num_envs=4, task=task, nthread=1, impulses=ImpulseConfig(prob=0.5))
    amap = action_map_for(g1_scene, "joint", offset=lib.qpos[0, g1_scene.actuator_qpos_adr])
    env = HoiVecEnv(g1_scene, lib, cfg, amap)
    obs, _ = env.reset(seed=3)
    assert obs["obs"].shape == (4, 39 * 20 + 15) and obs["goal"].shape == (4, 5, 19 * 39 + 14)
    space = env.single_observation_space
    assert all(space[k].shape == tuple(v.shape[1:]) for k, v in obs.items())
    assert env.single_action_space.shape == (29,)
    total = torch.zeros(4)
    for _ in range(40):
        obs, rew, term, trunc, info = env.step(torch.zeros(4, 29))
        assert torch.isfinite(rew).all() and torch.isfinite(obs["obs"]).all()
        total += rew
    assert (env.episode_length_buf < 40).all()  # every env reached the end of the 40-frame clip and was reset
    assert "final_obs" in info or (rew > -30).all()
    # holding the reference pose tracks it well (rewards near 1 except for pushes / terminations)
    assert info["reward_terms"]["track"].max() > 0.5
    if task == "snapshot":  # short-horizon previews carry no information
        assert obs["goal"][:, :4, : 12 * 39].abs().sum() == 0


def test_env_humanoid_real_reference_shapes_and_expert_reward(humanoid_scene, real_sequence):
    lib = MotionLibrary.from_sequences([real_sequence], humanoid_scene, "body_quat")
    env = HoiVecEnv(humanoid_scene, lib, EnvConfig(num_envs=3, nthread=1, task="trajectory",
                                                   reset_noise=ResetNoise(0, 0, 0, 0, 0)),
                    action_map_for(humanoid_scene, "joint"))
    obs, _ = env.reset(seed=0)
    assert obs["obs"].shape == (3, 52 * 20 + 15) and obs["goal_full"].shape == (3, 5, 19 * 52 + 14)
    # goal_full reveals everything; its mask columns are all ones
    mask_cols = obs["goal_full"][..., 17 * 52 + 12: 17 * 52 + 12 + 52]
    assert torch.all(mask_cols == 1)
    idx = lib.global_index(env.seq, env.t + 1).numpy()
    obs, rew, term, trunc, info = env.step(torch.as_tensor(lib.qpos[idx][:, humanoid_scene.actuator_qpos_adr]))
    # one PD step from a reference start still tracks the body poses closely (the object is a box stand-in for
    # the table here, so the contact and interaction factors are not expected to be near 1)
    # (the beta = 0 humanoid's feet can start a few cm inside the floor at some frames of this subject's clip,
    # which kicks that env: require most envs, not all)
    assert (info["reward_terms"]["body"] > 0.8).sum() >= 2 and (info["reward_terms"]["hand"] <= 1).all()
    assert (info["reward_terms"]["object"] > 0.9).all()
    assert (rew <= 1.0).all()


def test_env_post_training_and_getup_rewards(g1_scene):
    seq = g1_reference(g1_scene, 30)
    lib = MotionLibrary.from_sequences([seq], g1_scene, "hinge")
    amap = action_map_for(g1_scene, "joint", offset=lib.qpos[0, g1_scene.actuator_qpos_adr])
    env = HoiVecEnv(g1_scene, lib, EnvConfig(num_envs=4, nthread=1, reward="post_training", task="snapshot",
                                             goal_threshold=1e9, r_succ=2.0), amap)
    env.reset(seed=1)
    _, rew, term, _, info = env.step(torch.zeros(4, 29))
    # threshold so large that every goal counts as reached: r = r_energy * r_h + 2 (no fall at step 1)
    torch.testing.assert_close(rew, info["reward_terms"]["energy"] * info["reward_terms"]["hand"] + 2.0)
    env = HoiVecEnv(g1_scene, lib, EnvConfig(num_envs=2, nthread=1, reward="getup"), amap)
    env.reset(seed=2)
    _, rew, term, _, _ = env.step(torch.zeros(2, 29))
    assert (rew > 0.5).all() and not term.any()  # standing G1: pelvis high, torso upright


def test_env_impulses_and_dynamics_change_the_rollout(g1_scene):
    seq = g1_reference(g1_scene, 30)
    lib = MotionLibrary.from_sequences([seq], g1_scene, "hinge")
    amap = action_map_for(g1_scene, "joint", offset=lib.qpos[0, g1_scene.actuator_qpos_adr])
    runs = {}
    for name, kw in {"plain": {}, "pushed": {"impulses": ImpulseConfig(prob=1.0, root_lin=1.0, obj_lin=1.0)},
                     "random": {"dynamics": G1_TABLE_D}}.items():
        env = HoiVecEnv(g1_scene, lib, EnvConfig(num_envs=2, nthread=1, seed=7, **kw), amap)
        env.reset(seed=7)
        for _ in range(3):
            env.step(torch.zeros(2, 29))
        runs[name] = env.read_state()
    assert (runs["pushed"].body_pos[:, 0] - runs["plain"].body_pos[:, 0]).abs().max() > 0.01
    assert (runs["random"].body_pos - runs["plain"].body_pos).abs().max() > 1e-4


def test_mesh_object_scene_matches_box():
    """A reference mesh put in through the ``add_to_spec`` hook behaves like the exact box it describes."""
    from interprior.procedural import walk_and_lift
    from interprior.sim.mesh_object import MeshObject

    _, mesh, _ = walk_and_lift()
    half = (mesh.vertices.max(0) - mesh.vertices.min(0)) / 2
    scenes = {"mesh": build_embodiment_scene("g1", MeshObject.from_reference(mesh)),
              "box": build_embodiment_scene("g1", BoxObject(tuple(float(x) for x in half)))}
    m_mesh, m_box = scenes["mesh"].model, scenes["box"].model
    ob = scenes["mesh"].object_body_id
    assert m_mesh.body_mass[ob] == pytest.approx(m_box.body_mass[scenes["box"].object_body_id], rel=1e-3)
    pts = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, float(half[2]) + 0.05]])
    from interprior.geometry.sdf import query_sdf

    d_mesh, _ = query_sdf(scenes["mesh"].sdf, pts)
    d_box, _ = query_sdf(scenes["box"].sdf, pts)
    torch.testing.assert_close(d_mesh, d_box, atol=0.01, rtol=0)


@pytest.mark.parametrize("task", ["random", "full"])
def test_observations_after_a_partial_auto_reset_equal_a_full_pass(g1_scene, task):
    """After a step in which some envs finish and are reset, only their rows are recomputed; the returned
    observation must equal a full recomputation from the post-reset state."""
    seq = g1_reference(g1_scene, 24)
    lib = MotionLibrary.from_sequences([seq], g1_scene, "hinge")
    amap = action_map_for(g1_scene, "joint", offset=lib.qpos[0, g1_scene.actuator_qpos_adr])
    env = HoiVecEnv(g1_scene, lib, EnvConfig(num_envs=12, nthread=1, task=task, seed=2), amap)
    env.reset(seed=5)
    env.t[:2] = 22  # two envs sit one frame before the clip's end: they are truncated and reset next step
    calls = {"full": 0}
    observe = env._observe

    def counted(state):
        calls["full"] += 1
        return observe(state)

    env._observe = counted
    partial = 0
    for _ in range(6):
        calls["full"] = 0
        obs, rew, term, trunc, info = env.step(torch.zeros(12, 29))
        n_reset = len(info.get("final_ids", []))
        if 0 < 4 * n_reset < 12:
            partial += 1
            assert calls["full"] == 1  # the reset rows were recomputed alone
            full = observe(env.read_state())
            for k in ("obs", "goal", "goal_full"):
                torch.testing.assert_close(obs[k], full[k], atol=1e-6, rtol=0)
    assert partial >= 1
