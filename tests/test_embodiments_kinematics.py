"""Batched forward kinematics equals MuJoCo's own ``mj_kinematics`` (numpy and torch backends)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from interprior.embodiments import get_embodiment
from interprior.embodiments.kinematics import forward_kinematics
from interprior.geometry import rotations as R


def _random_qpos(m, n, seed=0):
    rng = np.random.default_rng(seed)
    q = np.tile(m.qpos0, (n, 1))
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            q[:, a : a + 3] = rng.normal(size=(n, 3))
            q[:, a + 3 : a + 7] = R.quat_normalize(rng.normal(size=(n, 4)))
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            q[:, a : a + 4] = R.quat_normalize(rng.normal(size=(n, 4)))
        else:
            q[:, a] = rng.uniform(-2, 2, size=n)
    return q


def _reference(m, q):
    d = mujoco.MjData(m)
    xp, xq = np.empty((len(q), m.nbody, 3)), np.empty((len(q), m.nbody, 4))
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        xp[t], xq[t] = d.xpos, d.xquat
    return xp, xq


def _anchored_model():
    """Hinges and a ball joint whose anchors are off the body origin, plus a welded body."""
    spec = mujoco.MjSpec()
    b1 = spec.worldbody.add_body(name="a", pos=[0.1, 0.2, 0.3], quat=[0.9, 0.1, 0.3, 0.2])
    b1.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.3, 0.4, 0.5], pos=[0.05, -0.02, 0.1])
    b1.add_geom(size=[0.05, 0, 0])
    b2 = b1.add_body(name="b", pos=[0.0, 0.3, 0.0])
    b2.add_joint(type=mujoco.mjtJoint.mjJNT_BALL, pos=[0.0, -0.1, 0.02])
    b2.add_geom(size=[0.05, 0, 0])
    b3 = b2.add_body(name="c", pos=[0.2, 0.0, 0.0], quat=[0.7, 0.0, 0.7, 0.0])  # welded
    b3.add_geom(size=[0.05, 0, 0])
    return spec.compile()


@pytest.mark.parametrize("name", ["g1", "g1_39", "smplx_humanoid", "anchored"])
@pytest.mark.parametrize("backend", ["mujoco", "array", "torch"])
def test_forward_kinematics_equals_mj_kinematics(name, backend):
    m = _anchored_model() if name == "anchored" else get_embodiment(name).compile()
    q = _random_qpos(m, 64)
    ref_p, ref_q = _reference(m, q)
    if backend == "torch":
        xp, xq = forward_kinematics(m, torch.tensor(q))
        assert isinstance(xp, torch.Tensor)
        xp, xq = xp.numpy(), xq.numpy()
    else:
        xp, xq = forward_kinematics(m, q, backend=backend)
    np.testing.assert_allclose(xp, ref_p, atol=1e-10)
    assert R.quat_angle_between(xq, ref_q).max() < 1e-7


def test_torch_backend_is_differentiable():
    m = get_embodiment("g1").compile()
    q = torch.tensor(_random_qpos(m, 4), requires_grad=True)
    xp, _ = forward_kinematics(m, q)
    xp[:, m.body("left_wrist_yaw_link").id].sum().backward()
    elbow = m.jnt_qposadr[m.joint("left_elbow_joint").id]
    assert torch.all(q.grad[:, elbow] != 0) and torch.all(q.grad[:, m.jnt_qposadr[m.joint("right_elbow_joint").id]] == 0)


def test_bad_shape_is_rejected():
    m = get_embodiment("g1").compile()
    with pytest.raises(ValueError, match="36"):
        forward_kinematics(m, np.zeros((3, 35)))
