"""PD (position-actuator) parameters of an embodiment and the one place they are written into an MjSpec.

A :class:`PDConfig` is a per-actuator table: actuator i drives hinge ``names[i]`` with

    torque = clip(kp·(target − q) − kd·q̇, −effort_limit, +effort_limit)      [N·m]

which MuJoCo realises as a ``<position kp kv>`` actuator (gain kp, velocity damping kd) on the joint, with the
torque clamp as the joint's ``actuatorfrcrange`` and the reflected rotor inertia as the joint ``armature``.
Joint ``stiffness``/``damping`` stay **zero**: in MuJoCo those are passive springs towards the zero pose, not PD
drive gains (the Isaac Gym reading of the same MJCF attributes; embodiments.md §2.5).

Units: kp N·m/rad, kd N·m·s/rad, armature kg·m², effort_limit N·m, velocity_limit rad/s (NaN = unspecified).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def pd_from_natural_frequency(armature: float, natural_freq_hz: float, damping_ratio: float) -> tuple[float, float]:
    """PD gains that make a joint of inertia ``armature`` (kg·m²) a 2nd-order system with the given natural
    frequency (Hz) and damping ratio: ``kp = I·ω²``, ``kd = 2·ζ·I·ω`` with ω = 2π·f (the mjlab/BeyondMimic recipe)."""
    omega = 2.0 * math.pi * natural_freq_hz
    return armature * omega**2, 2.0 * damping_ratio * armature * omega


@dataclass(frozen=True)
class PDConfig:
    """Per-actuator PD table; every array is (A,) float64, actuator order = ``names`` (one hinge each)."""

    names: tuple[str, ...]
    kp: np.ndarray
    kd: np.ndarray
    armature: np.ndarray
    effort_limit: np.ndarray
    velocity_limit: np.ndarray
    frictionloss: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.names)
        for field_name in ("kp", "kd", "armature", "effort_limit", "velocity_limit", "frictionloss"):
            v = getattr(self, field_name)
            if v is None:
                continue
            arr = np.array(v, dtype=np.float64)  # a private, read-only copy: registry records are shared
            if arr.shape != (n,):
                raise ValueError(f"PDConfig.{field_name} must have shape ({n},), got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, field_name, arr)
        if np.any(self.kp <= 0) or np.any(self.kd < 0) or np.any(self.effort_limit <= 0):
            raise ValueError("PDConfig needs kp > 0, kd >= 0 and effort_limit > 0 for every actuator")

    @property
    def num_actuators(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def action_scale(self, fraction: float = 0.25) -> np.ndarray:
        """Joint-target scale per actuator, ``fraction·effort_limit/kp`` rad (mjlab ``G1_ACTION_SCALE``)."""
        return fraction * self.effort_limit / self.kp

    def to_dict(self) -> dict:
        """Plain, JSON-able resolved table (saved beside outputs)."""
        out = {"names": list(self.names)}
        for k in ("kp", "kd", "armature", "effort_limit", "velocity_limit", "frictionloss"):
            v = getattr(self, k)
            if v is not None:
                out[k] = [None if not np.isfinite(x) else float(x) for x in v]
        return out


def apply_pd(spec, pd: PDConfig, ctrl_from_joint_range: bool = True) -> None:
    """Add one position actuator per entry of ``pd`` to ``spec`` (a ``mujoco.MjSpec``) and set the joints'
    armature, torque clamp and friction loss; joint stiffness/damping are forced to 0 (see module doc).

    Actuator names equal joint names. ``ctrlrange`` = the joint range when the joint is limited.
    """
    import mujoco

    joints = {j.name: j for j in spec.joints}
    for i, name in enumerate(pd.names):
        if name not in joints:
            raise KeyError(f"PDConfig names joint {name!r}, which the spec does not have")
        j = joints[name]
        j.armature = float(pd.armature[i])
        j.stiffness = np.zeros_like(np.asarray(j.stiffness))  # (mujoco >= 4: polynomial coefficients)
        j.damping = np.zeros_like(np.asarray(j.damping))
        if pd.frictionloss is not None:
            j.frictionloss = float(pd.frictionloss[i])
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-float(pd.effort_limit[i]), float(pd.effort_limit[i])]
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=float(pd.kp[i]), kv=float(pd.kd[i]))
        if ctrl_from_joint_range and j.limited == mujoco.mjtLimited.mjLIMITED_TRUE:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [float(j.range[0]), float(j.range[1])]
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
