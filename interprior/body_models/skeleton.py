"""Kinematic trees of the SMPL family and the β = 0 mean-shape rest skeletons (no model files needed).

Everything here is public, model-file-free knowledge (``docs/embodiments.md`` §2):

* joint names in smplx order for SMPL (24), SMPL-H (52) and SMPL-X (55), and their parent arrays;
* the β = 0 **rest joint positions** (absolute, metres) and parent-relative **offsets**, all in the **SMPL canonical
  frame: y-up, z-forward, +x = the body's left** (the frame the body-model parameters live in). They come from the
  published tables: SMPL from PHC ``smpl_humanoid.xml`` (embodiments.md §2.2), SMPL-X body and hands from
  ProtoMotions ``smplx_humanoid.xml`` (§2.3, stored there in z-up and converted back here with
  ``(x, y, z)_yup = (y, z, x)_zup``);
* ``INTERMIMIC_BODY_NAMES`` — the 52 bodies of InterMimic's simulated SMPL-X humanoid (``omomo.xml`` order, which is
  also the ``.pt`` body order, formats.md §5.4), their parents, and index maps SMPL-H → InterMimic and
  SMPL-X → InterMimic (``joints[..., SMPLX_TO_INTERMIMIC, :]`` gives the 52 bodies in InterMimic order).

Approximations (only used when no licensed model files are present; the output records
``skeleton_kind = "mean_shape"``):

* SMPL-H body joints 0–21 use the SMPL table (SMPL-H shares SMPL's body template); its finger joints are placed
  relative to the SMPL wrists with the SMPL-X finger offsets (no public SMPL-H finger table).
* SMPL-X jaw and eye joints (22–24) are anatomical estimates (no public table); nothing downstream uses them
  except the SMPL-X 55-joint FK itself.

``UPRIGHT_QUAT_WXYZ`` = (0.5, 0.5, 0.5, 0.5) is the rotation from the SMPL canonical frame to the z-up humanoid
body frame of ``omomo.xml`` (x-forward, y-left, z-up; PHC's ``upright_start``): it maps SMPL +y (up) to +z,
SMPL +z (forward) to +x and SMPL +x (left) to +y.
"""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------------------------------- joint names
SMPL_BODY_JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip
"""The 22 body joints shared by SMPL, SMPL-H and SMPL-X (smplx ``JOINT_NAMES[:22]``)."""

_FINGERS = ("index", "middle", "pinky", "ring", "thumb")
LEFT_HAND_JOINT_NAMES: tuple[str, ...] = tuple(f"left_{f}{k}" for f in _FINGERS for k in (1, 2, 3))
RIGHT_HAND_JOINT_NAMES: tuple[str, ...] = tuple(f"right_{f}{k}" for f in _FINGERS for k in (1, 2, 3))

SMPL_JOINT_NAMES: tuple[str, ...] = SMPL_BODY_JOINT_NAMES + ("left_hand", "right_hand")
SMPLH_JOINT_NAMES: tuple[str, ...] = SMPL_BODY_JOINT_NAMES + LEFT_HAND_JOINT_NAMES + RIGHT_HAND_JOINT_NAMES
SMPLX_JOINT_NAMES: tuple[str, ...] = (
    SMPL_BODY_JOINT_NAMES + ("jaw", "left_eye_smplhf", "right_eye_smplhf") + LEFT_HAND_JOINT_NAMES
    + RIGHT_HAND_JOINT_NAMES
)


def _hand_parents(first: int, wrist: int) -> list[int]:
    """Parents of 15 finger joints starting at index ``first``: each finger is [wrist, base, base+1]."""
    out = []
    for f in range(5):
        base = first + 3 * f
        out += [wrist, base, base + 1]
    return out


_BODY_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
SMPL_PARENTS = np.array(_BODY_PARENTS + [20, 21], dtype=np.int64)
SMPLH_PARENTS = np.array(_BODY_PARENTS + _hand_parents(22, 20) + _hand_parents(37, 21), dtype=np.int64)
SMPLX_PARENTS = np.array(
    _BODY_PARENTS + [15, 15, 15] + _hand_parents(25, 20) + _hand_parents(40, 21), dtype=np.int64
)

JOINT_NAMES: dict[str, tuple[str, ...]] = {
    "smpl": SMPL_JOINT_NAMES, "smplh": SMPLH_JOINT_NAMES, "smplx": SMPLX_JOINT_NAMES,
}  # fmt: skip
PARENTS: dict[str, np.ndarray] = {"smpl": SMPL_PARENTS, "smplh": SMPLH_PARENTS, "smplx": SMPLX_PARENTS}
MODEL_TYPES: tuple[str, ...] = ("smpl", "smplh", "smplx")

# ------------------------------------------------------------------------ β = 0 rest offsets (SMPL canonical, y-up)
# SMPL (embodiments.md §2.2, PHC smpl_humanoid.xml), y-up. Row 0 is the ABSOLUTE pelvis J0; rows 1.. are J_i - J_parent.
_SMPL_OFFSETS_YUP = np.array([
    [-0.0018, -0.2233, +0.0282], [+0.0695, -0.0914, -0.0068], [-0.0677, -0.0905, -0.0043],
    [-0.0025, +0.1090, -0.0267], [+0.0343, -0.3752, -0.0045], [-0.0383, -0.3826, -0.0089],
    [+0.0055, +0.1352, +0.0011], [-0.0136, -0.3980, -0.0437], [+0.0158, -0.3984, -0.0423],
    [+0.0015, +0.0529, +0.0254], [+0.0264, -0.0558, +0.1193], [-0.0254, -0.0481, +0.1233],
    [-0.0028, +0.2139, -0.0429], [+0.0788, +0.1217, -0.0341], [-0.0818, +0.1188, -0.0386],
    [+0.0052, +0.0650, +0.0513], [+0.0910, +0.0305, -0.0089], [-0.0960, +0.0326, -0.0091],
    [+0.2596, -0.0128, -0.0275], [-0.2537, -0.0133, -0.0214], [+0.2492, +0.0090, -0.0012],
    [-0.2553, +0.0078, -0.0056], [+0.0840, -0.0082, -0.0149], [-0.0846, -0.0061, -0.0103],
])  # fmt: skip

# SMPL-X body (embodiments.md §2.3, ProtoMotions smplx_humanoid.xml) as printed there: z-up (x fwd, y left, z up).
_SMPLX_BODY_OFFSETS_ZUP = np.array([
    [0.0, 0.0, 0.0],  # pelvis: placeholder, the absolute J0 below is already y-up
    [-0.0260, +0.0582, -0.0928], [-0.0213, -0.0633, -0.1039], [-0.0276, -0.0028, +0.1099],
    [-0.0094, +0.0547, -0.3788], [-0.0168, -0.0442, -0.3624], [-0.0059, +0.0094, +0.1319],
    [-0.0319, -0.0435, -0.4031], [-0.0202, +0.0154, -0.4107], [+0.0284, -0.0113, +0.0522],
    [+0.1182, +0.0473, -0.0580], [+0.1190, -0.0388, -0.0583], [-0.0316, -0.0122, +0.1652],
    [-0.0072, +0.0464, +0.0849], [-0.0134, -0.0477, +0.0843], [+0.0207, +0.0248, +0.1605],
    [-0.0155, +0.1192, +0.0577], [-0.0127, -0.1026, +0.0535], [-0.0425, +0.2541, -0.0722],
    [-0.0265, -0.2711, -0.0365], [-0.0025, +0.2520, +0.0232], [-0.0153, -0.2493, -0.0045],
])  # fmt: skip
_SMPLX_PELVIS_YUP = np.array([+0.0031, -0.3514, +0.0120])

# SMPL-X fingers (embodiments.md §2.3 hand table), z-up, order index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3.
_SMPLX_LEFT_HAND_ZUP = np.array([
    [0.0194, 0.1019, -0.0087], [0.0030, 0.0319, 0.0022], [0.0001, 0.0225, -0.0024],
    [-0.0040, 0.1094, -0.0063], [-0.0040, 0.0306, 0.0008], [-0.0041, 0.0235, -0.0020],
    [-0.0437, 0.0840, -0.0145], [-0.0120, 0.0155, -0.0011], [-0.0112, 0.0155, -0.0017],
    [-0.0273, 0.0974, -0.0093], [-0.0053, 0.0280, 0.0015], [-0.0071, 0.0228, -0.0015],
    [0.0256, 0.0406, -0.0180], [0.0250, 0.0170, 0.0010], [0.0155, 0.0205, -0.0052],
])  # fmt: skip
_SMPLX_RIGHT_HAND_ZUP = np.array([
    [0.0196, -0.0999, -0.0118], [0.0030, -0.0319, 0.0022], [0.0001, -0.0225, -0.0023],
    [-0.0037, -0.1074, -0.0094], [-0.0040, -0.0306, 0.0008], [-0.0041, -0.0235, -0.0020],
    [-0.0435, -0.0820, -0.0176], [-0.0120, -0.0155, -0.0011], [-0.0112, -0.0155, -0.0017],
    [-0.0271, -0.0954, -0.0124], [-0.0053, -0.0280, 0.0015], [-0.0071, -0.0228, -0.0015],
    [0.0259, -0.0386, -0.0211], [0.0250, -0.0170, 0.0010], [0.0155, -0.0205, -0.0052],
])  # fmt: skip

# SMPL-X jaw / eyes relative to the head joint, y-up. [approximate: anatomical estimate, no public table]
_SMPLX_FACE_YUP = np.array([[0.0, -0.015, 0.030], [+0.031, 0.055, 0.085], [-0.031, 0.055, 0.085]])


def zup_to_yup(v: np.ndarray) -> np.ndarray:
    """Vectors from the z-up humanoid frame (x fwd, y left, z up) to the SMPL canonical frame (y-up, z fwd, x left).

    ``(x, y, z)_yup = (y, z, x)_zup``; this is the rotation ``UPRIGHT_QUAT_WXYZ⁻¹``. Shape (..., 3), metres.
    """
    v = np.asarray(v, dtype=np.float64)
    return v[..., [1, 2, 0]]


def yup_to_zup(v: np.ndarray) -> np.ndarray:
    """Vectors from the SMPL canonical frame (y-up) to the z-up humanoid frame: ``(x, y, z)_zup = (z, x, y)_yup``."""
    v = np.asarray(v, dtype=np.float64)
    return v[..., [2, 0, 1]]


UPRIGHT_QUAT_WXYZ = np.array([0.5, 0.5, 0.5, 0.5])
"""wxyz rotation SMPL canonical (y-up) → z-up humanoid body frame: R·(0,1,0) = (0,0,1), R·(0,0,1) = (1,0,0)."""


def _build_offsets() -> dict[str, np.ndarray]:
    smpl = _SMPL_OFFSETS_YUP.copy()
    sx_body = zup_to_yup(_SMPLX_BODY_OFFSETS_ZUP)
    sx_body[0] = _SMPLX_PELVIS_YUP
    lh, rh = zup_to_yup(_SMPLX_LEFT_HAND_ZUP), zup_to_yup(_SMPLX_RIGHT_HAND_ZUP)
    smplx = np.concatenate([sx_body, _SMPLX_FACE_YUP, lh, rh], axis=0)
    smplh = np.concatenate([smpl[:22], lh, rh], axis=0)
    return {"smpl": smpl, "smplh": smplh, "smplx": smplx}


MEAN_SHAPE_OFFSETS: dict[str, np.ndarray] = _build_offsets()
"""β = 0 parent-relative offsets (J, 3), metres, SMPL canonical y-up; row 0 is the absolute pelvis J0."""


def offsets_to_positions(offsets: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Absolute rest positions from parent-relative offsets (row 0 absolute). (..., J, 3) -> (..., J, 3), metres."""
    offsets = np.asarray(offsets, dtype=np.float64)
    pos = np.empty_like(offsets)
    for j, p in enumerate(parents):
        pos[..., j, :] = offsets[..., j, :] if p < 0 else pos[..., p, :] + offsets[..., j, :]
    return pos


def positions_to_offsets(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Parent-relative offsets (row 0 kept absolute) from rest positions. (..., J, 3) metres."""
    positions = np.asarray(positions, dtype=np.float64)
    out = positions.copy()
    par = np.asarray(parents)
    out[..., 1:, :] = positions[..., 1:, :] - positions[..., par[1:], :]
    return out


MEAN_SHAPE_REST_JOINTS: dict[str, np.ndarray] = {
    k: offsets_to_positions(v, PARENTS[k]) for k, v in MEAN_SHAPE_OFFSETS.items()
}
"""β = 0 absolute rest joint positions (J, 3), metres, SMPL canonical frame (y-up, z-forward, +x left)."""


def mean_shape_rest_joints(model_type: str) -> np.ndarray:
    """Copy of the β = 0 rest joints (J, 3), metres, SMPL canonical y-up, for 'smpl' | 'smplh' | 'smplx'."""
    if model_type not in MEAN_SHAPE_REST_JOINTS:
        raise ValueError(f"model_type must be one of {MODEL_TYPES}, got {model_type!r}")
    return MEAN_SHAPE_REST_JOINTS[model_type].copy()


# ---------------------------------------------------------------------------------- InterMimic 52-body humanoid
_MJ_FINGERS = ("Index", "Middle", "Pinky", "Ring", "Thumb")
_MJ_LHAND = tuple(f"L_{f}{k}" for f in _MJ_FINGERS for k in (1, 2, 3))
_MJ_RHAND = tuple(f"R_{f}{k}" for f in _MJ_FINGERS for k in (1, 2, 3))
INTERMIMIC_BODY_NAMES: tuple[str, ...] = (
    ("Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe", "Torso", "Spine",
     "Chest", "Neck", "Head", "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist") + _MJ_LHAND
    + ("R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist") + _MJ_RHAND
)  # fmt: skip
"""The 52 bodies of InterMimic's SMPL-X humanoid in ``omomo.xml`` depth-first order (= the ``.pt`` body order)."""

SMPLH_TO_INTERMIMIC = np.array(
    [0, 1, 4, 7, 10, 2, 5, 8, 11, 3, 6, 9, 12, 15, 13, 16, 18, 20] + list(range(22, 37))
    + [14, 17, 19, 21] + list(range(37, 52)), dtype=np.int64,
)  # fmt: skip
"""``smpl_2_mujoco``: InterMimic body k is SMPL-H joint ``SMPLH_TO_INTERMIMIC[k]`` (formats.md §5.4)."""

SMPLX_TO_INTERMIMIC = np.where(SMPLH_TO_INTERMIMIC >= 22, SMPLH_TO_INTERMIMIC + 3, SMPLH_TO_INTERMIMIC)
"""InterMimic body k is SMPL-X joint ``SMPLX_TO_INTERMIMIC[k]`` (hands shifted past jaw/eyes 22–24)."""

SMPLH_FROM_SMPLX = np.array(list(range(22)) + list(range(25, 55)), dtype=np.int64)
"""SMPL-X joint ids of the 52 SMPL-H joints (drop jaw and eyes)."""


def _reindex_parents(parents: np.ndarray, order: np.ndarray) -> np.ndarray:
    inv = {int(src): k for k, src in enumerate(order)}
    return np.array([-1 if parents[src] < 0 else inv[int(parents[src])] for src in order], dtype=np.int64)


INTERMIMIC_PARENTS = _reindex_parents(SMPLH_PARENTS, SMPLH_TO_INTERMIMIC)
"""Parent of each InterMimic body in InterMimic order (-1 for the pelvis)."""

TO_INTERMIMIC: dict[str, np.ndarray] = {"smplh": SMPLH_TO_INTERMIMIC, "smplx": SMPLX_TO_INTERMIMIC}

INTERMIMIC_LEFT_HAND = tuple(range(17, 33))
"""InterMimic body positions of the left wrist and fingers (InterMimic hard-codes ``range(17, 33)``)."""
INTERMIMIC_RIGHT_HAND = tuple(range(36, 52))
"""InterMimic body positions of the right wrist and fingers (``range(36, 52)``)."""

__all__ = [
    "SMPL_BODY_JOINT_NAMES", "SMPL_JOINT_NAMES", "SMPLH_JOINT_NAMES", "SMPLX_JOINT_NAMES",
    "LEFT_HAND_JOINT_NAMES", "RIGHT_HAND_JOINT_NAMES", "JOINT_NAMES", "PARENTS", "MODEL_TYPES",
    "SMPL_PARENTS", "SMPLH_PARENTS", "SMPLX_PARENTS", "MEAN_SHAPE_OFFSETS", "MEAN_SHAPE_REST_JOINTS",
    "mean_shape_rest_joints", "offsets_to_positions", "positions_to_offsets", "zup_to_yup", "yup_to_zup",
    "UPRIGHT_QUAT_WXYZ", "INTERMIMIC_BODY_NAMES", "INTERMIMIC_PARENTS", "SMPLH_TO_INTERMIMIC",
    "SMPLX_TO_INTERMIMIC", "SMPLH_FROM_SMPLX", "TO_INTERMIMIC", "INTERMIMIC_LEFT_HAND", "INTERMIMIC_RIGHT_HAND",
]  # fmt: skip
