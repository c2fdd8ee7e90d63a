"""The converters' one door to the body models (``interprior.body_models``, owned by the body-model area).

SMPL-family parameters (the source's own frame) -> the 52 bodies of the simulated SMPL-X humanoid in InterMimic
order, world frame. With licensed model files (``--body-models DIR``) the subject's own skeleton J(β) is used;
without them the β = 0 mean-shape skeleton, recorded as ``skeleton_kind = "mean_shape"``.

Frames: ``pose`` (T, J, 3) axis-angle, radians (row 0 global orient); ``trans`` (T, 3) m (smplx ``transl``: the
pelvis sits at ``J0(β) + trans``); results in the parameters' frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from interprior.body_models import skeleton as SK
from interprior.errors import InputError
from interprior.geometry import rotations as R


@dataclass(frozen=True)
class HumanoidBodies:
    body_pos: np.ndarray  # (T, 52, 3) m
    body_quat: np.ndarray  # (T, 52, 4) wxyz, humanoid body frames (identity = standing z-up, facing +x)
    skeleton_kind: str  # "model" | "mean_shape"


@functools.lru_cache(maxsize=16)
def _load_model(model_type: str, gender: str, body_models_dir: str | None, num_betas: int, flat_hand_mean: bool):
    from interprior.body_models import BodyModel  # type: ignore[attr-defined]

    try:
        return BodyModel.load(model_type, gender, body_models_dir=body_models_dir, num_betas=num_betas,
                              flat_hand_mean=flat_hand_mean)
    except FileNotFoundError as exc:
        raise InputError(body_models_dir, f"{model_type}/{gender}", f"body model file not found: {exc}") from exc


def _has_body_model() -> bool:
    try:
        from interprior.body_models import BodyModel  # type: ignore[attr-defined]  # noqa: F401
    except ImportError:
        return False
    return True


def rest_joints(model_type: str, gender: str, betas: np.ndarray, body_models_dir: str | None = None,
                flat_hand_mean: bool = True) -> tuple[np.ndarray, str]:
    """Rest joints (J, 3) m in the model frame (SMPL canonical, y-up) and the skeleton kind used."""
    betas = np.asarray(betas, dtype=np.float64).reshape(-1)
    if _has_body_model():
        bm = _load_model(model_type, gender, body_models_dir, int(betas.size), bool(flat_hand_mean))
        return np.asarray(bm.rest_joints(betas), dtype=np.float64), str(bm.skeleton_kind)
    if body_models_dir:
        raise InputError(body_models_dir, "body_models", "licensed body models need interprior.body_models.BodyModel")
    return SK.mean_shape_rest_joints(model_type), "mean_shape"


def humanoid_bodies(model_type: str, pose: np.ndarray, trans: np.ndarray, rest: np.ndarray) -> HumanoidBodies:
    """Posed joints of ``model_type`` ("smplh" 52 or "smplx" 55 joints) mapped to the 52 humanoid bodies."""
    from interprior.body_models.kinematics import forward_kinematics

    joints, grot = forward_kinematics(pose, rest, SK.PARENTS[model_type], trans, dtype=np.float64)
    idx = SK.TO_INTERMIMIC[model_type]
    up_inv = R.quat_conjugate(SK.UPRIGHT_QUAT_WXYZ)
    body_quat = R.quat_mul(grot[:, idx], np.broadcast_to(up_inv, grot[:, idx].shape))
    return HumanoidBodies(joints[:, idx], body_quat, "")


def transform_params(pose: np.ndarray, trans: np.ndarray, j0: np.ndarray, G: np.ndarray, d: np.ndarray):
    """World change ``x' = G x + d`` applied to SMPL parameters (formats.md §7.2): the global orient is
    left-multiplied by G and ``trans' = G (trans + J0) + d - J0`` (the rotation acts about the pelvis J0)."""
    G = np.asarray(G, dtype=np.float64)
    out = np.array(pose, dtype=np.float64, copy=True)
    out[:, 0] = R.matrix_to_axis_angle(G @ R.axis_angle_to_matrix(out[:, 0]))
    trans2 = (np.asarray(trans, dtype=np.float64) + j0) @ G.T + np.asarray(d, dtype=np.float64) - j0
    return out, trans2
