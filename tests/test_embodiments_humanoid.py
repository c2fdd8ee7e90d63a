"""The simulated SMPL-X humanoid against InterMimic's real ``omomo.xml`` (../shared/fixtures/intermimic)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import fixture_path

from interprior.embodiments import get_embodiment
from interprior.embodiments import humanoid_shape as HS
from interprior.embodiments.smplx_humanoid import BODY_NAMES, PARENTS, build_humanoid_spec, humanoid_skeleton
from interprior.geometry import rotations as R


@pytest.fixture(scope="module")
def omomo():
    return mujoco.MjModel.from_xml_path(str(fixture_path("intermimic", "assets", "smplx", "omomo.xml")))


@pytest.fixture(scope="module")
def humanoid():
    return build_humanoid_spec().compile()


def _hinges(m):
    return [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def _world_joints(m):
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return {m.body(i).name: d.xpos[i].copy() for i in range(1, m.nbody)}


def test_same_bodies_dofs_joint_order_and_ranges_as_omomo(omomo, humanoid):
    assert [humanoid.body(i).name for i in range(1, humanoid.nbody)] == [omomo.body(i).name for i in range(1, 53)]
    assert list(BODY_NAMES) == [omomo.body(i).name for i in range(1, 53)]
    np.testing.assert_array_equal(humanoid.body_parentid[1:] - 1, np.where(PARENTS < 0, -1, PARENTS))
    assert (humanoid.nq, humanoid.nv, humanoid.nu) == (omomo.nq, omomo.nv, omomo.nu) == (160, 159, 153)
    assert _hinges(humanoid) == _hinges(omomo)
    for name in _hinges(omomo):
        jo, jh = omomo.joint(name), humanoid.joint(name)
        np.testing.assert_allclose(jh.range, jo.range, atol=1e-6)  # both radians after compilation
        np.testing.assert_array_equal(humanoid.jnt_axis[jh.id], omomo.jnt_axis[jo.id])
    # actuator order = hinge order
    assert [humanoid.actuator(i).name for i in range(153)] == _hinges(omomo)


def test_hinge_semantics_match_omomo_at_random_configurations(omomo, humanoid):
    """Body frames are world-aligned at rest and the hinges compose as intrinsic XYZ in both models, so the same
    hinge angles give the same body orientations."""
    rng = np.random.default_rng(0)
    do, dh = mujoco.MjData(omomo), mujoco.MjData(humanoid)
    for _ in range(50):
        q = rng.uniform(-1.0, 1.0, size=153)
        quat = R.quat_normalize(rng.normal(size=4))
        do.qpos[3:7] = dh.qpos[3:7] = quat
        do.qpos[7:], dh.qpos[7:] = q, q
        mujoco.mj_kinematics(omomo, do)
        mujoco.mj_kinematics(humanoid, dh)
        ang = R.quat_angle_between(do.xquat[1:], dh.xquat[1:])
        assert np.max(ang) < 1e-6


# Anatomical segments (joint-to-joint distances at the rest pose) that the β = 0 mean shape reproduces within 10 %
# of the OMOMO subject in omomo.xml ...
SEGMENTS = {
    "L thigh": ("L_Hip", "L_Knee"), "R thigh": ("R_Hip", "R_Knee"), "L shank": ("L_Knee", "L_Ankle"),
    "R shank": ("R_Knee", "R_Ankle"), "L upper arm": ("L_Shoulder", "L_Elbow"), "R upper arm": ("R_Shoulder", "R_Elbow"),
    "L forearm": ("L_Elbow", "L_Wrist"), "R forearm": ("R_Elbow", "R_Wrist"), "L hand": ("L_Wrist", "L_Middle1"),
    "R hand": ("R_Wrist", "R_Middle1"), "trunk": ("Pelvis", "Neck"), "chest-shoulder": ("Chest", "L_Shoulder"),
    "shoulder span": ("L_Shoulder", "R_Shoulder"), "stature head-toe": ("Head", "L_Toe"),
    "thumb": ("L_Thumb1", "L_Thumb3"),
}  # fmt: skip
# ... and the ones where that subject (whose betas are unknown) differs from the mean shape by more, pinned at
# their measured ratio (mean shape / omomo) so a change shows up: hip width, foot length, neck-head, index finger.
KNOWN_SHAPE_DIFFERENCES = {
    "hip width": (("L_Hip", "R_Hip"), 0.807), "L foot": (("L_Ankle", "L_Toe"), 1.122),
    "neck-head": (("Neck", "Head"), 1.101), "L index": (("L_Index1", "L_Index3"), 1.100),
}  # fmt: skip


def test_segment_lengths_and_mass_close_to_omomo(omomo, humanoid):
    a, b = _world_joints(humanoid), _world_joints(omomo)

    def ratio(p, q):
        return np.linalg.norm(a[p] - a[q]) / np.linalg.norm(b[p] - b[q])

    bad = {k: round(ratio(*v), 3) for k, v in SEGMENTS.items() if abs(ratio(*v) - 1) > 0.10}
    assert not bad, f"segments off by > 10 %: {bad}"
    for k, ((p, q), expected) in KNOWN_SHAPE_DIFFERENCES.items():
        assert ratio(p, q) == pytest.approx(expected, abs=0.01), k
    m_h, m_o = humanoid.body_mass[1:].sum(), omomo.body_mass[1:].sum()
    assert m_o == pytest.approx(74.07, abs=0.01)
    assert abs(m_h - m_o) / m_o < 0.15


def test_pd_gains_are_omomo_gains_as_position_actuators(omomo, humanoid):
    pd = get_embodiment("smplx_humanoid").pd
    for name in _hinges(omomo):
        jo = omomo.joint(name).id
        i = pd.index(name)
        assert pd.kp[i] == omomo.jnt_stiffness[jo] and pd.kd[i] == omomo.dof_damping[omomo.jnt_dofadr[jo]]
        assert pd.armature[i] == pytest.approx(omomo.dof_armature[omomo.jnt_dofadr[jo]])
        act = humanoid.actuator(name)
        assert act.gainprm[0] == pd.kp[i] and act.biasprm[1] == -pd.kp[i] and act.biasprm[2] == -pd.kd[i]
    assert np.all(humanoid.jnt_stiffness == 0) and np.all(humanoid.dof_damping == 0)  # no passive springs


def test_stands_one_second_under_pd_hold(humanoid):
    """'Stands without exploding' = on a floor, PD targets = the rest pose, 1 s of simulation: every state finite,
    pelvis height within 3 cm of the start, pelvis tilt < 10°, and all joint speeds < 2 rad/s at the end."""
    spec = build_humanoid_spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    z0 = d.qpos[2]
    assert d.ncon == 0 and z0 > 0.8  # soles exactly on the floor at qpos0, nothing interpenetrating
    for _ in range(round(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos))
    assert abs(d.qpos[2] - z0) < 0.03
    up = R.quat_rotate(d.qpos[3:7], np.array([0.0, 0.0, 1.0]))
    assert up[2] > math.cos(math.radians(10))
    assert np.abs(d.qvel[6:]).max() < 2.0


def test_default_shape_masses_follow_de_leva_fractions(humanoid):
    f = HS.mass_fractions()
    assert f.sum() == pytest.approx(1.0)
    thigh = BODY_NAMES.index("L_Hip")
    assert f[thigh] == pytest.approx(0.1416)  # de Leva 1996 male thigh, 14.16 %
    np.testing.assert_allclose(humanoid.body_mass[1:], f * HS.DEFAULT_TOTAL_MASS, rtol=1e-9)


def test_primitives_fitted_from_vertices_recover_known_radii():
    """Synthetic 'mesh': points on a capsule of radius r around each limb bone and on spheres for pelvis/head;
    the fit must recover r (median distance to the bone axis)."""
    sk = humanoid_skeleton()
    default = HS.default_shape(sk.joints, PARENTS)
    rng = np.random.default_rng(0)
    verts, owner, radii = [], [], {}
    for i, p in enumerate(default.primitives):
        if p.kind != "capsule":
            continue
        a, b = np.array(p.fromto[:3]), np.array(p.fromto[3:])
        r = 0.5 * p.size[0] + 0.01  # deliberately not the default radius
        axis = (b - a) / np.linalg.norm(b - a)
        u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(axis, u)
        t, phi = rng.uniform(0, 1, 200), rng.uniform(0, 2 * np.pi, 200)
        pts = a + t[:, None] * (b - a) + r * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)
        verts.append(pts + sk.joints[i])
        owner += [i] * 200
        radii[i] = r
    weights = np.eye(52)[np.array(owner)]
    shape = HS.shape_from_vertices(np.concatenate(verts), weights, sk.joints, PARENTS, total_mass=80.0)
    for i, r in radii.items():
        assert shape.primitives[i].size[0] == pytest.approx(r, abs=1e-9), BODY_NAMES[i]
    # bodies without vertices keep their defaults; masses follow the total
    assert shape.primitives[0].size == default.primitives[0].size
    assert sum(p.mass for p in shape.primitives) == pytest.approx(80.0)


def test_mesh_volume_of_a_unit_cube_and_mass_from_volume():
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    assert HS.mesh_volume(box.vertices, box.faces) == pytest.approx(1.0)
    # a 0.07 m³ "body" (box) owned by the pelvis -> 70 kg at 1000 kg/m³, split by the de Leva fractions
    body = trimesh.creation.box(extents=(0.4, 0.25, 0.7))
    sk = humanoid_skeleton()
    w = np.zeros((len(body.vertices), 52))
    w[:, 0] = 1.0
    shape = HS.shape_from_vertices(body.vertices, w, sk.joints, PARENTS, faces=body.faces)
    assert shape.total_mass == pytest.approx(70.0)
    assert shape.primitives[0].mass == pytest.approx(70.0 * HS.mass_fractions()[0])


def test_betas_without_model_files_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.delenv("INTERPRIOR_BODY_MODELS", raising=False)
    with pytest.warns(UserWarning), pytest.raises(RuntimeError, match="model files"):
        build_humanoid_spec(betas=np.zeros(10))
    with pytest.raises(ValueError, match="smplx"):  # InputError: a folder without an SMPL-X file
        build_humanoid_spec(betas=np.zeros(10), body_models_dir=tmp_path)


def test_shape_conditioned_on_betas_with_synthetic_model_files(tmp_path):
    """End to end with official-format (synthetic) SMPL-X files: the skeleton follows the model's own regressed
    joints for the given betas, the primitives come from its mesh, and other betas give other bone lengths."""
    from interprior.body_models import skeleton as SK
    from interprior.body_models.body_model import BodyModel
    from interprior.body_models.synthetic import write_synthetic_model

    write_synthetic_model(tmp_path, "smplx")
    betas = np.array([1.5, -1.0, 0.5, 0, 0, 0, 0, 0, 0, 0])
    m = build_humanoid_spec(betas=betas, body_models_dir=tmp_path).compile()
    bm = BodyModel.load("smplx", "neutral", body_models_dir=tmp_path)
    joints = SK.yup_to_zup(bm.rest_joints(betas)[SK.SMPLX_TO_INTERMIMIC])
    world = _world_joints(m)
    for i, name in enumerate(BODY_NAMES):  # body origins = the model's joints (shifted by the pelvis placement)
        np.testing.assert_allclose(world[name] - world["Pelvis"], joints[i] - joints[0], atol=1e-6)
    sk = humanoid_skeleton(betas, body_models_dir=tmp_path)
    assert sk.kind == "model" and sk.shape is not None
    faces = bm.faces
    verts = SK.yup_to_zup(bm.arrays.v_template + bm.arrays.shapedirs @ betas)
    assert sk.shape.total_mass == pytest.approx(1000.0 * HS.mesh_volume(verts, faces))
    assert m.body_mass[1:].sum() == pytest.approx(sk.shape.total_mass, rel=1e-6)
    other = humanoid_skeleton(-betas, body_models_dir=tmp_path)
    thigh = BODY_NAMES.index("L_Knee")
    assert abs(np.linalg.norm(other.joints[thigh] - other.joints[1]) - np.linalg.norm(sk.joints[thigh] - sk.joints[1])) > 1e-3
    # registry path: get_embodiment(...).build_spec(betas) reaches the same builder (via $INTERPRIOR_BODY_MODELS)


def test_skeleton_read_back_from_body_poses_is_the_recording_model(omomo):
    """Body poses recorded by MuJoCo's FK of omomo.xml (a real subject's humanoid) at random configurations give back
    exactly that model's body offsets, and the humanoid built from them has omomo's joint positions."""
    from interprior.embodiments.smplx_humanoid import skeleton_from_body_poses

    rng = np.random.default_rng(1)
    d = mujoco.MjData(omomo)
    pos, quat = [], []
    for _ in range(20):
        d.qpos[:3] = rng.uniform(-1, 1, 3)
        d.qpos[3:7] = R.quat_normalize(rng.normal(size=4))
        d.qpos[7:] = rng.uniform(-0.8, 0.8, 153)
        mujoco.mj_kinematics(omomo, d)
        pos.append(d.xpos[1:53].copy())
        quat.append(d.xquat[1:53].copy())
    sk = skeleton_from_body_poses(np.stack(pos), np.stack(quat))
    assert sk.kind == "reference"
    np.testing.assert_allclose(sk.joints[1:] - sk.joints[PARENTS[1:]], omomo.body_pos[2:53], atol=1e-9)
    built = build_humanoid_spec(skeleton=sk).compile()
    np.testing.assert_allclose(built.body_pos[2:53], omomo.body_pos[2:53], atol=1e-9)
    # the embodiment registry and the scene builder pass it through
    m = get_embodiment("smplx_humanoid").build_spec(skeleton=sk).compile()
    np.testing.assert_allclose(m.body_pos[2:53], omomo.body_pos[2:53], atol=1e-9)


def test_skeleton_from_non_rigid_body_poses_is_refused():
    from interprior.embodiments.smplx_humanoid import skeleton_from_body_poses

    m = build_humanoid_spec().compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    pos = np.stack([d.xpos[1:53].copy()] * 3)
    quat = np.stack([d.xquat[1:53].copy()] * 3)
    pos[1, BODY_NAMES.index("L_Knee")] += [0.0, 0.0, 0.05]  # the thigh stretches by 5 cm in frame 1
    with pytest.raises(ValueError, match=r"vary by 5\.0 cm.*worst L_(Knee|Ankle)"):
        skeleton_from_body_poses(pos, quat, tolerance=0.01)
    with pytest.raises(ValueError, match=r"\(T, 52, 3\)"):
        skeleton_from_body_poses(pos[:, :30], quat[:, :30])


def test_soles_fitted_to_the_reference_floor():
    """Rest-pose body poses of the default humanoid lifted 2 cm (a subject whose soles sit 2 cm lower): the fit
    lowers the soles by 2 cm, and the rebuilt humanoid's feet touch z = 0 at those poses."""
    from interprior.embodiments.smplx_humanoid import fit_soles_to_floor, humanoid_skeleton

    sk = humanoid_skeleton()
    m = build_humanoid_spec(skeleton=sk).compile()
    d = mujoco.MjData(m)
    frames = []
    for dz in np.linspace(0.0, 0.1, 10):  # 10 frames: standing (6 lowest) and hopping up to 10 cm
        d.qpos[:] = m.qpos0
        d.qpos[2] += 0.02 + (dz if dz > 0.05 else 0.0)
        mujoco.mj_kinematics(m, d)
        frames.append((d.xpos[1:53].copy(), d.xquat[1:53].copy()))
    pos, quat = (np.stack(x) for x in zip(*frames, strict=True))
    fitted, drop = fit_soles_to_floor(sk, pos, quat)
    assert drop == pytest.approx(0.02, abs=1e-6)
    m2 = build_humanoid_spec(skeleton=fitted).compile()
    d2 = mujoco.MjData(m2)
    d2.qpos[:] = m2.qpos0
    d2.qpos[:3] = pos[0, 0]
    d2.qpos[3:7] = quat[0, 0]
    mujoco.mj_forward(m2, d2)
    lowest = min(float(d2.geom_xpos[g][2] - m2.geom_size[g][2]) for g in range(m2.ngeom)
                 if m2.body(m2.geom_bodyid[g]).name in ("L_Ankle", "R_Ankle", "L_Toe", "R_Toe"))
    assert abs(lowest) < 1e-6
