"""InterMimic reference tensors (``.pt``, float32 (T, 591)) -> canonical sequences (formats.md §5, §8.2, §10.8).

Layout (``wzyabcas/InterAct: simulation/interact2mimic.py``): root pos, root quat **xyzw**, 2 zeros, 51 exp-maps
(the 153 hinge dof), 52 body positions, object pos + quat **xyzw**, 5 zeros, contact_obj, 52 contact_human,
52 body quats **xyzw**. The frame is already z-up, metres, 30 fps, objects posed at the vertex centroid.

Quirks handled: xyzw -> wxyz; ``OMOMO_retarget`` files whose leading rows are all zero (dropped, recorded);
``OMOMO/`` files whose finger body positions were picked with the SMPL-H joint map from SMPL-X joints (detected;
repaired by undoing the map and rebuilding the three lost right-thumb bodies from the body rotations with the
mirrored left-thumb offsets, or refused with ``finger_defect="refuse"``); tensors saved with requires_grad.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from interprior.body_models.skeleton import (
    INTERMIMIC_BODY_NAMES,
    INTERMIMIC_PARENTS,
    SMPLH_TO_INTERMIMIC,
    SMPLX_TO_INTERMIMIC,
)
from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import ContactTrack, SequenceMeta

from .assemble import euler_xyz, heading_transform, local_quats, make_sequence, rigid_transform
from .common import (
    Converted,
    Converter,
    ConvertOptions,
    SourceItem,
    as_array,
    canonical_object,
    load_mesh,
    object_id,
    register,
    sha256_file,
)

NUM_COLS = 591
# Named column blocks of the (T, 591) tensor.
ROOT_POS, ROOT_ROT = slice(0, 3), slice(3, 7)
DOF_POS = slice(9, 162)  # 51 x 3 exp-maps, bodies 1..51
BODY_POS = slice(162, 318)  # 52 x 3
OBJ_POS, OBJ_ROT = slice(318, 321), slice(321, 325)
CONTACT_OBJ = 330
CONTACT_HUMAN = slice(331, 383)  # 52
BODY_ROT = slice(383, 591)  # 52 x 4
ZERO_COLS = (slice(7, 9), slice(325, 330))
POSE_COLS = np.r_[0:331, 383:591]  # everything but the per-body contact labels

#: OMOMO subjects held out by the OMOMO code (``hand_foot_dataset.py``).
OMOMO_TEST_SUBJECTS = ("sub16", "sub17")
_FINGER_BODIES = np.array([i for i, n in enumerate(INTERMIMIC_BODY_NAMES) if n[2:-1] in
                           ("Index", "Middle", "Pinky", "Ring", "Thumb")])  # fmt: skip
#: A finger body farther than this from its wrist (m) cannot be a finger (real: 0.02-0.20 m).
FINGER_MAX_REACH_M = 0.25
#: Bone-length standard deviation over time (m) above which a finger bone is not rigid.
BONE_STD_TOL_M = 1e-3


@dataclass(frozen=True)
class Tensor591:
    """The named blocks of one InterMimic tensor, wxyz, float64. Shapes: T frames, 52 bodies."""

    root_pos: np.ndarray  # (T, 3) m
    root_quat: np.ndarray  # (T, 4) wxyz
    dof_exp: np.ndarray  # (T, 51, 3) exp-maps of local rotations
    body_pos: np.ndarray  # (T, 52, 3) m
    body_quat: np.ndarray  # (T, 52, 4) wxyz
    obj_pos: np.ndarray  # (T, 3) m
    obj_quat: np.ndarray  # (T, 4) wxyz
    contact_obj: np.ndarray  # (T,) {0, 1}
    contact_human: np.ndarray  # (T, 52) {-1, 0, 1}


def load_tensor(path: str | Path) -> np.ndarray:
    """The (T, 591) float32 array of a ``.pt`` file via the restricted loader; bad files -> InputError."""
    from interprior.safe_load import load_torch

    try:
        obj = load_torch(path)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - torch raises OSError/RuntimeError/pickle errors on bad archives
        raise InputError(path, None, f"truncated or corrupt torch file: {type(exc).__name__}: {exc}") from exc
    if not hasattr(obj, "detach"):
        raise InputError(path, None, f"expected one torch tensor, got {type(obj).__name__}")
    arr = obj.detach().cpu().numpy()
    if arr.ndim != 2 or arr.shape[1] != NUM_COLS:
        raise InputError(path, "tensor", f"expected shape (T, {NUM_COLS}), got {tuple(arr.shape)}")
    if arr.dtype != np.float32:
        raise InputError(path, "tensor", f"expected float32, got {arr.dtype}")
    return arr


def leading_zero_rows(arr: np.ndarray) -> int:
    """Number of leading rows whose pose and object columns are all zero (``OMOMO_retarget`` row 0)."""
    zero = ~np.any(arr[:, POSE_COLS] != 0, axis=1)
    return int(np.argmin(zero)) if not zero.all() else arr.shape[0]


def split_tensor(arr: np.ndarray, path: str | Path) -> Tensor591:
    """Named, validated wxyz blocks of a (T, 591) tensor (leading zero rows already dropped)."""
    a = as_array(arr, path, "tensor", (None, NUM_COLS))
    T = a.shape[0]
    for sl in ZERO_COLS:
        if np.any(a[:, sl] != 0):
            raise InputError(path, f"columns {sl.start}:{sl.stop}", "padding columns must be zero")
    zero_rows = np.where(~np.any(a[:, POSE_COLS] != 0, axis=1))[0]
    if zero_rows.size:
        raise InputError(path, f"row {int(zero_rows[0])}", "all-zero pose row inside the sequence")
    quats = {
        "root_rot (cols 3:7)": a[:, ROOT_ROT],
        "obj_rot (cols 321:325)": a[:, OBJ_ROT],
        "body_rot (cols 383:591)": a[:, BODY_ROT].reshape(T, 52, 4),
    }
    for name, q in quats.items():
        err = np.abs(np.linalg.norm(q, axis=-1) - 1.0)
        if err.max() > 1e-3:
            raise InputError(path, name, f"non-unit quaternion (|norm - 1| up to {err.max():.3g})")
    contact_h = a[:, CONTACT_HUMAN]
    if not np.isin(contact_h, (-1.0, 0.0, 1.0)).all():
        raise InputError(path, "contact_human (cols 331:383)", "labels must be -1, 0 or 1")
    if not np.isin(a[:, CONTACT_OBJ], (0.0, 1.0)).all():
        raise InputError(path, "contact_obj (col 330)", "labels must be 0 or 1")
    return Tensor591(
        root_pos=a[:, ROOT_POS],
        root_quat=R.quat_normalize(R.xyzw_to_wxyz(a[:, ROOT_ROT])),
        dof_exp=a[:, DOF_POS].reshape(T, 51, 3),
        body_pos=a[:, BODY_POS].reshape(T, 52, 3),
        body_quat=R.quat_normalize(R.xyzw_to_wxyz(quats["body_rot (cols 383:591)"])),
        obj_pos=a[:, OBJ_POS],
        obj_quat=R.quat_normalize(R.xyzw_to_wxyz(a[:, OBJ_ROT])),
        contact_obj=a[:, CONTACT_OBJ].astype(np.int8),
        contact_human=contact_h.astype(np.int8),
    )


# ------------------------------------------------------------------------------------------ finger defect
#: The wrist of each finger body in ``_FINGER_BODIES``.
_FINGER_WRIST = np.array([INTERMIMIC_BODY_NAMES.index(f"{INTERMIMIC_BODY_NAMES[i][0]}_Wrist") for i in _FINGER_BODIES])


def finger_defect(body_pos: np.ndarray) -> dict:
    """Detect mis-indexed finger positions (T, 52, 3) m: a finger body out of reach of its wrist, or a finger bone
    whose length changes over time. Returns ``{"defective": bool, "max_reach_m", "max_bone_std_m"}``."""
    reach = np.linalg.norm(body_pos[:, _FINGER_BODIES] - body_pos[:, _FINGER_WRIST], axis=-1).max()
    bone = np.linalg.norm(body_pos[:, _FINGER_BODIES] - body_pos[:, INTERMIMIC_PARENTS[_FINGER_BODIES]], axis=-1)
    std = bone.std(axis=0).max() if bone.shape[0] > 1 else 0.0
    return {
        "defective": bool(reach > FINGER_MAX_REACH_M or std > BONE_STD_TOL_M),
        "max_reach_m": float(reach),
        "max_bone_std_m": float(std),
    }


_H2SLOT = {int(x): s for s, x in enumerate(SMPLH_TO_INTERMIMIC)}
#: For each InterMimic body, the slot of a defective file that holds its true position (-1: lost).
DEFECT_SOURCE_SLOT = np.array([_H2SLOT.get(int(x), -1) for x in SMPLX_TO_INTERMIMIC], dtype=np.int64)


def repair_fingers(body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Undo the SMPL-H-map-on-SMPL-X error (formats.md §5.9 item 3) in body positions (T, 52, 3) m.

    Slot ``s`` of a defective file holds SMPL-X joint ``SMPLH_TO_INTERMIMIC[s]``, so every body whose SMPL-X joint
    appears in that map is moved back; the right thumb (SMPL-X 52-54) was never written and is rebuilt by forward
    kinematics from the (correct) body rotations (T, 52, 4) wxyz with the left thumb's offsets mirrored (y -> -y in
    the humanoid body frame, where +y is the body's left).
    """
    fixed = body_pos.copy()
    have = DEFECT_SOURCE_SLOT >= 0
    fixed[:, have] = body_pos[:, DEFECT_SOURCE_SLOT[have]]
    for k in np.where(~have)[0]:  # R_Thumb1..3, in parent-first order
        name = INTERMIMIC_BODY_NAMES[k]
        mirror = INTERMIMIC_BODY_NAMES.index("L" + name[1:])
        p_l = INTERMIMIC_PARENTS[mirror]
        off = R.quat_rotate_inverse(body_quat[:, p_l], fixed[:, mirror] - fixed[:, p_l]).mean(axis=0)
        off = off * np.array([1.0, -1.0, 1.0])
        p = INTERMIMIC_PARENTS[k]
        fixed[:, k] = fixed[:, p] + R.quat_rotate(body_quat[:, p], np.broadcast_to(off, fixed[:, p].shape))
    return fixed


def repair_contact_labels(labels: np.ndarray) -> np.ndarray:
    """Apply the same slot correction to per-body contact labels (T, 52); the lost right thumb becomes 0 (unknown)."""
    fixed = labels.copy()
    have = DEFECT_SOURCE_SLOT >= 0
    fixed[:, have] = labels[:, DEFECT_SOURCE_SLOT[have]]
    fixed[:, ~have] = 0
    return fixed


def to_tensor(seq) -> np.ndarray:
    """Inverse of the conversion: a canonical sequence on the humanoid -> the InterMimic (T, 591) float32 layout
    (xyzw quaternions, exp-map dof from the local body rotations, contact labels or zeros)."""
    h, o = seq.human, seq.object
    T = seq.num_frames
    bq = np.asarray(h.body_quat, dtype=np.float64)
    out = np.zeros((T, NUM_COLS), dtype=np.float64)
    out[:, ROOT_POS] = h.root_pos
    out[:, ROOT_ROT] = R.wxyz_to_xyzw(h.root_quat)
    out[:, DOF_POS] = R.quat_to_axis_angle(local_quats(bq)).reshape(T, -1)
    out[:, BODY_POS] = np.asarray(h.body_pos).reshape(T, -1)
    out[:, OBJ_POS] = o.pos
    out[:, OBJ_ROT] = R.wxyz_to_xyzw(o.quat)
    if seq.contact is not None:
        out[:, CONTACT_OBJ] = seq.contact.object
        out[:, CONTACT_HUMAN] = seq.contact.body
    out[:, BODY_ROT] = R.wxyz_to_xyzw(bq).reshape(T, -1)
    return out.astype(np.float32)


# ------------------------------------------------------------------------------------------------ convert
def _object_name(stem: str) -> str:
    parts = stem.split("_")
    if len(parts) < 3:
        return parts[-1]
    return parts[-2]  # InterMimic: filename.split('_')[-2]


def _find_mesh(path: Path, name: str, options: ConvertOptions, root: str | None) -> Path:
    roots = [Path(options.objects_dir)] if options.objects_dir else []
    for base in [Path(root)] if root else []:
        roots += [base / "objects", base / "assets" / "objects", base.parent / "assets" / "objects"]
    roots += [path.parent / "objects", path.parent.parent / "assets" / "objects", path.parent.parent / "objects"]
    for r in roots:
        for cand in (r / name / f"{name}.obj", r / "objects" / name / f"{name}.obj"):
            if cand.is_file():
                return cand
    raise InputError(path, "object", f"mesh for object {name!r} not found (looked for <objects>/{name}/{name}.obj "
                                     f"under {', '.join(str(r) for r in roots[:4])}; pass --objects DIR)")


def convert_tensor(
    arr: np.ndarray, path: str | Path, options: ConvertOptions, mesh_path: str | Path | None, *, sequence_id: str,
    variant: str = "", source_sha256: str = "",
) -> Converted:
    """Pure conversion of one (T, 591) float32 tensor (``path`` is only named in errors and provenance)."""
    path = Path(path)
    notes: list[str] = []
    if not np.isfinite(arr).all():
        raise InputError(path, "tensor", f"{int((~np.isfinite(arr)).sum())} NaN/Inf values")
    skip = leading_zero_rows(arr)
    if skip == arr.shape[0]:
        raise InputError(path, "tensor", "every row is zero")
    if skip:
        notes.append(f"dropped {skip} leading all-zero row(s)")
    t = split_tensor(arr[skip:], path)
    body_pos, contact_h = t.body_pos, t.contact_human
    defect = finger_defect(body_pos)
    extra = {"skipped_leading_rows": skip, "finger_defect": "none", "skeleton_kind": "source_joints",
             "floor_rule": "source", "source_variant": variant}
    if defect["defective"]:
        if options.finger_defect == "refuse":
            raise InputError(path, "body_pos (cols 162:318)",
                             f"mis-indexed finger positions (finger up to {defect['max_reach_m']:.2f} m from its "
                             f"wrist, bone-length std {defect['max_bone_std_m']:.3f} m); use OMOMO_new/ files or "
                             "--finger-defect repair")  # fmt: skip
        body_pos = repair_fingers(body_pos, t.body_quat)
        contact_h = repair_contact_labels(contact_h)
        after = finger_defect(body_pos)
        if after["defective"]:
            raise InputError(path, "body_pos (cols 162:318)", "finger positions are wrong and the repair failed")
        extra["finger_defect"] = "repaired"
        notes.append(f"finger positions repaired (reach {defect['max_reach_m']:.2f} m -> {after['max_reach_m']:.2f} m)")
    if np.abs(t.root_pos - body_pos[:, 0]).max() > 1e-4:
        raise InputError(path, "root_pos (cols 0:3)", "root position differs from body_pos[0]")

    name = _object_name(path.stem)
    objects = {}
    obj_pos, obj_quat = t.obj_pos, t.obj_quat
    if mesh_path is not None:
        v, f = load_mesh(mesh_path)
        mesh, c = canonical_object(object_id("intermimic", name), v, f, mesh_path)
        sp = Path(mesh_path).with_name("sample_points.npy")
        if sp.is_file():  # InterAct's 340 object sample points, moved into the canonical object frame
            pts = as_array(np.load(sp, allow_pickle=False), sp, "sample_points", (None, 3))
            mesh.extra["source_sample_points"] = (pts - c).astype(np.float32)
        objects[mesh.object_id] = mesh
        obj_pos = obj_pos + R.quat_rotate(obj_quat, np.broadcast_to(c, obj_pos.shape))

    body_quat, root_quat = t.body_quat, t.root_quat
    if options.canonicalize_heading:
        G, d = heading_transform(root_quat[0], body_pos[0, 0])
        body_pos, body_quat = rigid_transform(G, d, body_pos, body_quat)
        obj_pos, obj_quat = rigid_transform(G, d, obj_pos, obj_quat)
        extra["heading_canonicalized"] = 1

    subject = path.stem.split("_")[0]
    meta = SequenceMeta(
        dataset="intermimic", source_file=str(path), source_sha256=source_sha256, subject=subject,
        gender="neutral", object_id=object_id("intermimic", name), fps=30.0,
        split="test" if subject in OMOMO_TEST_SUBJECTS else "train", extra=extra,
    )  # fmt: skip
    contact = ContactTrack(body=contact_h, object=t.contact_obj, attrs={"source": "intermimic .pt labels"})
    dof = euler_xyz(R.axis_angle_to_quat(t.dof_exp)).reshape(len(t.dof_exp), -1)  # the file's exp-maps -> hinges
    seq = make_sequence(sequence_id, meta, body_pos, body_quat, obj_pos, obj_quat, contact=contact, dof_pos=dof)
    return Converted(sequences=[seq], objects=objects, notes=notes)


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    """Every ``*.pt`` under ``src`` (or ``src`` itself), keyed ``<folder>/<stem>``, filtered by split."""
    src = Path(src)
    if not src.exists():
        raise InputError(src, None, "source not found")
    files = [src] if src.is_file() else sorted(src.rglob("*.pt"))
    root = str(src if src.is_dir() else src.parent)
    items = []
    for f in files:
        split = "test" if f.stem.split("_")[0] in OMOMO_TEST_SUBJECTS else "train"
        if options.split != "all" and split != options.split:
            continue
        size = f.stat().st_size
        items.append(SourceItem(key=f"{f.parent.name}/{f.stem}", path=str(f), frames_hint=max(size // 2364, 1),
                                info={"root": root}))
    return items


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    path = Path(item.path)
    arr = load_tensor(path)
    mesh = _find_mesh(path, _object_name(path.stem), options, item.info.get("root"))
    variant = path.parent.name
    return convert_tensor(arr, path, options, mesh, sequence_id=f"intermimic:{variant}:{path.stem}",
                          variant=variant, source_sha256=sha256_file(path))


register(Converter("intermimic", discover, convert, help="InterMimic reference tensors (*.pt, T x 591)"))
