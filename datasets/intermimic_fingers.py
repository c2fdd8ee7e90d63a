"""The mis-indexed finger positions of InterMimic ``OMOMO/`` files (formats.md §5.9 item 3): detection and repair.

SMPL-X joints were mapped with the SMPL-H table, so finger bodies sit at the head, on the other hand, or one finger
off. Detected by reach (a finger body too far from its wrist) or by non-rigid finger bones; repaired by undoing the
map and rebuilding the three never-written right-thumb bodies. Positions in metres, quaternions wxyz, arrays
(T, 52, ...) in InterMimic body order.
"""

from __future__ import annotations

import numpy as np

from interprior.body_models.skeleton import (
    INTERMIMIC_BODY_NAMES,
    INTERMIMIC_PARENTS,
    SMPLH_TO_INTERMIMIC,
    SMPLX_TO_INTERMIMIC,
)
from interprior.geometry import rotations as R

_FINGER_BODIES = np.array([i for i, n in enumerate(INTERMIMIC_BODY_NAMES) if n[2:-1] in
                           ("Index", "Middle", "Pinky", "Ring", "Thumb")])  # fmt: skip
#: A finger body farther than this from its wrist (m) cannot be a finger (real: 0.02-0.20 m).
FINGER_MAX_REACH_M = 0.25
#: Bone-length standard deviation over time (m) above which a finger bone is not rigid.
BONE_STD_TOL_M = 1e-3


#: The wrist of each finger body in ``_FINGER_BODIES``.
_FINGER_WRIST = np.array([INTERMIMIC_BODY_NAMES.index(f"{INTERMIMIC_BODY_NAMES[i][0]}_Wrist") for i in _FINGER_BODIES])
#: The parent of each finger body in ``_FINGER_BODIES``.
_FINGER_PARENT = INTERMIMIC_PARENTS[_FINGER_BODIES].astype(np.int64)


def finger_defect(body_pos: np.ndarray) -> dict:
    """Detect mis-indexed finger positions (T, 52, 3) m: a finger body out of reach of its wrist, or a finger bone
    whose length changes over time. Returns ``{"defective": bool, "max_reach_m", "max_bone_std_m"}``."""
    fast = _kernels() if isinstance(body_pos, np.ndarray) and body_pos.dtype in (np.float32, np.float64) else None
    if fast is not None and body_pos.ndim == 3 and body_pos.shape[1:] == (52, 3) and len(body_pos):
        return _defect(*fast.finger_stats(np.ascontiguousarray(body_pos), _FINGER_BODIES, _FINGER_WRIST,
                                          _FINGER_PARENT))
    return _finger_defect_numpy(body_pos)


def _finger_defect_numpy(body_pos: np.ndarray) -> dict:
    """:func:`finger_defect` in numpy (the fallback, and the reference of ``_intermimic_numba.finger_stats``)."""
    reach = np.linalg.norm(body_pos[:, _FINGER_BODIES] - body_pos[:, _FINGER_WRIST], axis=-1).max()
    bone = np.linalg.norm(body_pos[:, _FINGER_BODIES] - body_pos[:, _FINGER_PARENT], axis=-1)
    std = bone.std(axis=0).max() if bone.shape[0] > 1 else 0.0
    return _defect(float(reach), float(std))


def _defect(reach: float, std: float) -> dict:
    return {"defective": bool(reach > FINGER_MAX_REACH_M or std > BONE_STD_TOL_M), "max_reach_m": reach,
            "max_bone_std_m": std}


_H2SLOT = {int(x): s for s, x in enumerate(SMPLH_TO_INTERMIMIC)}
#: For each InterMimic body, the slot of a defective file that holds its true position (-1: lost).
DEFECT_SOURCE_SLOT = np.array([_H2SLOT.get(int(x), -1) for x in SMPLX_TO_INTERMIMIC], dtype=np.int64)


#: The bodies a defective file never wrote (R_Thumb1..3, parent first), their parents, their left mirrors and
#: the mirrors' parents.
_LOST = np.where(DEFECT_SOURCE_SLOT < 0)[0].astype(np.int64)
_LOST_PARENT = INTERMIMIC_PARENTS[_LOST].astype(np.int64)
_MIRROR = np.array([INTERMIMIC_BODY_NAMES.index("L" + INTERMIMIC_BODY_NAMES[k][1:]) for k in _LOST], dtype=np.int64)
_MIRROR_PARENT = INTERMIMIC_PARENTS[_MIRROR].astype(np.int64)
assert all(p not in _LOST or p in _LOST[:j] for j, p in enumerate(_LOST_PARENT))  # parents come first


def repair_fingers(body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Undo the SMPL-H-map-on-SMPL-X error (formats.md §5.9 item 3) in body positions (T, 52, 3) m.

    Slot ``s`` of a defective file holds SMPL-X joint ``SMPLH_TO_INTERMIMIC[s]``, so every body whose SMPL-X joint
    appears in that map is moved back; the right thumb (SMPL-X 52-54) was never written and is rebuilt by forward
    kinematics from the (correct) body rotations (T, 52, 4) wxyz with the left thumb's offsets mirrored (y -> -y in
    the humanoid body frame, where +y is the body's left).
    """
    fast = _kernels()
    if (fast is not None and body_pos.dtype == np.float64 and body_quat.dtype == np.float64 and body_pos.ndim == 3
            and body_pos.shape[1:] == (52, 3) and body_quat.shape == body_pos.shape[:2] + (4,) and len(body_pos)):
        fixed = np.empty(body_pos.shape)  # the compiled twin of the numpy code below (same bits, ~0.5 -> 0.03 ms)
        fast.repair_fingers_kernel(np.ascontiguousarray(body_pos), np.ascontiguousarray(body_quat), DEFECT_SOURCE_SLOT,
                                   _MIRROR, _MIRROR_PARENT, _LOST, _LOST_PARENT, fixed)
        return fixed
    return _repair_fingers_numpy(body_pos, body_quat)


def _repair_fingers_numpy(body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """:func:`repair_fingers` in numpy (the fallback, and the reference of ``_intermimic_numba.repair_fingers_kernel``)."""
    fixed = body_pos.copy()
    have = DEFECT_SOURCE_SLOT >= 0
    fixed[:, have] = body_pos[:, DEFECT_SOURCE_SLOT[have]]
    # the three mean left-thumb offsets in their parents' frames, mirrored, then rotated by the right parents'
    # rotations at once; only the chain of additions is sequential (R_Thumb2 hangs on the rebuilt R_Thumb1)
    off = R.quat_rotate_inverse(body_quat[:, _MIRROR_PARENT], fixed[:, _MIRROR] - fixed[:, _MIRROR_PARENT])
    off = off.mean(axis=0) * np.array([1.0, -1.0, 1.0])
    step = R.quat_rotate(body_quat[:, _LOST_PARENT], np.broadcast_to(off, (len(fixed),) + off.shape))
    for j, k in enumerate(_LOST):
        fixed[:, k] = fixed[:, _LOST_PARENT[j]] + step[:, j]
    return fixed


def repair_contact_labels(labels: np.ndarray) -> np.ndarray:
    """Apply the same slot correction to per-body contact labels (T, 52); the lost right thumb becomes 0 (unknown)."""
    fixed = labels.copy()
    have = DEFECT_SOURCE_SLOT >= 0
    fixed[:, have] = labels[:, DEFECT_SOURCE_SLOT[have]]
    fixed[:, ~have] = 0
    return fixed



def _kernels():
    """:mod:`interprior.datasets._intermimic_numba`, or None where numba is not installed (numpy path)."""
    from interprior._numba import optional_module

    return optional_module("interprior.datasets._intermimic_numba", honour_env=False)
