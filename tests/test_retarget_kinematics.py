"""Batched torch FK / Jacobians of the retargeter against MuJoCo and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from interprior.retarget import kinematics as K

from interprior.geometry import rotations as R


@pytest.fixture(scope="module")
def g1():
    from interprior.embodiments import get_embodiment

    model = get_embodiment("g1").build_spec().compile()
    return model, K.tree_from_model(model)


def _random_x(tree, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = tree.lower.numpy(), tree.upper.numpy()
    x = np.zeros((n, tree.num_vars))
    x[:, 0:3] = rng.normal(size=(n, 3))
    x[:, 3:6] = rng.normal(size=(n, 3)) * 0.7
    x[:, 6:] = rng.uniform(lo, hi, size=(n, tree.num_dofs))
    ref = R.quat_to_matrix(R.quat_normalize(rng.normal(size=(n, 4))))
    return torch.from_numpy(x), torch.from_numpy(ref)


def test_tree_matches_embodiment(g1):
    model, tree = g1
    from interprior.embodiments import get_embodiment

    emb = get_embodiment("g1")
    assert tree.body_names == tuple(emb.body_names)
    assert tree.dof_names == tuple(emb.dof_names)
    assert tree.num_dofs == 29 and tree.num_vars == 35
    # published G1 ranges (docs/embodiments.md §1.2)
    i = tree.dof_names.index("left_knee_joint")
    assert tree.lower[i].item() == pytest.approx(-0.087267, abs=1e-5)
    assert tree.upper[i].item() == pytest.approx(2.8798, abs=1e-4)


def test_forward_equals_mujoco(g1):
    import mujoco

    model, tree = g1
    x, ref = _random_x(tree, 16)
    fk = K.forward(tree, x, ref)
    d = mujoco.MjData(model)
    for t in range(len(x)):
        rot = ref[t].numpy() @ R.axis_angle_to_matrix(x[t, 3:6].numpy())
        d.qpos[:3], d.qpos[3:7], d.qpos[7:] = x[t, :3].numpy(), R.matrix_to_quat(rot), x[t, 6:].numpy()
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(fk.pos[t].numpy(), d.xpos[1:], atol=1e-12)
        np.testing.assert_allclose(fk.rot[t].numpy(), d.xmat[1:].reshape(-1, 3, 3), atol=1e-12)


def test_point_jacobians_match_finite_differences(g1):
    _, tree = g1
    x, ref = _random_x(tree, 3, seed=1)
    body = torch.tensor([0, 6, 15, 22, 29])
    local = torch.tensor(np.random.default_rng(2).normal(size=(5, 3)) * 0.1)
    fk = K.forward(tree, x, ref)
    pw = K.points_world(fk, body, local)
    J = K.point_jacobian(tree, fk, body, pw)
    eps = 1e-6
    Jn = torch.zeros_like(J)
    for v in range(tree.num_vars):
        xp = x.clone()
        xp[:, v] += eps
        Jn[..., v] = (K.points_world(K.forward(tree, xp, ref), body, local) - pw) / eps
    assert (J - Jn).abs().max() < 1e-5
    # sparse rows give the same numbers
    t = torch.tensor([0, 2, 1])
    k = torch.tensor([4, 1, 3])
    Jr = K.point_jacobian_rows(tree, K.take_frames(fk, t), body[k], pw[t, k])
    assert torch.allclose(Jr, J[t, k], atol=1e-12)
    # directional rows: n . dp/dx, checked against finite differences of n . p
    nrm = torch.nn.functional.normalize(torch.tensor(np.random.default_rng(5).normal(size=(3, 3))), dim=-1)
    Jd = K.normal_jacobian_rows(tree, fk, t, body[k], pw[t, k], nrm)
    assert torch.allclose(Jd, (Jn[t, k] * nrm[:, :, None]).sum(1), atol=1e-5)


def test_points_world_body_by_body_equals_the_gather(g1):
    _, tree = g1
    x, ref = _random_x(tree, 4, seed=6)
    fk = K.forward(tree, x, ref)
    body = torch.sort(torch.randint(0, len(tree.body_names), (80,))).values  # sorted: the body-by-body path
    local = torch.tensor(np.random.default_rng(7).normal(size=(80, 3)) * 0.1)
    expect = fk.pos[:, body] + torch.einsum("nkij,kj->nki", fk.rot[:, body], local)
    assert torch.allclose(K.points_world(fk, body, local), expect, atol=1e-12)
    perm = torch.randperm(80)  # unsorted: the gather path, same points
    assert torch.allclose(K.points_world(fk, body[perm], local[perm]), expect[:, perm], atol=1e-12)


def test_right_jacobian_first_order():
    rng = np.random.default_rng(3)
    v = torch.tensor(rng.normal(size=(8, 3)))
    dv = torch.tensor(rng.normal(size=(8, 3))) * 1e-6
    lhs = K.so3_exp(v + dv)
    rhs = K.so3_exp(v) @ K.so3_exp((K.right_jacobian(v) @ dv[..., None])[..., 0])
    assert (lhs - rhs).abs().max() < 1e-11
    assert torch.allclose(K.right_jacobian(torch.zeros(1, 3, dtype=torch.float64)), torch.eye(3, dtype=torch.float64))


def test_compiled_forward_and_points_equal_the_torch_path(g1):
    if K.compiled_kernels() is None:
        pytest.skip("numba kernels unavailable")
    _, tree = g1
    x, ref = _random_x(tree, 7, seed=5)
    x[0, 3:6] = 0.0  # small-angle branch of the right Jacobian
    a, b = K.forward(tree, x, ref, compiled=True), K.forward(tree, x, ref)
    for f in ("pos", "rot", "axis_w", "anchor_w", "root_jr"):
        assert torch.allclose(getattr(a, f), getattr(b, f), atol=1e-12), f
    body = torch.tensor([0, 6, 6, 15, 29])
    local = torch.tensor(np.random.default_rng(6).normal(size=(5, 3)) * 0.1)
    assert torch.allclose(K.points_world(a, body, local, compiled=True), K.points_world(b, body, local), atol=1e-12)
    # float32 state: the kernel computes in float64 and returns float32
    a32 = K.forward(K.tree_as(tree, torch.float32), x.float(), ref.float(), compiled=True)
    assert a32.pos.dtype == torch.float32 and torch.allclose(a32.pos.double(), b.pos, atol=1e-5)
