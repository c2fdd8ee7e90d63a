"""The built-in G1 against the real menagerie ``g1.xml`` (../shared/fixtures/g1), plus its PD recipe and variants."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import fixture_path

from interprior.embodiments import g1_constants as C
from interprior.embodiments import get_embodiment
from interprior.embodiments.g1 import body_ids, build_g1_spec, find_official_g1, load_official_g1
from interprior.geometry import rotations as R


@pytest.fixture(scope="module")
def official():
    return mujoco.MjModel.from_xml_path(str(fixture_path("g1", "g1.xml")))


@pytest.fixture(scope="module")
def builtin():
    return build_g1_spec().compile()


def _joint_qpos_adr(model, names):
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in names])


def test_fk_matches_official_at_1000_random_configurations(official, builtin):
    rng = np.random.default_rng(0)
    n = 1000
    names = C.BODY_NAMES_29
    lo, hi = np.array([link.range for link in C.LINKS[1:]]).T
    q = rng.uniform(lo, hi, size=(n, 29))
    root_pos = rng.uniform(-1, 1, size=(n, 3))
    root_quat = R.quat_normalize(rng.normal(size=(n, 4)))
    out = {}
    for key, m in (("official", official), ("builtin", builtin)):
        d = mujoco.MjData(m)
        adr = _joint_qpos_adr(m, C.JOINT_NAMES)
        ids = body_ids(m, names)
        pos, quat = np.empty((n, 30, 3)), np.empty((n, 30, 4))
        for i in range(n):
            d.qpos[:3], d.qpos[3:7], d.qpos[adr] = root_pos[i], root_quat[i], q[i]
            mujoco.mj_kinematics(m, d)
            pos[i], quat[i] = d.xpos[ids], d.xquat[ids]
        out[key] = (pos, quat)
    dpos = np.linalg.norm(out["official"][0] - out["builtin"][0], axis=-1)
    dang = np.degrees(R.quat_angle_between(out["official"][1], out["builtin"][1]))
    assert dpos.max() < 1e-3, f"max body position error {dpos.max() * 1e3:.3f} mm"
    assert dang.max() < 0.5, f"max body orientation error {dang.max():.3f} deg"


def test_joint_ranges_axes_torques_and_mass_equal_official(official, builtin):
    for name in C.JOINT_NAMES:
        jo, jb = official.joint(name), builtin.joint(name)
        np.testing.assert_array_equal(jo.range, jb.range)
        np.testing.assert_array_equal(official.jnt_axis[jo.id], builtin.jnt_axis[jb.id])
        np.testing.assert_array_equal(official.jnt_actfrcrange[jo.id], builtin.jnt_actfrcrange[jb.id])
    assert official.nq == builtin.nq == 36 and official.nv == builtin.nv == 35 and builtin.nu == 29
    m_off, m_blt = official.body_mass.sum(), builtin.body_mass.sum()
    assert abs(m_blt - m_off) / m_off < 0.01
    assert abs(m_blt - 33.341) < 1e-3  # embodiments.md §1.2
    # same actuator (= control) order as the official model
    assert [official.actuator(i).name for i in range(29)] == [builtin.actuator(i).name for i in range(29)]


def test_pd_recipe_matches_hand_computed_motor_physics(builtin):
    omega = 2 * math.pi * 10.0
    g2 = 1 + 48 / 22  # 7520-14: hip pitch / hip yaw / waist yaw
    arm = 0.489e-4 * (4.5 * g2) ** 2 + 0.098e-4 * g2**2 + 0.533e-4
    pd = get_embodiment("g1").pd
    i = pd.index("left_hip_pitch_joint")
    assert pd.armature[i] == pytest.approx(arm, rel=1e-12)
    assert pd.kp[i] == pytest.approx(40.18, abs=0.01)  # BeyondMimic STIFFNESS_7520_14 ≈ 40.18
    assert pd.kd[i] == pytest.approx(2 * 2.0 * arm * omega, rel=1e-12)
    # ankles are two 5020 motors in parallel: twice the armature and gains of one 5020 (shoulder)
    a, s = pd.index("left_ankle_pitch_joint"), pd.index("left_shoulder_pitch_joint")
    assert pd.armature[a] == pytest.approx(2 * pd.armature[s]) and pd.kp[a] == pytest.approx(2 * pd.kp[s])
    assert pd.kp[s] == pytest.approx(14.25, abs=0.01)
    np.testing.assert_allclose(pd.action_scale()[i], 0.25 * 88.0 / pd.kp[i])
    # written into MuJoCo as position actuators, never as joint springs
    act = builtin.actuator("left_hip_pitch_joint")
    assert act.gainprm[0] == pytest.approx(pd.kp[i]) and act.biasprm[1] == pytest.approx(-pd.kp[i])
    assert act.biasprm[2] == pytest.approx(-pd.kd[i])
    jid = builtin.joint("left_hip_pitch_joint").id
    assert builtin.dof_armature[builtin.jnt_dofadr[jid]] == pytest.approx(arm)
    assert np.all(builtin.jnt_stiffness == 0) and np.all(builtin.dof_damping == 0)
    np.testing.assert_array_equal(builtin.actuator_ctrlrange[0], builtin.jnt_range[jid])


def test_left_right_figures_are_mirror_images():
    links = {link.name: link for link in C.LINKS}
    for name, left in links.items():
        if not name.startswith("left_"):
            continue
        right = links[name.replace("left_", "right_")]
        assert right.mass == left.mass
        assert right.pos[0] == pytest.approx(left.pos[0]) and right.pos[2] == pytest.approx(left.pos[2])
        assert right.pos[1] == pytest.approx(-left.pos[1], abs=2e-5)  # right shoulder y = −0.10021 vs 0.10022
        assert right.com == pytest.approx((left.com[0], -left.com[1], left.com[2]), abs=1e-9)


def test_stands_one_second_under_pd_hold_on_a_floor(builtin):
    spec = build_g1_spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    z0 = d.qpos[2]
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert abs(d.qpos[2] - z0) < 0.05  # pelvis within 5 cm of its start height: standing, not falling
    up = R.quat_rotate(d.qpos[3:7], np.array([0.0, 0.0, 1.0]))
    assert up[2] > math.cos(math.radians(10))  # pelvis tilted < 10°


def test_no_self_contact_at_stand_keyframe(builtin):
    d = mujoco.MjData(builtin)
    mujoco.mj_resetDataKeyframe(builtin, d, builtin.key("stand").id)
    mujoco.mj_forward(builtin, d)
    assert d.ncon == 0


def test_39_body_variant_order_and_fixed_link_positions(official):
    e = get_embodiment("g1_39")
    m = e.compile()
    assert m.nbody - 1 == 39 == e.num_bodies and m.nq == 36
    assert tuple(m.body(i).name for i in range(1, m.nbody)) == e.body_names
    assert e.body_names[:3] == ("pelvis", "pelvis_contour_link", "left_hip_pitch_link")
    assert e.body_names[-1] == "imu_in_pelvis" and e.body_names[e.body_names.index("left_wrist_yaw_link") + 1] == \
        "left_rubber_hand"
    assert m.body_mass.sum() == pytest.approx(33.341, abs=1e-3)
    # the fixed links sit where the official model has the corresponding sites and merged geoms
    rng = np.random.default_rng(1)
    do, db = mujoco.MjData(official), mujoco.MjData(m)
    adr_o, adr_b = _joint_qpos_adr(official, C.JOINT_NAMES), _joint_qpos_adr(m, C.JOINT_NAMES)
    lo, hi = np.array([link.range for link in C.LINKS[1:]]).T
    # offsets of the merged rubber-hand / head meshes as written in the official file (mesh geom_pos is recentred
    # by the compiler, so read them from the spec)
    ospec = mujoco.MjSpec.from_file(str(fixture_path("g1", "g1.xml")))
    mesh_pos = {g.meshname: np.array(g.pos) for g in ospec.geoms if g.meshname in ("left_rubber_hand", "head_link")}
    for _ in range(50):
        q = rng.uniform(lo, hi)
        do.qpos[adr_o], db.qpos[adr_b] = q, q
        mujoco.mj_kinematics(official, do)
        mujoco.mj_kinematics(m, db)
        np.testing.assert_allclose(db.xpos[m.body("imu_in_torso").id], do.site("imu_in_torso").xpos, atol=1e-3)
        np.testing.assert_allclose(db.xpos[m.body("imu_in_pelvis").id], do.site("imu_in_pelvis").xpos, atol=1e-3)
        for body, mesh, parent in (("left_rubber_hand", "left_rubber_hand", "left_wrist_yaw_link"),
                                   ("head_link", "head_link", "torso_link")):
            pb = official.body(parent).id
            expect = do.xpos[pb] + do.xmat[pb].reshape(3, 3) @ mesh_pos[mesh]
            np.testing.assert_allclose(db.xpos[m.body(body).id], expect, atol=1e-3)
    # d435 is pitched down 0.8308 rad about the torso's y axis
    ang = R.quat_angle_between(db.xquat[m.body("d435_link").id], db.xquat[m.body("torso_link").id])
    assert float(ang) == pytest.approx(0.8307767, abs=1e-6)


def test_official_loader_from_path_env_and_error(tmp_path, monkeypatch):
    g1_dir = fixture_path("g1")
    assert find_official_g1(g1_dir) == g1_dir / "g1.xml"
    spec = load_official_g1(g1_dir, fixed_links=True)
    m = spec.compile()
    assert m.nbody == 40 and m.nmesh == 35
    assert np.all(m.actuator_gainprm[:, 0] == 500.0)  # the official actuators, untouched
    driven = load_official_g1(g1_dir, interprior_pd=True).compile()
    builtin = build_g1_spec().compile()
    assert [driven.actuator(i).name for i in range(driven.nu)] == [builtin.actuator(i).name for i in range(29)]
    np.testing.assert_allclose(driven.actuator_gainprm[:, 0], builtin.actuator_gainprm[:, 0])
    np.testing.assert_allclose(driven.actuator_biasprm[:, :3], builtin.actuator_biasprm[:, :3])
    np.testing.assert_allclose(driven.dof_armature, builtin.dof_armature)
    # MENAGERIE_ROOT=<dir containing unitree_g1/> (a symlink to the fixture folder, nothing copied)
    (tmp_path / "unitree_g1").symlink_to(g1_dir, target_is_directory=True)
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    assert find_official_g1() == tmp_path / "unitree_g1" / "g1.xml"
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path / "nothing_here"))
    monkeypatch.setattr("importlib.util.find_spec", lambda name: None)
    with pytest.raises(FileNotFoundError, match="nothing_here"):
        find_official_g1()
