"""Assembling canonical sequences on the 52-body SMPL-X humanoid (InterMimic body order).

Every converter ends here: world body poses of the humanoid (T, 52, 3) m / (T, 52, 4) wxyz and the object pose,
in the common frame (z-up, metres), become one :class:`~interprior.reference.schema.Sequence` with velocities and
the 153 hinge angles of the simulated humanoid. The rigid post-corrections (floor shift, heading) are applied
here to body and object tracks alike.
"""

from __future__ import annotations

import functools

import numpy as np

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES, INTERMIMIC_PARENTS
from interprior.geometry import rotations as R
from interprior.reference.schema import (
    ContactTrack,
    Embodiment,
    HumanTrack,
    ObjectTrack,
    Sequence,
    SequenceMeta,
    object_from_poses,
    unit_continuous,
)

from .common import EMBODIMENT

NUM_BODIES = len(INTERMIMIC_BODY_NAMES)  # 52
#: Store the 153 hinge angles (rad, :data:`DOF_NAMES` order) as ``human/dof_pos``.
STORE_DOF_POS = True
HINGE_AXES = ("x", "y", "z")
#: The 153 hinge names ``<Body>_x/_y/_z`` of bodies 1..51 (omomo.xml), in ``dof_pos`` column order.
DOF_NAMES: tuple[str, ...] = tuple(f"{b}_{a}" for b in INTERMIMIC_BODY_NAMES[1:] for a in HINGE_AXES)


@functools.lru_cache(maxsize=1)
def humanoid_embodiment() -> Embodiment:
    """The reference record of the ``smplx_humanoid`` embodiment (from the embodiment registry when present)."""
    try:
        from interprior.embodiments import get_embodiment  # type: ignore[attr-defined]

        emb = get_embodiment(EMBODIMENT).to_reference()
        if list(emb.body_names) == list(INTERMIMIC_BODY_NAMES):
            return emb
    except (ImportError, AttributeError, KeyError):
        pass
    return Embodiment(
        name=EMBODIMENT,
        kind="smplx_humanoid",
        body_names=list(INTERMIMIC_BODY_NAMES),
        parents=INTERMIMIC_PARENTS.astype(np.int32),
        dof_names=list(DOF_NAMES),
        attrs={"body_order": "InterMimic omomo.xml", "dof_convention": "intrinsic XYZ Euler per body (hinges)"},
    )


def local_quats(body_quat: np.ndarray) -> np.ndarray:
    """Parent-relative rotations (T, 51, 4) wxyz of bodies 1..51 from world body rotations (T, 52, 4) wxyz."""
    par = INTERMIMIC_PARENTS[1:]
    return R.quat_mul(R.quat_conjugate(body_quat[:, par]), body_quat[:, 1:])


def euler_xyz(q: np.ndarray) -> np.ndarray:
    """Intrinsic XYZ Euler angles (..., 3) rad of unit wxyz quaternions (..., 4): ``R = Rx(a) Ry(b) Rz(c)``.

    The same angles as ``rotations.quat_to_euler(q, "XYZ")`` (tests compare them), in closed form —
    ``b = asin(R02)``, ``a = atan2(-R12, R22)``, ``c = atan2(-R01, R00)`` with the matrix entries written in q —
    because scipy's generic path was the largest single cost of a conversion (6x slower on 600k rotations).
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = np.clip(2.0 * (x * z + w * y), -1.0, 1.0)
    b = np.arcsin(s)
    a = np.arctan2(2.0 * (w * x - y * z), 1.0 - 2.0 * (x * x + y * y))
    c = np.arctan2(2.0 * (w * z - x * y), 1.0 - 2.0 * (y * y + z * z))
    lock = np.abs(s) > 1.0 - 1e-9  # b = ±90°: only a ± c is defined; put it all in a (c = 0), as scipy does
    if np.any(lock):
        r10, r11 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z)
        a = np.where(lock, np.arctan2(np.sign(s) * r10, r11), a)
        c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def hinge_angles(body_quat: np.ndarray) -> np.ndarray:
    """The 153 hinge angles (T, 153) rad of the MuJoCo humanoid: intrinsic XYZ Euler angles of each local rotation
    (formats.md §5.9 item 5: the three hinges of a body compose as x, then y, then z). Local rotations are formed
    in float32 (the stored precision; ~1e-7 rad), which halves the cost of this step."""
    loc = local_quats(np.asarray(body_quat, dtype=np.float32)).astype(np.float64)
    return euler_xyz(loc).reshape(loc.shape[0], -1)


def hinge_angles_from_smpl(pose: np.ndarray, model_type: str, dtype=np.float64) -> np.ndarray:
    """The 153 hinge angles (T, 153) rad straight from SMPL-H/SMPL-X local axis-angles ``pose`` (T, J, 3): the
    humanoid's local rotation of body k is ``U exp(aa_j) U^-1`` (``interprior.body_models.humanoid``), i.e. the
    SMPL axis-angle with its axes permuted by ``yup_to_zup`` — no quaternion products needed. ``dtype`` is the
    output's (float32: the float64 angles rounded once)."""
    from interprior.body_models.skeleton import TO_INTERMIMIC, yup_to_zup

    idx = TO_INTERMIMIC[model_type][1:]
    T = np.shape(pose)[0]
    fast = R._numba_kernels() if T * len(idx) >= 1024 else None
    if fast is not None:  # compiled: joint gather + y-up -> z-up permutation + exp map + Euler, no temporaries
        return fast.smpl_to_euler_xyz(pose, idx, (2, 0, 1), dtype).reshape(T, -1)
    exp = yup_to_zup(np.asarray(pose, dtype=np.float64)[:, idx])
    return euler_xyz(R.axis_angle_to_quat(exp)).reshape(T, -1).astype(dtype, copy=False)


def hinge_to_local_quats(dof_pos: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hinge_angles`: (T, 153) rad -> local rotations (T, 51, 4) wxyz."""
    dof = np.asarray(dof_pos, dtype=np.float64)
    return R.euler_to_quat(dof.reshape(dof.shape[0], -1, 3), "XYZ")


def rigid_transform(
    G: np.ndarray, d: np.ndarray, pos: np.ndarray, quat: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Apply ``x' = G x + d`` to world positions (..., 3) m and orientations (..., 4) wxyz."""
    G = np.asarray(G, dtype=np.float64)
    if np.array_equal(G, np.eye(3)):  # a pure translation (the floor shift): rotations unchanged
        return np.asarray(pos) + np.asarray(d, dtype=np.float64), np.asarray(quat)
    qg = R.matrix_to_quat(G)
    pos = np.asarray(pos, dtype=np.float64) @ G.T + d
    quat = R.quat_mul(np.broadcast_to(qg, np.shape(quat)), np.asarray(quat, dtype=np.float64))
    return pos, quat


def heading_transform(root_quat0: np.ndarray, pelvis0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World change (G (3, 3), d (3,)) that turns frame 0's humanoid heading (+x body axis, wxyz ``root_quat0``)
    to world +x and moves frame 0's pelvis ``pelvis0`` (3,) m to x = y = 0 (z unchanged)."""
    yaw = float(R.heading_angle(np.asarray(root_quat0, dtype=np.float64)))
    G = R.quat_to_matrix(R.yaw_quat(np.array(-yaw)))
    p = G @ np.asarray(pelvis0, dtype=np.float64)
    return G, np.array([-p[0], -p[1], 0.0])


def _angular_velocity(q: np.ndarray, fps: float) -> np.ndarray:
    """``rotations.angular_velocity`` (rad/s, (T, M, 3)) of a long wxyz track ``q`` (T, M, 4), with its atan2 as
    one SIMD numpy call (``_rotations_numba.angular_velocity_split``, ~3x faster on the 52-body track)."""
    fast = R._numba_kernels() if q.size >= 4096 else None
    return R.angular_velocity(q, fps) if fast is None else fast.angular_velocity_split(q, fps)


def make_sequence(
    sequence_id: str,
    meta: SequenceMeta,
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    *,
    smpl_pose: np.ndarray | None = None,
    smpl_trans: np.ndarray | None = None,
    betas: np.ndarray | None = None,
    contact: ContactTrack | None = None,
    dof_pos: np.ndarray | None = None,
    pos_shift: np.ndarray | None = None,
) -> Sequence:
    """One canonical sequence at ``meta.fps`` from humanoid world poses (T, 52, 3) m / (T, 52, 4) wxyz and the
    object's canonical pose (T, 3) m / (T, 4) wxyz; SMPL parameters are kept as given (T, J, 3) / (T, 3) / (S,).
    ``pos_shift`` (3,) m is added to ``body_pos`` (float64) before it is rounded to float32 (the floor shift, folded
    into that pass; the object pose and SMPL parameters are passed already shifted)."""
    if body_pos.shape[1:] != (NUM_BODIES, 3) or body_quat.shape[1:] != (NUM_BODIES, 4):
        raise ValueError(f"expected (T, {NUM_BODIES}, 3/4) body arrays, got {body_pos.shape} {body_quat.shape}")
    fps = float(meta.fps)
    meta.embodiment = EMBODIMENT
    # Same definition as schema.human_from_poses (unit, sign-continuous quaternions; backward differences, frame 0
    # copies frame 1), computed in float32 — the stored precision — which makes conversion ~2.5x faster.
    fast = R._numba_kernels() if np.size(body_quat) >= 4096 else None
    k = _kernels() if fast is not None else None
    if k is not None:  # float32 positions (+ shift) and their velocity in one pass: the same bits
        pos32, lin32 = k.positions_f32(body_pos, fps, pos_shift)
    else:
        if pos_shift is not None:
            body_pos = np.asarray(body_pos, dtype=np.float64) + np.asarray(pos_shift, dtype=np.float64)
        pos32 = np.ascontiguousarray(body_pos, dtype=np.float32)
        lin32 = R.linear_velocity(pos32, fps) if fast is None else fast.linear_velocity(pos32, fps)
    if fast is not None and np.asarray(body_quat).dtype == np.float64:  # one pass, no float32 copy first
        quat32 = fast.normalize_continuous_f32(body_quat)
    else:
        quat32 = unit_continuous(np.asarray(body_quat, dtype=np.float32))
    human = HumanTrack(
        root_pos=pos32[:, 0].copy(), root_quat=quat32[:, 0].copy(), body_pos=pos32, body_quat=quat32,
        body_lin_vel=lin32,
        body_ang_vel=_angular_velocity(quat32, fps),
        dof_pos=None if not STORE_DOF_POS else np.asarray(
            hinge_angles(body_quat) if dof_pos is None else dof_pos, dtype=np.float32),
        betas=None if betas is None else np.asarray(betas, dtype=np.float32),
        smpl_pose=None if smpl_pose is None else np.asarray(smpl_pose, dtype=np.float32),
        smpl_trans=None if smpl_trans is None else np.asarray(smpl_trans, dtype=np.float32),
    )  # fmt: skip
    return Sequence(
        sequence_id=sequence_id,
        meta=meta,
        human=human,
        object=object_track(obj_pos, obj_quat, fps),
        contact=contact,
    )


def object_track(pos: np.ndarray, quat: np.ndarray, fps: float) -> ObjectTrack:
    """``schema.object_from_poses`` of world poses ``pos`` (T, 3) m / ``quat`` (T, 4) wxyz: tracks shorter than
    1024 frames (where that function runs numpy: ~40 small calls, 0.1-0.2 ms) through the compiled twin
    ``_assemble_numba.object_track`` (the same bits)."""
    T = np.shape(pos)[0]
    k = _kernels() if 2 <= T < 1024 and np.shape(quat) == (T, 4) else None
    if k is None:
        return object_from_poses(pos, quat, fps)
    p32, q32, lin, ang = k.object_track(pos, quat, fps)
    return ObjectTrack(pos=p32, quat=q32, lin_vel=lin, ang_vel=ang)


def _kernels():
    """:mod:`interprior.datasets._assemble_numba`, or None where numba is not installed (numpy path)."""
    from interprior._numba import optional_module

    return optional_module("interprior.datasets._assemble_numba", honour_env=False)
