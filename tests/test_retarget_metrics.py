"""Retargeting metrics on hand-built robot sequences with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from interprior.retarget import metrics as M

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES as NAMES
from interprior.reference.schema import Sequence, SequenceMeta, human_from_poses, object_from_poses


@pytest.fixture(scope="module")
def robot():
    from interprior.retarget.robot import load_robot

    return load_robot("g1")


def _robot_seq(robot, root_xy, root_z, dof=None, fps=30.0):
    T = len(root_z)
    q = np.zeros((T, 29)) if dof is None else dof
    quat = np.tile([1.0, 0, 0, 0], (T, 1))
    from interprior.retarget.pipeline import _mujoco_fk

    qpos = np.concatenate([np.c_[root_xy, root_z], quat, q], 1)
    pos, bq = _mujoco_fk(robot, qpos)
    human = human_from_poses(pos, bq, fps, dof_pos=q.astype(np.float32))
    obj = object_from_poses(np.tile([5.0, 5.0, 0.2], (T, 1)), quat, fps)
    return Sequence("r", SequenceMeta(dataset="t", embodiment="g1", extra={"retarget_scale": 1.0}), human, obj)


def _lowest_sole_z(robot):
    """Root height offset that puts the lowest collision-surface sample exactly on z = 0 at the zero pose (a
    sample is a swept sphere: its lowest point is the centre minus its radius)."""
    import torch
    from interprior.retarget import kinematics as K

    x = torch.zeros(1, robot.tree.num_vars, dtype=torch.float64)
    x[0, 2] = 0.793
    fk = K.forward(robot.tree, x, torch.eye(3, dtype=torch.float64)[None])
    return -float((K.points_world(fk, robot.col_body, robot.col_local)[..., 2] - robot.col_radius).min())


def test_floor_penetration_limits_and_jerk(robot):
    T = 10
    z0 = 0.793 + _lowest_sole_z(robot)  # soles exactly on the floor at the zero pose
    z = np.full(T, z0)
    z[3:5] -= 0.03  # 3 cm into the floor on 2 of 10 frames
    dof = np.zeros((T, 29))
    knee = robot.tree.dof_names.index("left_knee_joint")
    dof[7, knee] = -0.5  # below the -0.087 rad limit
    m = M.robot_metrics(_robot_seq(robot, np.zeros((T, 2)), z, dof), robot)
    assert m["pen_floor_frac"] == pytest.approx(0.2)
    assert m["pen_floor_max_m"] == pytest.approx(0.03, abs=2e-3)
    assert m["limit_violation_frac"] == pytest.approx(0.1)
    assert m["limit_violation_max_rad"] == pytest.approx(0.5 - 0.087267, abs=1e-4)
    # a single 0.5 rad step: third differences 0.5, 1.0, 0.5 (+ the return) -> mean |d3| known exactly
    d3 = np.abs(np.diff(dof, 3, axis=0)).mean()
    assert m["jerk_rad_s3"] == pytest.approx(d3 * 30**3)


def test_floor_penetration_counts_the_foot_sphere_radius(robot):
    """The G1 sole spheres have r = 5 mm (docs/embodiments.md §1.2): with their centres exactly on z = 0 the
    robot is 5 mm into the floor (a centre-only check would report 0)."""
    import torch
    from interprior.retarget import kinematics as K

    foot = torch.isin(robot.col_body, robot.sole_body)
    assert torch.allclose(robot.col_radius[foot], torch.tensor(0.005, dtype=torch.float64), atol=1e-6)
    x = torch.zeros(1, robot.tree.num_vars, dtype=torch.float64)
    fk = K.forward(robot.tree, x, torch.eye(3, dtype=torch.float64)[None])
    centre_z = float(K.points_world(fk, robot.col_body[foot], robot.col_local[foot])[..., 2].min())
    m = M.robot_metrics(_robot_seq(robot, np.zeros((3, 2)), np.full(3, -centre_z)), robot)
    assert m["pen_floor_max_m"] == pytest.approx(0.005, abs=1e-6) and m["pen_floor_frac"] == 0.0


def _source(T, toe_xy_step, fps=30.0):
    """A fake 52-body human: every body at a fixed offset, toes on the floor moving ``toe_xy_step`` m/frame."""
    pos = np.zeros((T, len(NAMES), 3))
    pos[:, :, 2] = 0.9
    for n in ("L_Toe", "R_Toe", "L_Ankle", "R_Ankle"):
        pos[:, NAMES.index(n), 2] = 0.05
        pos[:, NAMES.index(n), 0] = np.arange(T) * toe_xy_step
    pos[:, NAMES.index("R_Toe"), 1] = -0.2
    quat = np.tile([1.0, 0, 0, 0], (T, len(NAMES), 1))
    human = human_from_poses(pos, quat, fps)
    obj = object_from_poses(np.tile([5.0, 5.0, 0.2], (T, 1)), np.tile([1.0, 0, 0, 0], (T, 1)), fps)
    return Sequence("s", SequenceMeta(dataset="t", embodiment="smplx_humanoid"), human, obj)


def test_foot_sliding_against_source_stick_frames(robot):
    T = 12
    z0 = 0.793 + _lowest_sole_z(robot)
    src = _source(T, 0.0)  # source toes stuck on every frame
    slide = _robot_seq(robot, np.c_[np.arange(T) * 0.02, np.zeros(T)], np.full(T, z0))  # robot walks 2 cm/frame
    still = _robot_seq(robot, np.zeros((T, 2)), np.full(T, z0))
    ms = M.retarget_metrics(slide, src, list(NAMES), robot)
    mt = M.retarget_metrics(still, src, list(NAMES), robot)
    assert ms["stick_frames"] == 2 * (T - 1)
    assert ms["foot_sliding_frac"] == pytest.approx(1.0)
    assert mt["foot_sliding_frac"] == 0.0
    moving = M.retarget_metrics(slide, _source(T, 0.05), list(NAMES), robot)  # source itself moves: no stick
    assert moving["stick_frames"] == 0 and moving["foot_sliding_frac"] == 0.0


def test_summarize_weights_by_frames():
    s = M.summarize({"a": {"frames": 10, "foot_sliding_frac": 0.0, "pen_floor_max_m": 0.01},
                     "b": {"frames": 30, "foot_sliding_frac": 0.4, "pen_floor_max_m": 0.03}})
    assert s["foot_sliding_frac"] == pytest.approx(0.3) and s["pen_floor_max_m"] == 0.03 and s["frames"] == 40
