"""SMPL-H / SMPL-X parameters -> the 52 bodies of the simulated SMPL-X humanoid, and world transforms of parameters.

**Body-frame convention (written once, verified on the real InterMimic fixtures and ``omomo.xml``).**
The humanoid (``omomo.xml``, PHC ``upright_start``) is z-up; at its rest pose (qpos0: identity root, zero hinges)
every body frame equals the world frame, the body faces +x and its left is +y. The SMPL canonical frame is y-up,
z-forward, +x left. With ``U = UPRIGHT_QUAT_WXYZ = (0.5, 0.5, 0.5, 0.5)`` (maps SMPL axes to humanoid axes:
y->z, z->x, x->y), for every body k with source joint j = ``TO_INTERMIMIC[model_type][k]``::

    body_pos[t, k]  = joint_j(t)                       (world, metres; joint positions of the body model)
    body_quat[t, k] = R_j(t) * U^-1                    (wxyz; R_j = global rotation of SMPL joint j)

so an SMPL body standing upright in a z-up world (``global_orient = U``, zero local pose) gives identity body
quaternions. Local rotations relate as ``exp(dof_k) = U * exp(aa_j) * U^-1``, i.e. the InterMimic ``dof_pos``
exp-map of body k is the SMPL axis-angle of joint j rotated by U (``yup_to_zup``), and
``body_rot = root_rot * exp(dof) * ...`` composes down the tree (formats.md §5.9 item 5). The world frame of the
output is the world frame of the parameters (convert the parameters to z-up first with
:func:`apply_world_transform`).

**World transform of SMPL parameters** (formats.md §7.2): for ``x' = G x + d``, ``R_root' = G R_root``,
``trans' = G (trans + J0) + d - J0`` with the pelvis rest position ``J0(β)``; local joint rotations unchanged.
"""

from __future__ import annotations

import warnings

import numpy as np

from interprior.body_models import skeleton as sk
from interprior.body_models.kinematics import forward_kinematics
from interprior.geometry.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quat,
    matrix_to_axis_angle,
    quat_conjugate,
    quat_mul,
    quat_to_axis_angle,
)

_U_INV = quat_conjugate(sk.UPRIGHT_QUAT_WXYZ)


def smpl_to_humanoid_bodies(pose, trans, betas=None, *, model_type: str = "smplx", body_model=None,
                            rest_joints=None, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """The 52 InterMimic bodies from SMPL-H / SMPL-X parameters.

    Args:
        pose: (T, J, 3) axis-angle [rad], full model layout (J = 52 SMPL-H, 55 SMPL-X), in a z-up world.
        trans: (T, 3) smplx ``transl`` [m] (pelvis = J0(β) + trans).
        betas: (B,) shape, used with ``body_model``.
        model_type: "smplh" or "smplx" (ignored when ``body_model`` is given).
        body_model: a :class:`BodyModel` (joints from its rest skeleton and hand-mean setting); without one, the
            β = 0 mean-shape skeleton of ``model_type`` (no hand mean) with a warning.
        rest_joints: (J, 3) metres, SMPL canonical y-up: override the rest skeleton (e.g. a specific MJCF's).

    Returns:
        body_pos (T, 52, 3) metres, world; body_quat (T, 52, 4) wxyz, body frames as in ``omomo.xml``.
    """
    if body_model is not None:
        model_type = body_model.model_type
    if model_type not in sk.TO_INTERMIMIC:
        raise ValueError(f"the humanoid needs SMPL-H or SMPL-X parameters, got model_type={model_type!r}")
    pose = np.asarray(pose, dtype=np.float64)
    if body_model is not None:
        pose = body_model._with_mean(pose)  # the model's hand-mean setting, as in BodyModel.forward
        rest = body_model.rest_joints(betas) if rest_joints is None else rest_joints
    elif rest_joints is not None:
        rest = rest_joints
    else:
        warnings.warn(f"smpl_to_humanoid_bodies: no body model given, using the beta = 0 mean-shape {model_type} "
                      "skeleton", stacklevel=2)
        rest = sk.mean_shape_rest_joints(model_type)
    # One FK pass directly in the humanoid's terms: InterMimic order is itself a parents-first order of the same
    # tree (jaw/eyes are leaves and drop out), local rotations conjugated by U (an axis-angle rotated by U is a
    # component permutation: yup_to_zup), root rotation R0 U^-1, child offsets rotated by U. Then the FK's global
    # rotations are R_j U^-1 = body_quat and its positions are unchanged, with no gather or product afterwards.
    idx = sk.TO_INTERMIMIC[model_type]
    T = pose.shape[0]
    J = pose.shape[1]
    flat = (idx[:, None] * 3 + np.array([2, 0, 1])[None]).ravel()  # gather + yup_to_zup in one take
    aa = np.take(pose.reshape(T, J * 3), flat, axis=1).reshape(T, len(idx), 3)
    q0 = quat_mul(axis_angle_to_quat(pose[:, 0]), np.broadcast_to(_U_INV, (T, 4)))
    aa[:, 0] = quat_to_axis_angle(q0)
    rest = np.asarray(rest, dtype=np.float64)[idx]
    rest_h = rest[0] + sk.yup_to_zup(rest - rest[0])
    body_pos, body_quat = forward_kinematics(aa, rest_h, sk.INTERMIMIC_PARENTS, trans, dtype=dtype)
    flip = q0[:, 0] < 0  # the log map picked -q0: keep the sign of exp(aa_root) U^-1, i.e. of BodyModel.forward
    if flip.any():
        body_quat[flip] *= -1
    return body_pos, body_quat


def humanoid_rest_offsets(rest_joints, model_type: str = "smplx") -> np.ndarray:
    """Parent-relative body offsets (52, 3) of the humanoid in its z-up body frames, from SMPL rest joints (y-up).

    Row 0 is the pelvis rest position (z-up). This is what a humanoid builder puts in each child body's ``pos``.
    """
    idx = sk.TO_INTERMIMIC[model_type]
    rest = np.asarray(rest_joints, dtype=np.float64)[idx]
    return sk.yup_to_zup(sk.positions_to_offsets(rest, sk.INTERMIMIC_PARENTS))


def humanoid_pose_from_bodies(body_quat: np.ndarray) -> np.ndarray:
    """Inverse rotation map: body_quat (T, 52, 4) wxyz -> SMPL-H axis-angle pose (T, 52, 3) rad (canonical frame).

    ``global_orient = body_quat[:, 0] * U``; each local SMPL rotation is ``U^-1 * exp(dof) * U``.
    """
    from interprior.geometry.rotations import quat_to_axis_angle

    bq = np.asarray(body_quat, dtype=np.float64)
    U = np.broadcast_to(sk.UPRIGHT_QUAT_WXYZ, bq.shape)
    g_smpl = quat_mul(bq, U)  # global SMPL joint rotations, InterMimic order
    par = sk.INTERMIMIC_PARENTS
    loc = g_smpl.copy()
    loc[:, 1:] = quat_mul(quat_conjugate(g_smpl[:, par[1:]]), g_smpl[:, 1:])
    out = np.zeros(bq.shape[:-2] + (52, 3))
    out[:, sk.SMPLH_TO_INTERMIMIC] = quat_to_axis_angle(loc)
    return out


def apply_world_transform(pose, trans, betas, G, d, *, body_model=None, model_type: str | None = None,
                          j0=None) -> tuple[np.ndarray, np.ndarray]:
    """Re-express SMPL parameters in a new world frame ``x' = G x + d`` (formats.md §7.2).

    Args:
        pose: (T, J, 3) axis-angle [rad] (row 0 = global orient; only row 0 changes) or (T, 3) global orient.
        trans: (T, 3) smplx ``transl`` [m].
        betas: (B,) shape (for J0 through ``body_model``).
        G: (3, 3) or (T, 3, 3) rotation matrix; d: (3,) or (T, 3) metres.
        body_model / model_type / j0: where the pelvis rest position J0 (3,) [m, canonical frame] comes from:
            ``j0`` if given, else ``body_model.rest_joints(betas)[0]``, else the β = 0 table of ``model_type``.

    Returns:
        (pose', trans') with ``FK(pose', trans') == G FK(pose, trans) + d`` for every joint.
    """
    pose = np.asarray(pose, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    G = np.asarray(G, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    if not np.allclose(G @ np.swapaxes(G, -1, -2), np.eye(3), atol=1e-6) or np.any(np.linalg.det(G) < 0):
        raise ValueError("G must be a proper rotation matrix (orthonormal, det +1)")
    if j0 is None:
        if body_model is not None:
            j0 = body_model.rest_joints(betas)[0]
        elif model_type is not None:
            warnings.warn("apply_world_transform: J0 from the beta = 0 table (a few cm off for real subjects)",
                          stacklevel=2)
            j0 = sk.mean_shape_rest_joints(model_type)[0]
        else:
            raise ValueError("give j0, body_model or model_type to define the pelvis rest position J0")
    j0 = np.asarray(j0, dtype=np.float64)
    root = pose[:, 0] if pose.ndim == 3 else pose
    R = axis_angle_to_matrix(root)
    new_root = matrix_to_axis_angle(G @ R)
    new_trans = np.einsum("...ij,...j->...i", G, trans + j0) + d - j0
    if pose.ndim == 3:
        out = pose.copy()
        out[:, 0] = new_root
        return out, new_trans
    return new_root, new_trans
