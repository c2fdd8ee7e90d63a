"""The batched Gauss-Newton retargeter on synthetic problems with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from interprior.retarget import kinematics as K
from interprior.retarget import refine as RF
from interprior.retarget import solver as SV


def _dense_smooth(T, mv, ma):
    D1 = np.zeros((T - 1, T))
    D1[np.arange(T - 1), np.arange(T - 1)] = -1
    D1[np.arange(T - 1), np.arange(1, T)] = 1
    D2 = np.zeros((T - 2, T))
    for t in range(T - 2):
        D2[t, t:t + 3] = [1, -2, 1]
    return D1.T @ np.diag(mv) @ D1 + D2.T @ np.diag(ma) @ D2


def test_smoothness_operator_and_sequence_boundaries():
    T = 9
    mv, ma = SV.smoothness_weights(T, 0.5, 2.0, starts=np.array([0, 4]))
    assert mv[3] == 0 and ma[2] == 0 and ma[3] == 0 and mv[2] == 0.25 and ma[0] == 4.0
    S = _dense_smooth(T, mv, ma)
    x = np.random.default_rng(0).normal(size=(T, 2))
    np.testing.assert_allclose(SV._smooth_grad(x, mv, ma), S @ x, atol=1e-12)
    np.testing.assert_allclose(SV._smooth_diag(mv, ma, T), np.diag(S), atol=1e-12)
    assert np.all(S[:4, 4:] == 0)  # two sequences are never coupled


def test_pcg_matches_dense_solve():
    rng = np.random.default_rng(1)
    T, n = 12, 5
    A = rng.normal(size=(T, n, n))
    H = A @ A.transpose(0, 2, 1) + np.eye(n)
    g = rng.normal(size=(T, n))
    mv, ma = SV.smoothness_weights(T, 0.3, 1.0)
    d, it = SV._solve_pcg(H, g, mv, ma, tol=1e-12, max_iter=500)
    full = np.zeros((T * n, T * n))
    for t in range(T):
        full[t * n:(t + 1) * n, t * n:(t + 1) * n] = H[t]
    full += np.kron(_dense_smooth(T, mv, ma), np.eye(n))
    np.testing.assert_allclose(d.ravel(), np.linalg.solve(full, -g.ravel()), atol=1e-8)


@pytest.fixture(scope="module")
def robot():
    from interprior.retarget.robot import load_robot

    return load_robot("g1")


def _problem(robot, x_true, stance=None):
    tree = robot.tree
    T = len(x_true)
    ref = torch.eye(3, dtype=torch.float64).expand(T, 3, 3).clone()
    fk = K.forward(tree, x_true, ref)
    targets = K.points_world(fk, robot.kp_body, robot.kp_local)
    nf = robot.sole_local.shape[0]
    st = torch.zeros(T, nf, dtype=torch.bool) if stance is None else stance
    return SV.Problem(
        kp_body=robot.kp_body, kp_local=robot.kp_local, targets=targets,
        kp_w=torch.ones(len(robot.kp_body), 3, dtype=torch.float64), root_ref=ref, stance=st,
        stance_drift=torch.zeros(T, nf, 2, dtype=torch.float64), sole_body=robot.sole_body,
        sole_local=robot.sole_local, hand_kp=torch.tensor([0]), hand_contact=torch.zeros(T, 1, dtype=torch.bool),
        hand_target=torch.zeros(T, 1, 3, dtype=torch.float64), col_body=robot.col_body, col_local=robot.col_local,
        col_radius=robot.col_radius,
    )  # fmt: skip


def _smooth_trajectory(robot, T, seed=0, amp=0.35):
    rng = np.random.default_rng(seed)
    tree = robot.tree
    t = np.linspace(0, 1, T)[:, None]
    mid = 0.5 * (tree.lower.numpy() + tree.upper.numpy())
    half = 0.5 * (tree.upper.numpy() - tree.lower.numpy())
    q = mid * 0.3 + amp * half * np.sin(2 * np.pi * (t * rng.uniform(0.3, 1.0, tree.num_dofs) + rng.uniform(0, 1, tree.num_dofs)))
    x = np.zeros((T, tree.num_vars))
    x[:, 0:3] = np.c_[0.3 * t[:, 0], 0 * t[:, 0], 0.75 + 0 * t[:, 0]]
    x[:, 6:] = np.clip(q, tree.lower.numpy(), tree.upper.numpy())
    return torch.from_numpy(x)


def test_recovers_reachable_keypoints_within_limits(robot):
    x_true = _smooth_trajectory(robot, 40)
    prob = _problem(robot, x_true)
    cfg = SV.SolverConfig(iterations=15, w_floor=0.0, floor_projection=False)
    x, log = SV.solve(robot.tree, prob, cfg)
    fk = K.forward(robot.tree, x, prob.root_ref)
    err = (K.points_world(fk, prob.kp_body, prob.kp_local) - prob.targets).norm(dim=-1)
    assert err.mean() < 0.01, err.mean()
    assert log["cost"][-1] < log["cost"][0]
    q = x[:, 6:]
    assert torch.all(q >= robot.tree.lower) and torch.all(q <= robot.tree.upper)


def test_joint_limits_are_hard_for_unreachable_targets(robot):
    x_true = _smooth_trajectory(robot, 20, seed=4)
    prob = _problem(robot, x_true)
    prob.targets = prob.targets * 1.0
    prob.targets[:, :, 2] += torch.linspace(0, 0.6, len(robot.kp_body))  # stretch the body upwards
    x, _ = SV.solve(robot.tree, prob, SV.SolverConfig(iterations=8))
    q = x[:, 6:]
    assert torch.all(q >= robot.tree.lower) and torch.all(q <= robot.tree.upper)


def test_stance_feet_stay_planted_while_the_target_foot_slides(robot):
    T = 30
    x_true = _smooth_trajectory(robot, T, seed=2, amp=0.05)
    x_true[:, 6:] = 0.0
    x_true[:, 2] = 0.793
    prob = _problem(robot, x_true, stance=torch.ones(T, 2, dtype=torch.bool))
    toe = [robot.kmap.index("left_toe"), robot.kmap.index("right_toe"), robot.kmap.index("left_ankle"),
           robot.kmap.index("right_ankle")]
    prob.targets[:, toe, 0] += torch.linspace(0, 0.15, T)[:, None]  # 5 mm/frame of target sliding
    x, _ = SV.solve(robot.tree, prob, SV.SolverConfig(iterations=12, warmup_iterations=0))
    fk = K.forward(robot.tree, x, prob.root_ref)
    ns = robot.sole_local.shape[1]
    soles = K.points_world(fk, robot.sole_body.repeat_interleave(ns), robot.sole_local.reshape(-1, 3))
    drift = (soles[-1, :, :2] - soles[0, :, :2]).norm(dim=-1).max()
    assert drift < 0.02, drift  # the 15 cm of target motion is refused
    assert soles[..., 2].abs().max() < 0.01  # flat on the floor


def test_stance_runs_break_at_sequence_starts():
    mask = torch.tensor([0, 1, 1, 1, 1, 0, 1, 1], dtype=torch.bool)
    assert SV._run_ids(mask).tolist() == [-1, 0, 0, 0, 0, -1, 1, 1]
    # a batch of two sequences, the second starting at frame 3 while both feet are planted
    assert SV._run_ids(mask, np.array([0, 3])).tolist() == [-1, 0, 0, 1, 1, -1, 2, 2]


def test_floor_projection_is_hard_and_smooth(robot):
    T = 30
    x = torch.zeros(T, robot.tree.num_vars, dtype=torch.float64)
    x[:, 2] = 0.7  # 9 cm too low: the soles are below the floor on every frame
    x[10:20, 2] = 0.6
    prob = _problem(robot, x)
    prob.starts = np.array([0, 15])
    out, lift = RF.lift_above_floor(robot.tree, x, prob)
    fk = K.forward(robot.tree, out, prob.root_ref)
    low = (K.points_world(fk, robot.col_body, robot.col_local)[..., 2] - robot.col_radius).min(1).values
    assert low.min() > -1e-9  # nothing below the floor afterwards
    assert torch.all(lift >= 0) and torch.allclose(out[:, 6:], x[:, 6:])  # only the root height moves
    step = (lift[1:] - lift[:-1]).abs()
    step[14] = 0  # frame 15 starts another sequence: no smoothing across it
    assert lift[0] < lift[12] and step[:3].max() < 1e-9 and step.max() < 0.03  # flat, then a ramp over frames


def test_dof_speed_rows_hand_values_and_sequence_starts():
    T, n = 5, 8
    x = torch.zeros(T, n, dtype=torch.float64)
    x[1:, 6] = 0.5  # dof 0 jumps 0.5 rad between frames 0 and 1 (limit 0.2: 0.3 over)
    x[3:, 7] = -0.3  # dof 1 jumps at frame 3, where a new sequence starts: never a row
    mv, _ = SV.smoothness_weights(T, 0.2, 1.5, starts=np.array([0, 3]))
    cfg = SV.SolverConfig(dof_speed=0.2, w_dof_speed=2.0)
    wv, g_const, cost = SV._dof_speed_rows(x, mv, cfg)
    assert wv.shape == (T - 1, n) and wv[0, 6] == pytest.approx(mv[0] + 4.0)
    assert np.allclose(np.delete(wv, 6, 1), mv[:, None]) and np.allclose(wv[1:, 6], mv[1:])  # only that entry
    assert cost == pytest.approx(4.0 * 0.3**2)
    # full gradient of the rows (first differences with the new weights + constant part) = w^2 (dq - limit) D1'
    grad = SV._smooth_grad(x, torch.from_numpy(wv), torch.zeros(T - 2, dtype=torch.float64)) + g_const
    base = SV._smooth_grad(x, torch.from_numpy(mv), torch.zeros(T - 2, dtype=torch.float64))
    extra = (grad - base).numpy()
    assert extra[1, 6] == pytest.approx(4.0 * 0.3) and extra[0, 6] == pytest.approx(-4.0 * 0.3)
    assert np.abs(np.delete(extra, 6, 1)).max() < 1e-12 and np.abs(extra[2:, 6]).max() < 1e-12
    # inactive: the smoothness weights come back unchanged
    assert SV._dof_speed_rows(x * 0.1, mv, cfg)[0] is mv
