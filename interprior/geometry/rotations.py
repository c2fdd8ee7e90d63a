"""The one rotation module: quaternions are **wxyz** (scalar first) everywhere inside interprior.

Every function works on numpy arrays and on torch tensors alike (the result has the input's type, dtype
and device) and broadcasts over any leading shape ``(...)``.  Angles are radians.  Rotation matrices act
on column vectors (``v' = R @ v``); a quaternion ``q`` rotates ``v`` as ``q * v * q^-1`` (active,
right-handed).  Axis-angle (the SMPL "pose" and the exponential map) is a 3-vector ``axis * angle``.

Conversions to other conventions (scalar-last xyzw, 6D, Euler angles) exist only for I/O and for the
MuJoCo hinge layout; convert once at the boundary and stay in wxyz afterwards.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

Array = Any  # numpy.ndarray or torch.Tensor

_EPS = 1e-8


def _is_torch(x: Array) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


class _Np:
    stack = staticmethod(lambda xs, axis=-1: np.stack(xs, axis=axis))
    cat = staticmethod(lambda xs, axis=-1: np.concatenate(xs, axis=axis))
    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan2 = staticmethod(np.arctan2)
    acos = staticmethod(np.arccos)
    abs = staticmethod(np.abs)
    where = staticmethod(np.where)
    clip = staticmethod(np.clip)
    sum = staticmethod(lambda x, axis=-1, keepdims=False: np.sum(x, axis=axis, keepdims=keepdims))
    sign = staticmethod(np.sign)
    argmax = staticmethod(lambda x, axis=-1: np.argmax(x, axis=axis))
    take = staticmethod(lambda x, idx, axis: np.take_along_axis(x, idx, axis=axis))
    expand = staticmethod(lambda x, axis: np.expand_dims(x, axis))
    asarray = staticmethod(lambda v, like: np.asarray(v, dtype=like.dtype))
    sinc = staticmethod(lambda x: np.sinc(x / np.pi))


class _Torch:
    def __init__(self) -> None:
        import torch

        self.t = torch
        self.stack = lambda xs, axis=-1: torch.stack(xs, dim=axis)
        self.cat = lambda xs, axis=-1: torch.cat(xs, dim=axis)
        self.sqrt, self.sin, self.cos = torch.sqrt, torch.sin, torch.cos
        self.atan2, self.acos, self.abs, self.where = torch.atan2, torch.acos, torch.abs, torch.where
        self.clip = torch.clamp
        self.sum = lambda x, axis=-1, keepdims=False: torch.sum(x, dim=axis, keepdim=keepdims)
        self.sign = torch.sign
        self.argmax = lambda x, axis=-1: torch.argmax(x, dim=axis)
        self.take = lambda x, idx, axis: torch.take_along_dim(x, idx, dim=axis)
        self.expand = lambda x, axis: x.unsqueeze(axis)
        self.asarray = lambda v, like: torch.as_tensor(v, dtype=like.dtype, device=like.device)
        self.sinc = lambda x: torch.sinc(x / torch.pi)


_TORCH_NS: _Torch | None = None


def _ns(x: Array):
    global _TORCH_NS
    if _is_torch(x):
        if _TORCH_NS is None:
            _TORCH_NS = _Torch()
        return _TORCH_NS
    return _Np


def _as_float(x: Array) -> Array:
    if _is_torch(x):
        return x if x.is_floating_point() else x.double()
    x = np.asarray(x)
    return x if np.issubdtype(x.dtype, np.floating) else x.astype(np.float64)


def _long_f64(x: Array) -> bool:
    """A float64 numpy array of >= 4096 values: where the compiled twins of the numpy expressions pay off."""
    return isinstance(x, np.ndarray) and x.dtype == np.float64 and x.size >= 4096


def _check_last(x: Array, n: int, name: str) -> None:
    if x.shape[-1] != n:
        raise ValueError(f"{name}: expected a trailing dimension of {n}, got shape {tuple(x.shape)}")


# --------------------------------------------------------------------------------------------- basics
def quat_identity(shape: tuple[int, ...] = (), dtype=np.float64) -> np.ndarray:
    """Identity quaternions (wxyz) of shape ``shape + (4,)`` as a numpy array."""
    q = np.zeros(tuple(shape) + (4,), dtype=dtype)
    q[..., 0] = 1.0
    return q


def quat_norm(q: Array) -> Array:
    """Euclidean norm of quaternions ``(..., 4)`` -> ``(...)``."""
    xp = _ns(q)
    return xp.sqrt(xp.sum(q * q, axis=-1))


def quat_normalize(q: Array) -> Array:
    """Unit quaternions ``(..., 4)``; zero quaternions stay zero rather than becoming NaN."""
    q = _as_float(q)
    _check_last(q, 4, "quat")
    xp = _ns(q)
    n = xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    return q / xp.where(n > _EPS, n, xp.asarray(1.0, q))


def quat_standardize(q: Array) -> Array:
    """The same rotation with a non-negative scalar part (q and -q are one rotation)."""
    xp = _ns(q)
    return xp.where(q[..., :1] < 0, -q, q)


def quat_conjugate(q: Array) -> Array:
    """Conjugate (= inverse for unit quaternions) of wxyz quaternions ``(..., 4)``."""
    xp = _ns(q)
    return xp.cat([q[..., :1], -q[..., 1:]], axis=-1)


quat_inverse = quat_conjugate


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product ``a * b`` of wxyz quaternions (apply ``b`` first, then ``a``); broadcasts."""
    if (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and a.dtype == b.dtype
            and a.dtype in (np.float32, np.float64) and a.size >= 4096):
        fast = _numba_kernels()
        if fast is not None:  # long same-shape numpy arrays: one compiled pass, no temporaries
            return fast.quat_mul(a, b)
    xp = _ns(a if _is_torch(a) else b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _cross(a: Array, b: Array) -> Array:
    xp = _ns(a if _is_torch(a) else b)
    return xp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)`` (broadcasting)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def quat_rotate_inverse(q: Array, v: Array) -> Array:
    """Rotate vectors by the inverse of unit quaternions ``q``: expresses world vectors in q's frame."""
    return quat_rotate(quat_conjugate(q), v)


def quat_angle(q: Array) -> Array:
    """Rotation angle in [0, pi] of unit quaternions ``(..., 4)`` -> ``(...)``."""
    xp = _ns(q)
    vn = xp.sqrt(xp.sum(q[..., 1:] * q[..., 1:], axis=-1))
    return 2.0 * xp.atan2(vn, xp.abs(q[..., 0]))


def quat_angle_between(a: Array, b: Array) -> Array:
    """Geodesic angle (radians, [0, pi]) between unit quaternions ``a`` and ``b``."""
    return quat_angle(quat_mul(quat_conjugate(a), b))


# ------------------------------------------------------------------------- axis-angle / exp and log maps
def axis_angle_to_quat(aa: Array) -> Array:
    """Exponential map: axis-angle ``(..., 3)`` (axis * angle, radians) -> unit wxyz quaternion ``(..., 4)``.

    Numerically exact near zero (uses sinc), so zero rotations give the identity.
    """
    aa = _as_float(aa)
    _check_last(aa, 3, "axis_angle")
    if _long_f64(aa):
        fast = _numba_kernels()
        if fast is not None:  # one compiled pass around numpy's sin/cos: the same bits
            return fast.axis_angle_to_quat(aa)
    xp = _ns(aa)
    angle = xp.sqrt(xp.sum(aa * aa, axis=-1, keepdims=True))
    half = 0.5 * angle
    # sin(half)/angle = 0.5 * sinc(half)
    k = 0.5 * xp.sinc(half)
    return xp.cat([xp.cos(half), aa * k], axis=-1)


quat_exp = axis_angle_to_quat


def quat_to_axis_angle(q: Array) -> Array:
    """Log map: unit wxyz quaternion ``(..., 4)`` -> axis-angle ``(..., 3)`` with angle in [0, pi]."""
    q = _as_float(q)
    _check_last(q, 4, "quat")
    if _long_f64(q):
        fast = _numba_kernels()
        if fast is not None:  # one compiled pass around numpy's atan2: the same bits
            return fast.quat_to_axis_angle(q)
    q = quat_standardize(q)
    xp = _ns(q)
    v = q[..., 1:]
    vn = xp.sqrt(xp.sum(v * v, axis=-1, keepdims=True))
    angle = 2.0 * xp.atan2(vn, q[..., :1])
    # angle / vn, with the limit 2 / w as vn -> 0
    small = vn < 1e-7
    safe_vn = xp.where(small, xp.asarray(1.0, q), vn)
    scale = xp.where(small, 2.0 / xp.clip(q[..., :1], 1e-12, None), angle / safe_vn)
    return v * scale


quat_log = quat_to_axis_angle


# ------------------------------------------------------------------------------------------ matrices
def quat_to_matrix(q: Array) -> Array:
    """Unit wxyz quaternions ``(..., 4)`` -> rotation matrices ``(..., 3, 3)``."""
    q = _as_float(q)
    _check_last(q, 4, "quat")
    if _long_f64(q):
        fast = _numba_kernels()
        if fast is not None:  # one compiled pass: the same bits
            return fast.quat_to_matrix(q)
    xp = _ns(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    m = xp.stack(rows, axis=-1)
    return m.reshape(tuple(q.shape[:-1]) + (3, 3))


def matrix_to_quat(m: Array) -> Array:
    """Rotation matrices ``(..., 3, 3)`` -> unit wxyz quaternions ``(..., 4)`` with w >= 0.

    Uses the numerically stable branch (largest of the four candidate magnitudes) per element.
    """
    m = _as_float(m)
    if tuple(m.shape[-2:]) != (3, 3):
        raise ValueError(f"matrix: expected trailing shape (3, 3), got {tuple(m.shape)}")
    if isinstance(m, np.ndarray) and m.dtype in (np.float32, np.float64) and m.size >= 4096:
        fast = _numba_kernels()
        if fast is not None:  # long numpy stacks: one compiled pass (the same bits), no candidate temporaries
            return fast.matrix_to_quat(m)
    xp = _ns(m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cand = xp.stack(
        [
            xp.stack([1 + tr, m21 - m12, m02 - m20, m10 - m01], axis=-1),
            xp.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], axis=-1),
            xp.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], axis=-1),
            xp.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4)
    diag = xp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    best = xp.argmax(diag, axis=-1)
    idx = xp.expand(xp.expand(best, -1), -1)
    if _is_torch(m):
        idx = idx.expand(*best.shape, 1, 4)
    else:
        idx = np.broadcast_to(idx, best.shape + (1, 4))
    q = xp.take(cand, idx, axis=-2)[..., 0, :]
    return quat_standardize(quat_normalize(q))


def axis_angle_to_matrix(aa: Array) -> Array:
    """Axis-angle ``(..., 3)`` -> rotation matrices ``(..., 3, 3)``."""
    return quat_to_matrix(axis_angle_to_quat(aa))


def matrix_to_axis_angle(m: Array) -> Array:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)``."""
    return quat_to_axis_angle(matrix_to_quat(m))


# --------------------------------------------------------------------------------------- 6D and orders
def matrix_to_sixd(m: Array, layout: str = "rows") -> Array:
    """Rotation matrices ``(..., 3, 3)`` -> 6D ``(..., 6)``.

    ``layout="rows"``: the first two rows (pytorch3d / InterAct convention);
    ``layout="columns"``: the first two columns (Zhou et al. 2019).
    """
    xp = _ns(m)
    if layout == "rows":
        return xp.cat([m[..., 0, :], m[..., 1, :]], axis=-1)
    if layout == "columns":
        return xp.cat([m[..., :, 0], m[..., :, 1]], axis=-1)
    raise ValueError(f"layout must be 'rows' or 'columns', got {layout!r}")


def sixd_to_matrix(d6: Array, layout: str = "rows") -> Array:
    """6D ``(..., 6)`` -> rotation matrices by Gram-Schmidt; inverse of :func:`matrix_to_sixd`."""
    d6 = _as_float(d6)
    _check_last(d6, 6, "sixd")
    xp = _ns(d6)

    def unit(v):
        n = xp.sqrt(xp.sum(v * v, axis=-1, keepdims=True))
        return v / xp.clip(n, _EPS, None)

    a = unit(d6[..., :3])
    b = d6[..., 3:]
    b = unit(b - xp.sum(a * b, axis=-1, keepdims=True) * a)
    c = _cross(a, b)
    axis = -2 if layout == "rows" else -1
    if layout not in ("rows", "columns"):
        raise ValueError(f"layout must be 'rows' or 'columns', got {layout!r}")
    return xp.stack([a, b, c], axis=axis)


def xyzw_to_wxyz(q: Array) -> Array:
    """Scalar-last (scipy, Isaac Gym, InterMimic) -> scalar-first (interprior, MuJoCo)."""
    xp = _ns(q)
    return xp.cat([q[..., 3:4], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q: Array) -> Array:
    """Scalar-first (interprior, MuJoCo) -> scalar-last (scipy, Isaac Gym, InterMimic)."""
    xp = _ns(q)
    return xp.cat([q[..., 1:], q[..., :1]], axis=-1)


def quat_to_euler(q: np.ndarray, seq: str = "XYZ") -> np.ndarray:
    """wxyz quaternions -> Euler angles ``(..., 3)`` (scipy ``seq``: upper case = intrinsic).

    Used for MuJoCo's 3-hinge ball joints: hinges x, y, z in a body compose as intrinsic ``"XYZ"``.
    numpy only (offline I/O).
    """
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=np.float64)
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(wxyz_to_xyzw(flat)).as_euler(seq).reshape(q.shape[:-1] + (3,))


def euler_to_quat(angles: np.ndarray, seq: str = "XYZ") -> np.ndarray:
    """Euler angles ``(..., 3)`` (scipy ``seq``) -> wxyz quaternions; numpy only (offline I/O)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(angles, dtype=np.float64)
    q = Rotation.from_euler(seq, a.reshape(-1, 3)).as_quat()
    return xyzw_to_wxyz(q).reshape(a.shape[:-1] + (4,))


# ------------------------------------------------------------------------------- interpolation
def slerp(q0: Array, q1: Array, t: Array | float) -> Array:
    """Spherical linear interpolation between unit wxyz quaternions (shortest path).

    ``t`` in [0, 1] broadcasts against ``q0[..., 0]``.
    """
    xp = _ns(q0)
    t = xp.asarray(t, q0) if not (_is_torch(t) or isinstance(t, np.ndarray)) else t
    if getattr(t, "ndim", 0) == q0.ndim - 1:
        t = xp.expand(t, -1)
    dot = xp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = xp.where(dot < 0, -q1, q1)
    dot = xp.abs(dot)
    theta = xp.acos(xp.clip(dot, -1.0, 1.0))
    s = xp.sin(theta)
    near = s < 1e-6
    safe_s = xp.where(near, xp.asarray(1.0, q0), s)
    w0 = xp.where(near, 1.0 - t, xp.sin((1.0 - t) * theta) / safe_s)
    w1 = xp.where(near, t, xp.sin(t * theta) / safe_s)
    return quat_normalize(w0 * q0 + w1 * q1)


# ----------------------------------------------------------------------------------- heading (yaw)
def heading_angle(q: Array) -> Array:
    """Yaw (radians, about +z) of the body's forward axis +x after rotation by ``q``: ``(..., 4) -> (...)``."""
    xp = _ns(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # rotated x axis: (1 - 2(y^2+z^2), 2(xy + wz), 2(xz - wy))
    return xp.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def yaw_quat(angle: Array) -> Array:
    """Rotations about +z by ``angle`` (radians) -> wxyz quaternions ``(..., 4)``."""
    angle = _as_float(angle)
    xp = _ns(angle)
    zero = angle * 0.0
    half = 0.5 * angle
    return xp.stack([xp.cos(half), zero, zero, xp.sin(half)], axis=-1)


def heading_quat(q: Array) -> Array:
    """The yaw-only part of ``q`` (rotation about +z) as wxyz quaternions."""
    return yaw_quat(heading_angle(q))


def heading_inverse_quat(q: Array) -> Array:
    """Inverse of :func:`heading_quat`: rotates world vectors into the root-centric heading frame."""
    return yaw_quat(-heading_angle(q))


def tan_norm(q: Array) -> Array:
    """The 6D "tangent-normal" rotation feature ``(..., 6)``: the rotated x and z axes (as in AMP/PHC)."""
    xp = _ns(q)
    one = q[..., :1] * 0 + 1
    zero = q[..., :1] * 0
    ex = xp.cat([one, zero, zero], axis=-1)
    ez = xp.cat([zero, zero, one], axis=-1)
    return xp.cat([quat_rotate(q, ex), quat_rotate(q, ez)], axis=-1)


# ------------------------------------------------------------------------------------ velocities
def angular_velocity(q: np.ndarray | Array, fps: float) -> Array:
    """World-frame angular velocity (rad/s) from a quaternion track ``(T, ..., 4)`` sampled at ``fps``.

    Backward differences ``log(q_t * q_{t-1}^-1) * fps`` placed at frame t; frame 0 copies frame 1
    (zero for a single frame).  Shape ``(T, ..., 3)``.
    """
    if isinstance(q, np.ndarray) and q.dtype in (np.float32, np.float64) and q.size >= 4096:
        fast = _numba_kernels()
        if fast is not None:  # long numpy tracks: one compiled pass instead of ~30 array temporaries
            return fast.angular_velocity(q, fps)
    xp = _ns(q)
    if q.shape[0] < 2:
        return q[..., 1:] * 0.0
    dq = quat_mul(q[1:], quat_conjugate(q[:-1]))
    w = quat_to_axis_angle(dq) * fps
    return xp.cat([w[:1], w], axis=0)


def _numba_kernels():
    """The compiled kernels module, or None where numba is not installed (the numpy paths are used then)."""
    from interprior._numba import optional_module

    return optional_module("interprior.geometry._rotations_numba", honour_env=False)


def linear_velocity(p: Array, fps: float) -> Array:
    """Velocity (m/s) from positions ``(T, ..., 3)`` in metres at ``fps``: backward differences, frame 0
    copies frame 1 (zero for a single frame)."""
    xp = _ns(p)
    if p.shape[0] < 2:
        return p * 0.0
    v = (p[1:] - p[:-1]) * fps
    return xp.cat([v[:1], v], axis=0)
