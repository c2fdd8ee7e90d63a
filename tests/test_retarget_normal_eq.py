"""Compiled Gauss-Newton row kernels against the torch reference path (itself checked against finite differences
and MuJoCo in test_retarget_kinematics.py) and against hand-built Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from interprior.retarget import kinematics as K
from interprior.retarget import normal_eq as NE
from interprior.retarget import solver as SV

from interprior.geometry import rotations as R

pytestmark = pytest.mark.skipif(NE.kernels() is None, reason="numba kernels unavailable")


@pytest.fixture(scope="module")
def robot():
    from interprior.retarget.robot import load_robot

    return load_robot("g1")


def _state(tree, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = tree.lower.numpy(), tree.upper.numpy()
    x = np.zeros((n, tree.num_vars))
    x[:, 0:3] = rng.normal(size=(n, 3)) * 0.3
    x[:, 3:6] = rng.normal(size=(n, 3)) * 0.5
    x[:, 6:] = rng.uniform(lo, hi, size=(n, tree.num_dofs))
    ref = R.quat_to_matrix(R.quat_normalize(rng.normal(size=(n, 4))))
    x, ref = torch.from_numpy(x), torch.from_numpy(ref)
    return x, ref, K.forward(tree, x, ref)


def _both(tree, fk, fill):
    out = []
    for kern in (True, False):
        ne = NE.NormalEquations(tree, fk, use_kernels=kern)
        fill(ne)
        ne.finish()
        out.append(ne)
    return out


def test_dof_chains_list_the_ancestor_dofs(robot):
    tree = robot.tree
    chain, lens = NE.dof_chains(tree)
    b = tree.body_index("left_ankle_roll_link")
    assert [tree.dof_names[d] for d in chain[b, : lens[b]]] == [
        "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
        "left_ankle_pitch_joint", "left_ankle_roll_joint"]  # fmt: skip
    assert lens[0] == 0 and np.all(chain[0] == -1)  # pelvis: root variables only
    assert NE.dof_chains(tree)[0] is chain  # cached


def test_point_rows_equal_the_dense_jacobian(robot):
    tree = robot.tree
    x, ref, fk = _state(tree, 5)
    rng = np.random.default_rng(3)
    body = torch.tensor([0, 3, 6, 14, 22, 28])
    pw = K.points_world(fk, body, torch.from_numpy(rng.normal(size=(6, 3)) * 0.1))
    target = pw + torch.from_numpy(rng.normal(size=pw.shape) * 0.05)
    w = torch.from_numpy(rng.uniform(0.5, 2.0, size=(5, 6, 3)))
    w[1, 2] = 0.0  # an inactive point
    a, b = _both(tree, fk, lambda ne: ne.points(pw, body, target, w))
    # hand-built from the (finite-difference checked) dense point Jacobian
    J = (K.point_jacobian(tree, fk, body, pw) * w[..., None]).reshape(5, -1, tree.num_vars)
    r = ((pw - target) * w).reshape(5, -1)
    np.testing.assert_allclose(a.H.numpy(), (J.transpose(1, 2) @ J).numpy(), atol=1e-10)
    np.testing.assert_allclose(a.g.numpy(), (J.transpose(1, 2) @ r[..., None])[..., 0].numpy(), atol=1e-10)
    np.testing.assert_allclose(a.H.numpy(), b.H.numpy(), atol=1e-10)
    assert a.cost == pytest.approx(float((r * r).sum()), rel=1e-12)


def test_directional_rows_pairs_and_their_step_dot(robot):
    tree = robot.tree
    x, ref, fk = _state(tree, 4, seed=1)
    rng = np.random.default_rng(4)
    M = 40
    t = torch.from_numpy(np.sort(rng.integers(0, 4, M)))
    ba, bb = torch.from_numpy(rng.integers(0, 30, M)), torch.from_numpy(rng.integers(0, 30, M))
    pa, pb = torch.from_numpy(rng.normal(size=(M, 3))), torch.from_numpy(rng.normal(size=(M, 3)))
    nrm = torch.nn.functional.normalize(torch.from_numpy(rng.normal(size=(M, 3))), dim=-1)
    res = torch.from_numpy(rng.normal(size=M) * 0.01)

    def fill(ne):
        ne.directional(t[:20], ba[:20], pa[:20], nrm[:20], res[:20], 3.0)  # single points
        ne.directional(t[20:], ba[20:], pa[20:], nrm[20:], res[20:], 2.0, bb[20:], pb[20:])  # pairs

    a, b = _both(tree, fk, fill)
    np.testing.assert_allclose(a.H.numpy(), b.H.numpy(), atol=1e-10)
    np.testing.assert_allclose(a.g.numpy(), b.g.numpy(), atol=1e-12)
    assert a.cost == pytest.approx(b.cost, rel=1e-12)
    # a pair on the same body at the same point has a zero row: rigid motion does not change their distance
    z = _both(tree, fk, lambda ne: ne.directional(t[:3], ba[:3], pa[:3], nrm[:3], res[:3], 1.0, ba[:3], pa[:3]))
    assert float(z[0].H.abs().max()) < 1e-12 and float(z[0].g.abs().max()) < 1e-12
    d = torch.from_numpy(rng.normal(size=(4, tree.num_vars)))
    np.testing.assert_allclose(a.directional_dot(t, ba, pa, nrm, d, bb, pb).numpy(),
                               b.directional_dot(t, ba, pa, nrm, d, bb, pb).numpy(), atol=1e-12)  # fmt: skip


def test_fused_self_collision_equals_the_torch_rows(robot):
    tree = robot.tree
    x, ref, fk = _state(tree, 24, seed=2)
    margin, w = 0.01, 20.0

    def torch_rows(ne):
        sb, sl, sr, ia, ib = robot.self_pairs
        sw = K.points_world(fk, sb, sl)
        pa, pb = sw[:, ia], sw[:, ib]
        dv = pa - pb
        dist = (dv * dv).sum(-1).sqrt().clamp(min=1e-9)
        gap = dist - sr[ia] - sr[ib]
        tt, qq = torch.nonzero(gap < margin, as_tuple=True)
        ne.directional(tt, sb[ia][qq], pa[tt, qq], dv[tt, qq] / dist[tt, qq, None], gap[tt, qq] - margin, w,
                       sb[ib][qq], pb[tt, qq])  # fmt: skip
        tt, ba, bb, p, nw, r = SV._sphere_box_rows(fk, sw, robot.self_pairs, robot.self_boxes, margin)
        ne.directional(tt, ba, p, nw, r, w, bb, p)
        return len(tt)

    ref_ne = NE.NormalEquations(tree, fk, use_kernels=False)
    n_box = torch_rows(ref_ne)
    ref_ne.finish()
    ker = NE.NormalEquations(tree, fk)
    ker.self_collision(robot.self_pairs, robot.self_boxes, margin, w)
    ker.finish()
    assert n_box > 0 and ref_ne.cost > 0  # random poses do collide
    np.testing.assert_allclose(ker.H.numpy(), ref_ne.H.numpy(), atol=1e-8)
    np.testing.assert_allclose(ker.g.numpy(), ref_ne.g.numpy(), atol=1e-9)
    assert ker.cost == pytest.approx(ref_ne.cost, rel=1e-10)
