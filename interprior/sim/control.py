"""Actions -> PD position targets (paper Sec. 3.1), and reference poses -> MuJoCo ``qpos``.

* Humanoid (SMPL-X, 51 joints x 3 hinges ``<Body>_x/_y/_z``): the action is one exponential-map joint target per
  joint, ``a (N, 51, 3)`` rad (axis * angle, local to the parent).  MuJoCo composes the three hinges as
  intrinsic rotations about x, then y, then z, so the hinge targets are the intrinsic XYZ Euler angles of
  ``exp(a)`` (writing the raw exp-map components into the hinges is wrong by up to 0.73 rad; formats.md §5.9).
* G1 (29 hinges): joint-position targets ``default + scale * a`` rad, ``scale = 0.25 * effort_limit / kp``
  (mjlab/BeyondMimic), ``a (N, 29)``.

The PD law itself (kp, kd, torque clamp, armature) lives in the MuJoCo position actuators that
``interprior.embodiments.pd.apply_pd`` writes into the spec, so CPU and Warp backends see identical control.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.geometry import rotations as R


def matrix_to_intrinsic_xyz(m: torch.Tensor | np.ndarray):
    """Rotation matrices (..., 3, 3) -> intrinsic X-Y-Z Euler angles (..., 3) rad, ``R = Rx(a) Ry(b) Rz(c)``.

    From ``R[0,2] = sin b``, ``R[1,2] = -sin a cos b``, ``R[2,2] = cos a cos b``, ``R[0,1] = -cos b sin c``,
    ``R[0,0] = cos b cos c``; b in [-pi/2, pi/2].  Works on torch tensors and numpy arrays.
    """
    if isinstance(m, torch.Tensor):
        a = torch.atan2(-m[..., 1, 2], m[..., 2, 2])
        b = torch.asin(m[..., 0, 2].clamp(-1.0, 1.0))
        c = torch.atan2(-m[..., 0, 1], m[..., 0, 0])
        return torch.stack([a, b, c], dim=-1)
    a = np.arctan2(-m[..., 1, 2], m[..., 2, 2])
    b = np.arcsin(np.clip(m[..., 0, 2], -1.0, 1.0))
    c = np.arctan2(-m[..., 0, 1], m[..., 0, 0])
    return np.stack([a, b, c], axis=-1)


def expmap_to_hinge_angles(expmap):
    """Exponential maps (..., J, 3) rad -> hinge angles (..., J * 3) of ``_x/_y/_z`` hinge triplets."""
    e = matrix_to_intrinsic_xyz(R.axis_angle_to_matrix(expmap))
    return e.reshape(*e.shape[:-2], -1)


@dataclass
class ActionMap:
    """Maps policy actions to actuator targets ``ctrl (N, nu)`` rad.

    kind: "expmap" (humanoid; actions (N, nu/3, 3) or flat (N, nu)) or "joint" (G1; actions (N, nu)).
    scale (nu,) / offset (nu,): ``joint`` targets are ``offset + scale * a``; ``expmap`` targets are
    ``hinges(exp(scale_j * a_j))`` with one scale per hinge triplet (its first entry).
    ctrl_range (nu, 2) or None: targets are clipped to it.
    """

    kind: str
    scale: np.ndarray
    offset: np.ndarray
    ctrl_range: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("expmap", "joint"):
            raise ValueError(f"ActionMap.kind must be 'expmap' or 'joint', got {self.kind!r}")
        self._scale = torch.as_tensor(self.scale, dtype=torch.float32)
        self._offset = torch.as_tensor(self.offset, dtype=torch.float32)
        self._range = None if self.ctrl_range is None else torch.as_tensor(self.ctrl_range, dtype=torch.float32)

    @property
    def action_dim(self) -> int:
        return int(len(self.scale))

    def __call__(self, action: torch.Tensor) -> torch.Tensor:
        a = torch.as_tensor(action, dtype=torch.float32)
        n = a.shape[0]
        if self.kind == "expmap":
            a = a.reshape(n, -1, 3) * self._scale.reshape(-1, 3)[:, :1]
            tgt = expmap_to_hinge_angles(a) + self._offset
        else:
            tgt = self._offset + self._scale * a.reshape(n, -1)
        if self._range is not None:
            tgt = torch.minimum(torch.maximum(tgt, self._range[:, 0]), self._range[:, 1])
        return tgt


def action_map_for(scene, kind: str, scale: float | np.ndarray = 1.0, offset: np.ndarray | None = None) -> ActionMap:
    """An :class:`ActionMap` for a scene: ctrl ranges from the model's limited actuators, offset default 0."""
    m = scene.model
    nu = m.nu
    rng = np.where(m.actuator_ctrllimited[:, None].astype(bool), m.actuator_ctrlrange, [[-np.inf, np.inf]])
    sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (nu,)).copy()
    off = np.zeros(nu) if offset is None else np.asarray(offset, dtype=np.float64)
    return ActionMap(kind, sc, off, rng)


def pd_torque(target, q, qdot, kp, kd, effort_limit):
    """Reference PD law ``clip(kp (target - q) - kd qdot, -limit, limit)`` (N m); arrays broadcast over (N, nu).

    The simulator applies this through position actuators; this function documents and tests that equivalence.
    """
    tau = kp * (target - q) - kd * qdot
    return np.clip(tau, -effort_limit, effort_limit) if isinstance(tau, np.ndarray) else tau.clamp(-effort_limit, effort_limit)
