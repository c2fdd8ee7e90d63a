"""The converters' one door to the body models (:mod:`interprior.body_models`, owned by the body-model area).

SMPL-family parameters -> the 52 bodies of the simulated SMPL-X humanoid in InterMimic order. With licensed model
files (``--body-models DIR`` or ``$INTERPRIOR_BODY_MODELS``) the subject's own skeleton J(β) is used (and vertices
are available); without them the β = 0 mean-shape skeleton, recorded per sequence as ``skeleton_kind``.

Frames: ``pose`` (T, J, 3) axis-angle, radians (row 0 global orient, full model layout: 52 SMPL-H / 55 SMPL-X);
``trans`` (T, 3) m (smplx ``transl``: the pelvis sits at ``J0(β) + trans``); results in the parameters' frame.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np

from interprior.body_models import (
    BodyModel,
    MeanShapeWarning,
    apply_world_transform,
    smpl_to_humanoid_bodies,
)


@dataclass(frozen=True)
class HumanoidBodies:
    body_pos: np.ndarray  # (T, 52, 3) m
    body_quat: np.ndarray  # (T, 52, 4) wxyz, humanoid body frames (identity = standing z-up, facing +x)


@functools.lru_cache(maxsize=32)
def load_model(model_type: str, gender: str, body_models_dir: str | None, num_betas: int,
               flat_hand_mean: bool) -> BodyModel:
    """A cached :class:`BodyModel` (the mean-shape fallback is recorded per sequence, so its warning is muted)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeanShapeWarning)
        return BodyModel.load(model_type, gender, body_models_dir, num_betas=num_betas,
                              flat_hand_mean=flat_hand_mean)


def rest_joints(model_type: str, gender: str, betas: np.ndarray, body_models_dir: str | None = None,
                flat_hand_mean: bool = True) -> tuple[np.ndarray, str]:
    """Rest joints (J, 3) m in the model frame (SMPL canonical, y-up) and the skeleton kind used."""
    betas = np.asarray(betas, dtype=np.float64).reshape(-1)
    bm = load_model(model_type, gender, body_models_dir, int(betas.size), bool(flat_hand_mean))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeanShapeWarning)
        return np.asarray(bm.rest_joints(betas), dtype=np.float64), bm.skeleton_kind


def humanoid_bodies(model_type: str, pose: np.ndarray, trans: np.ndarray, rest: np.ndarray,
                    body_model: BodyModel | None = None) -> HumanoidBodies:
    """Posed joints of ``model_type`` on the ``rest`` skeleton (J, 3) mapped to the 52 humanoid bodies; the hand
    mean of ``body_model`` (if any, and not flat) is added to the hand rotations first."""
    body_pos, body_quat = smpl_to_humanoid_bodies(pose, trans, model_type=model_type, body_model=body_model,
                                                  rest_joints=rest)
    return HumanoidBodies(body_pos, body_quat)


def transform_params(pose: np.ndarray, trans: np.ndarray, j0: np.ndarray, G: np.ndarray, d: np.ndarray):
    """World change ``x' = G x + d`` of SMPL parameters about the pelvis ``j0`` (3,) m (formats.md §7.2)."""
    return apply_world_transform(pose, trans, None, G, d, j0=j0)


def decode_pca_hands(model_type: str, gender: str, body_models_dir: str | None, num_betas: int,
                     pose: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray | None:
    """``pose`` (T, J, 3) with its hand joints set from PCA coefficients ``left``/``right`` (T, K) through the
    model's hand basis (mean not added: the forward pass adds it); None without model files."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeanShapeWarning)
        bm = BodyModel.load(model_type, gender, body_models_dir, num_betas=num_betas, flat_hand_mean=False,
                            use_pca=True, num_pca_comps=int(left.shape[1]))
    if bm.skeleton_kind != "model":
        return None
    T = pose.shape[0]
    return bm.full_pose(pose[:, 0], pose[:, 1:22].reshape(T, 63), left, right)


def vertex_min_z(bm: BodyModel, pose: np.ndarray, trans: np.ndarray, betas: np.ndarray,
                 stride: int = 1) -> np.ndarray:
    """Per-frame lowest body-vertex height (T',) m (frames ``::stride``); needs model files."""
    verts, _ = bm.vertices(pose[::stride], trans[::stride], betas, pose_correctives=False)
    return verts[..., 2].min(axis=1).astype(np.float64)
