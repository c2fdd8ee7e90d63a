"""Human body models: SMPL / SMPL-H / SMPL-X parameters -> joints, vertices and the simulated humanoid's bodies.

Public API (frames: the parameters' own world unless stated; metres, radians, quaternions wxyz):

Skeleton tables (no model files needed; :mod:`interprior.body_models.skeleton`)
    ``JOINT_NAMES[kind]``, ``PARENTS[kind]`` for kind in "smpl" (24), "smplh" (52), "smplx" (55);
    ``MEAN_SHAPE_REST_JOINTS[kind]`` / ``mean_shape_rest_joints(kind)`` (J, 3) β = 0 rest joints, SMPL canonical
    frame (y-up, z-forward, +x left); ``INTERMIMIC_BODY_NAMES`` (52, ``omomo.xml`` order), ``INTERMIMIC_PARENTS``,
    ``SMPLH_TO_INTERMIMIC`` / ``SMPLX_TO_INTERMIMIC`` (``joints[:, MAP]`` -> InterMimic order),
    ``UPRIGHT_QUAT_WXYZ`` (SMPL canonical -> z-up humanoid frame), ``yup_to_zup`` / ``zup_to_yup``.

Body models (:class:`BodyModel`)
    ``BodyModel.load(model_type, gender="neutral", body_models_dir=None, *, num_betas=10, flat_hand_mean=False,
    use_pca=False, num_pca_comps=6)`` reads the user's licensed files (``--body-models DIR`` or
    ``$INTERPRIOR_BODY_MODELS``, smplx folder layout, .npz/.pkl, chumpy pickles through the safe loader); without
    files it returns the β = 0 mean-shape skeleton (``skeleton_kind == "mean_shape"``, with a warning).
    ``.skeleton_kind`` "model" | "mean_shape"; ``.rest_joints(betas) -> (J, 3)``;
    ``.full_pose(global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose, ...) -> (T, J, 3)``
    (PCA hands decoded when ``use_pca``); ``.forward(pose (T,J,3), trans (T,3), betas) -> joints (T,J,3),
    global rotations (T,J,4)`` (joints-only path: batched rigid FK, equals smplx's joints);
    ``.vertices(pose, trans, betas, pose_correctives=True) -> vertices (T,V,3), joints`` (LBS, model files only);
    ``.faces``; ``.smplx_module()``; ``.describe()`` (provenance record for outputs).

Humanoid and world frames (:mod:`interprior.body_models.humanoid`; convention in its docstring)
    ``smpl_to_humanoid_bodies(pose, trans, betas=None, *, model_type="smplx", body_model=None, rest_joints=None)
    -> body_pos (T, 52, 3), body_quat (T, 52, 4)`` in InterMimic order, body frames as in ``omomo.xml``;
    ``humanoid_pose_from_bodies(body_quat) -> SMPL-H pose (T, 52, 3)``;
    ``humanoid_rest_offsets(rest_joints, model_type) -> (52, 3)`` z-up body offsets for a humanoid builder;
    ``apply_world_transform(pose, trans, betas, G, d, *, body_model=None, model_type=None, j0=None)`` re-expresses
    parameters in ``x' = G x + d`` accounting for the pelvis offset J0(β) (formats.md §7.2).

Kernels and test data
    ``forward_kinematics(local_aa, rest_joints, parents, trans=None, dtype=np.float64)`` (numba, numpy fallback);
    ``write_synthetic_model(out_dir, model_type, gender, ext)`` / ``write_synthetic_models(out_dir)``: synthetic files
    in the exact official layouts, marked synthetic (``is_synthetic(path)``).
"""

from interprior.body_models.body_model import GENDERS, BodyModel, MeanShapeWarning
from interprior.body_models.humanoid import (
    apply_world_transform,
    humanoid_pose_from_bodies,
    humanoid_rest_offsets,
    smpl_to_humanoid_bodies,
)
from interprior.body_models.kinematics import forward_kinematics
from interprior.body_models.model_files import (
    ENV_VAR,
    find_model_file,
    read_model_arrays,
    resolve_body_models_dir,
)
from interprior.body_models.skeleton import (
    INTERMIMIC_BODY_NAMES,
    INTERMIMIC_PARENTS,
    JOINT_NAMES,
    MEAN_SHAPE_REST_JOINTS,
    MODEL_TYPES,
    PARENTS,
    SMPLH_TO_INTERMIMIC,
    SMPLX_TO_INTERMIMIC,
    TO_INTERMIMIC,
    UPRIGHT_QUAT_WXYZ,
    mean_shape_rest_joints,
    yup_to_zup,
    zup_to_yup,
)
from interprior.body_models.synthetic import is_synthetic, write_synthetic_model, write_synthetic_models

__all__ = [
    "BodyModel", "GENDERS", "MeanShapeWarning", "apply_world_transform", "humanoid_pose_from_bodies",
    "humanoid_rest_offsets", "smpl_to_humanoid_bodies", "forward_kinematics", "ENV_VAR", "find_model_file",
    "read_model_arrays", "resolve_body_models_dir", "INTERMIMIC_BODY_NAMES", "INTERMIMIC_PARENTS", "JOINT_NAMES",
    "MEAN_SHAPE_REST_JOINTS", "MODEL_TYPES", "PARENTS", "SMPLH_TO_INTERMIMIC", "SMPLX_TO_INTERMIMIC",
    "TO_INTERMIMIC", "UPRIGHT_QUAT_WXYZ", "mean_shape_rest_joints", "yup_to_zup", "zup_to_yup", "is_synthetic",
    "write_synthetic_model", "write_synthetic_models",
]  # fmt: skip
