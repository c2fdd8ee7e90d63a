"""The shared tail of every SMPL-family converter: source-frame parameters -> one canonical sequence.

Order of operations (formats.md §7): axis change ``G`` of the source (SMPL parameters rotated about the pelvis
J0, §7.2), forward kinematics onto the 52 humanoid bodies, object pose change, floor shift (rule recorded), and
the optional heading canonicalisation — the last two are one rigid world change applied to bodies, object and
SMPL parameters alike.
"""

from __future__ import annotations

import numpy as np

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES
from interprior.geometry import rotations as R
from interprior.reference.schema import ObjectMesh, Sequence, SequenceMeta

from .assemble import heading_transform, hinge_angles_from_smpl, make_sequence, rigid_transform
from .body import humanoid_bodies, load_model, transform_params, vertex_min_z
from .common import ConvertOptions, joint_floor_height, object_min_z

FOOT_BODIES = tuple(INTERMIMIC_BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe"))


def smpl_sequence(
    *,
    sequence_id: str,
    meta: SequenceMeta,
    model_type: str,
    pose: np.ndarray,
    trans: np.ndarray,
    betas: np.ndarray,
    rest: np.ndarray,
    skeleton_kind: str,
    G: np.ndarray,
    mesh: ObjectMesh,
    obj_pos: np.ndarray,
    obj_rot: np.ndarray,
    options: ConvertOptions,
    floor: str = "feet+object",
    gender: str = "neutral",
    flat_hand_mean: bool = True,
) -> Sequence:
    """Canonical sequence from source-frame SMPL parameters and object poses.

    ``pose`` (T, J, 3) axis-angle and ``trans`` (T, 3) m in the source frame; ``rest`` (J, 3) m rest joints of the
    model (row 0 = J0); ``obj_pos`` (T, 3) m / ``obj_rot`` (T, 3, 3): pose of the *source-frame* centred mesh
    (``mesh`` is that mesh after ``G``); ``floor`` is "feet+object" (joint rule, see ``joint_floor_height``) or
    "source" (the source floor is already z = 0 after ``G``). With model files the lowest body vertex or object
    point over all frames is the floor (InterAct's OMOMO rule). With the mean-shape skeleton the feet alone set the
    floor: its legs are off by centimetres, and a floor from the (exact) object would sink or lift the person.
    """
    G = np.asarray(G, dtype=np.float64)
    j0 = np.asarray(rest[0], dtype=np.float64)
    bm = load_model(model_type, gender, options.body_models_dir, int(np.size(betas)), bool(flat_hand_mean))
    pose_w, trans_w = transform_params(pose, trans, j0, G, np.zeros(3))
    bodies = humanoid_bodies(model_type, pose_w, trans_w, rest, body_model=bm)
    pos_o = obj_pos @ G.T
    quat_o = R.matrix_to_quat(G @ obj_rot @ G.T)

    extra = dict(meta.extra)
    if floor == "source":
        z_floor, rule = 0.0, "source"
    elif bm.skeleton_kind == "model":  # body vertices exist: lowest human or object point over all frames
        z_floor = float(min(vertex_min_z(bm, pose_w, trans_w, betas).min(), object_min_z(mesh, pos_o, quat_o).min()))
        rule = "vertices_min_all_frames+object"
    else:  # the object's lowest point is trusted as a floor anchor only with a subject-exact skeleton
        obj_min = object_min_z(mesh, pos_o, quat_o) if skeleton_kind != "mean_shape" else None
        z_floor, rule = joint_floor_height(bodies.body_pos[:, FOOT_BODIES, 2], obj_min)
    extra["floor_rule"] = rule
    extra["floor_shift_m"] = float(-z_floor)
    G2, d2 = np.eye(3), np.array([0.0, 0.0, -z_floor])
    if options.canonicalize_heading:
        Gh, dh = heading_transform(bodies.body_quat[0, 0], bodies.body_pos[0, 0] + d2)
        G2, d2 = Gh, Gh @ d2 + dh
        extra["heading_canonicalized"] = 1
    shift = None
    if np.array_equal(G2, np.eye(3)) and not np.any(d2):  # nothing to move (floor already at 0)
        body_pos, body_quat, pose_f, trans_f = bodies.body_pos, bodies.body_quat, pose_w, trans_w
    elif np.array_equal(G2, np.eye(3)):  # the floor shift alone: positions and transl move, nothing rotates
        body_pos, body_quat = bodies.body_pos, bodies.body_quat
        shift = d2  # added to the body positions by make_sequence as it rounds them to float32 (same bits)
        pos_o = pos_o + d2
        pose_f, trans_f = pose_w, trans_w + d2  # no round trip of the root rotation
    else:
        body_pos, body_quat = rigid_transform(G2, d2, bodies.body_pos, bodies.body_quat)
        pos_o, quat_o = rigid_transform(G2, d2, pos_o, quat_o)
        pose_f, trans_f = transform_params(pose_w, trans_w, j0, G2, d2)
    extra["skeleton_kind"] = skeleton_kind
    extra["smpl_model"] = model_type
    meta.extra = extra
    hand_mean = bm.hand_mean()
    flat = hand_mean is None or not np.any(hand_mean)  # else the model adds a mean hand: use the body rotations
    return make_sequence(sequence_id, meta, body_pos, body_quat, pos_o, quat_o,
                         smpl_pose=pose_f, smpl_trans=trans_f, betas=betas, pos_shift=shift,
                         dof_pos=hinge_angles_from_smpl(pose_f, model_type, np.float32) if flat else None)
