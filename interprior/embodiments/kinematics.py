"""Forward kinematics of a compiled MuJoCo model for whole motion sequences.

Two backends, same result as ``mujoco.mj_kinematics`` (``xpos``/``xquat``) for models made of free, ball and hinge
joints and welded bodies (every embodiment here):

* ``"mujoco"`` — one ``mj_kinematics`` call per frame (C, ~3–6 µs each).  Measured fastest on CPU
  (benchmarks/bench_embodiments.py, one thread, 2-core x86: G1 0.85–2.0×10⁵ frames/s depending on machine load,
  vs 0.5–0.65×10⁵ for the numpy tree walk and about the same for torch-CPU), so it is the default for numpy input;
  the per-frame loop body is the C call itself.
* ``"array"`` — a walk over the tree (Python loop over bodies, vectorised over frames) in numpy or torch; the torch
  path runs on the tensor's device (GPU) and is differentiable, for batched retargeting/optimisation.

Units: metres, radians; quaternions wxyz; world frame; body 0 = world.
"""

from __future__ import annotations

import numpy as np

from interprior.geometry import rotations as R


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def forward_kinematics(model, qpos, backend: str | None = None):
    """Body poses for a batch of configurations.

    model: ``mujoco.MjModel``; qpos (T, nq) numpy or torch, MuJoCo order (free root: position + wxyz quaternion).
    backend: "mujoco" (numpy only; default for numpy) or "array" (default for torch).
    Returns xpos (T, nbody, 3) m and xquat (T, nbody, 4) wxyz, same array type as ``qpos``.
    """
    torch_in = _is_torch(qpos)
    backend = backend or ("array" if torch_in else "mujoco")
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape (T, {model.nq}), got {tuple(qpos.shape)}")
    if backend == "mujoco":
        if torch_in:
            raise ValueError("backend 'mujoco' takes numpy qpos")
        return _fk_mujoco(model, np.asarray(qpos, dtype=np.float64))
    if backend == "array":
        return _fk_array(model, qpos)
    raise ValueError(f"backend must be 'mujoco' or 'array', got {backend!r}")


def _fk_mujoco(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import mujoco

    d = mujoco.MjData(model)
    xpos = np.empty((q.shape[0], model.nbody, 3))
    xquat = np.empty((q.shape[0], model.nbody, 4))
    for t in range(q.shape[0]):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(model, d)
        xpos[t], xquat[t] = d.xpos, d.xquat
    return xpos, xquat


def _fk_array(model, q):
    import mujoco

    if _is_torch(q):
        import torch

        def const(a, n):  # model constant (n,) -> (T, n) on q's device
            return torch.as_tensor(np.asarray(a), dtype=q.dtype, device=q.device).expand(T, n)

        stack = torch.stack
    else:
        q = np.asarray(q, dtype=np.float64)

        def const(a, n):
            return np.broadcast_to(np.asarray(a, dtype=np.float64), (T, n))

        stack = np.stack
    T = q.shape[0]
    xpos, xquat = [const(np.zeros(3), 3)], [const(np.array([1.0, 0.0, 0.0, 0.0]), 4)]
    for b in range(1, model.nbody):
        p = model.body_parentid[b]
        pos = xpos[p] + R.quat_rotate(xquat[p], const(model.body_pos[b], 3))
        quat = R.quat_mul(xquat[p], const(model.body_quat[b], 4))
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            adr, kind = model.jnt_qposadr[j], model.jnt_type[j]
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                pos, quat = q[:, adr : adr + 3], R.quat_normalize(q[:, adr + 3 : adr + 7])
                continue
            if kind == mujoco.mjtJoint.mjJNT_BALL:
                rot = R.quat_normalize(q[:, adr : adr + 4])
            elif kind == mujoco.mjtJoint.mjJNT_HINGE:
                rot = R.axis_angle_to_quat(q[:, adr, None] * const(model.jnt_axis[j], 3))
            else:
                raise NotImplementedError(f"joint type {kind} (slide) is not supported")
            if not np.any(model.jnt_pos[j]):  # joint at the body origin: a pure rotation
                quat = R.quat_mul(quat, rot)
                continue
            jp = const(model.jnt_pos[j], 3)  # rotate about the joint anchor
            anchor = pos + R.quat_rotate(quat, jp)
            quat = R.quat_mul(quat, rot)
            pos = anchor - R.quat_rotate(quat, jp)
        xpos.append(pos)
        xquat.append(R.quat_normalize(quat))
    return stack(xpos, 1), stack(xquat, 1)
