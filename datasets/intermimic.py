"""InterMimic reference tensors (``.pt``, float32 (T, 591)) -> canonical sequences (formats.md §5, §8.2, §10.8).

Layout (``wzyabcas/InterAct: simulation/interact2mimic.py``): root pos, root quat **xyzw**, 2 zeros, 51 exp-maps
(the 153 hinge dof), 52 body positions, object pos + quat **xyzw**, 5 zeros, contact_obj, 52 contact_human,
52 body quats **xyzw**. The frame is already z-up, metres, 30 fps, objects posed at the vertex centroid.

Quirks handled: xyzw -> wxyz; ``OMOMO_retarget`` files whose leading rows are all zero (dropped, recorded);
``OMOMO/`` files whose finger body positions were picked with the SMPL-H joint map from SMPL-X joints (detected;
repaired by undoing the map and rebuilding the three lost right-thumb bodies from the body rotations with the
mirrored left-thumb offsets, or refused with ``finger_defect="refuse"``); tensors saved with requires_grad.

Speed: a file holds ~150 frames, so per-file overhead dominates. The checks, the column split and the finger
check run as two compiled passes (``_intermimic_numba``; the numpy functions here are the fallback and the
reference the tests compare with), the hinge angles by the shared SMPL Euler kernel, and mesh lookups and
canonical meshes are memoised per folder / mesh file.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES, INTERMIMIC_PARENTS  # noqa: F401 - re-exported
from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import ContactTrack, ObjectMesh, SequenceMeta

from .assemble import _kernels as _assemble_kernels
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
)
from .intermimic_fingers import (  # noqa: F401 - re-exported: the finger-defect API lives beside the converter
    _FINGER_BODIES,
    _FINGER_PARENT,
    _FINGER_WRIST,
    BONE_STD_TOL_M,
    DEFECT_SOURCE_SLOT,
    FINGER_MAX_REACH_M,
    _defect,
    _finger_defect_numpy,
    _kernels,
    finger_defect,
    repair_contact_labels,
    repair_fingers,
)

# Named column blocks of the (T, 591) tensor (re-exported: the layout lives in intermimic_layout).
from .intermimic_layout import (  # noqa: E402, F401
    BODY_POS,
    BODY_ROT,
    CONTACT_HUMAN,
    CONTACT_OBJ,
    DOF_POS,
    NUM_COLS,
    OBJ_POS,
    OBJ_ROT,
    POSE_COLS,
    ROOT_POS,
    ROOT_ROT,
    ZERO_COLS,
)

#: OMOMO subjects held out by the OMOMO code (``hand_foot_dataset.py``).
OMOMO_TEST_SUBJECTS = ("sub16", "sub17")

@dataclass(frozen=True)
class Tensor591:
    """The named blocks of one InterMimic tensor, wxyz, float64 (the compiled split keeps the positions in the
    file's float32). Shapes: T frames, 52 bodies."""

    root_pos: np.ndarray  # (T, 3) m
    root_quat: np.ndarray  # (T, 4) wxyz
    dof_exp: np.ndarray  # (T, 51, 3) exp-maps of local rotations
    body_pos: np.ndarray  # (T, 52, 3) m
    body_quat: np.ndarray  # (T, 52, 4) wxyz
    obj_pos: np.ndarray  # (T, 3) m
    obj_quat: np.ndarray  # (T, 4) wxyz
    contact_obj: np.ndarray  # (T,) {0, 1}
    contact_human: np.ndarray  # (T, 52) {-1, 0, 1}


def load_tensor(path: str | Path, data: bytes | None = None) -> np.ndarray:
    """The (T, 591) float32 array of a ``.pt`` file; bad files -> InputError.  ``data``: the file's bytes, when
    already read: a ``torch.save(tensor)`` archive is then read without unpickling
    (:func:`interprior.torch_archive.read_single_tensor`: 111k -> 135k frames/s for a whole conversion), anything
    else by ``torch.load(weights_only=True)``."""
    from interprior.safe_load import load_torch
    from interprior.torch_archive import read_single_tensor

    arr = read_single_tensor(data) if data is not None else None  # no unpickling; None: not one plain tensor
    if arr is not None:
        return _check_tensor(arr, path)
    try:
        obj = load_torch(path, data=data)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - torch raises OSError/RuntimeError/pickle errors on bad archives
        raise InputError(path, None, f"truncated or corrupt torch file: {type(exc).__name__}: {exc}") from exc
    if not hasattr(obj, "detach"):
        raise InputError(path, None, f"expected one torch tensor, got {type(obj).__name__}")
    return _check_tensor(obj.detach().cpu().numpy(), path)


def _check_tensor(arr: np.ndarray, path: str | Path) -> np.ndarray:
    if arr.ndim != 2 or arr.shape[1] != NUM_COLS:
        raise InputError(path, "tensor", f"expected shape (T, {NUM_COLS}), got {tuple(arr.shape)}")
    if arr.dtype != np.float32:
        raise InputError(path, "tensor", f"expected float32, got {arr.dtype}")
    return arr


def leading_zero_rows(arr: np.ndarray) -> int:
    """Number of leading rows whose pose and object columns are all zero (``OMOMO_retarget`` row 0)."""
    zero = ~np.any(arr[:, POSE_COLS] != 0, axis=1)
    return int(np.argmin(zero)) if not zero.all() else arr.shape[0]


def split_tensor(arr: np.ndarray, path: str | Path, row_offset: int = 0) -> Tensor591:
    """Named, validated wxyz blocks of a (T, 591) tensor (leading zero rows already dropped); the numpy reference
    of the compiled split (``_intermimic_numba.split_kernel``) that :func:`convert_tensor` uses."""
    a = as_array(arr, path, "tensor", (None, NUM_COLS))
    T = a.shape[0]
    zero_rows = np.where(~np.any(a[:, POSE_COLS] != 0, axis=1))[0]
    quats = (a[:, ROOT_ROT], a[:, OBJ_ROT], a[:, BODY_ROT].reshape(T, 52, 4))
    contact_h = a[:, CONTACT_HUMAN]
    _raise_if_invalid(
        path, pad_nonzero=[bool(np.any(a[:, sl] != 0)) for sl in ZERO_COLS],
        inner_zero_row=int(zero_rows[0]) + row_offset if zero_rows.size else -1,
        norm_err=[float(np.abs(np.linalg.norm(q, axis=-1) - 1.0).max()) for q in quats],
        contact_human_bad=not np.isin(contact_h, (-1.0, 0.0, 1.0)).all(),
        contact_obj_bad=not np.isin(a[:, CONTACT_OBJ], (0.0, 1.0)).all(),
    )  # fmt: skip
    return Tensor591(
        root_pos=a[:, ROOT_POS],
        root_quat=R.quat_normalize(R.xyzw_to_wxyz(a[:, ROOT_ROT])),
        dof_exp=a[:, DOF_POS].reshape(T, 51, 3),
        body_pos=a[:, BODY_POS].reshape(T, 52, 3),
        body_quat=R.quat_normalize(R.xyzw_to_wxyz(quats[2])),
        obj_pos=a[:, OBJ_POS],
        obj_quat=R.quat_normalize(R.xyzw_to_wxyz(a[:, OBJ_ROT])),
        contact_obj=a[:, CONTACT_OBJ].astype(np.int8),
        contact_human=contact_h.astype(np.int8),
    )


_QUAT_FIELDS = ("root_rot (cols 3:7)", "obj_rot (cols 321:325)", "body_rot (cols 383:591)")


def _raise_if_invalid(path, *, pad_nonzero, inner_zero_row: int, norm_err, contact_human_bad: bool,
                      contact_obj_bad: bool) -> None:
    """The checks of one tensor, in this order: padding columns zero, no all-zero pose row inside the sequence,
    unit quaternions (|norm - 1| <= 1e-3), contact labels in {-1, 0, 1} / {0, 1}; the first failure raises."""
    for sl, bad in zip(ZERO_COLS, pad_nonzero, strict=True):
        if bad:
            raise InputError(path, f"columns {sl.start}:{sl.stop}", "padding columns must be zero")
    if inner_zero_row >= 0:
        raise InputError(path, f"row {inner_zero_row}", "all-zero pose row inside the sequence")
    for name, err in zip(_QUAT_FIELDS, norm_err, strict=True):
        if err > 1e-3:
            raise InputError(path, name, f"non-unit quaternion (|norm - 1| up to {err:.3g})")
    if contact_human_bad:
        raise InputError(path, "contact_human (cols 331:383)", "labels must be -1, 0 or 1")
    if contact_obj_bad:
        raise InputError(path, "contact_obj (col 330)", "labels must be 0 or 1")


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


# ------------------------------------------------------------------------------------------ compiled split
_ALL_DOF_BODIES = np.arange(51, dtype=np.int64)


def _split_numpy(a: np.ndarray, path: Path, row_offset: int = 0) -> tuple[Tensor591, dict, float]:
    """(blocks, finger_defect, max |root_pos - body_pos[:, 0]| m) of rows without leading zero rows (the first of
    which is the file's row ``row_offset``: errors name file rows)."""
    t = split_tensor(a, path, row_offset)
    return t, finger_defect(t.body_pos), float(np.abs(t.root_pos - t.body_pos[:, 0]).max())


def _split_compiled(fast, arr: np.ndarray, skip: int, path: Path) -> tuple[Tensor591, dict, float]:
    """:func:`_split_numpy` of ``arr[skip:]`` in one compiled pass (``_intermimic_numba.split_kernel``): the same
    checks in the same order and the same float64 quaternions; positions stay float32 as stored."""
    bp, bq, rq, op, oq, dof, ch, co, st = fast.split(arr, skip, _FINGER_BODIES, _FINGER_WRIST, _FINGER_PARENT)
    _raise_if_invalid(
        path, pad_nonzero=(st[fast.STAT_PAD_7_9] > 0, st[fast.STAT_PAD_325_330] > 0),
        inner_zero_row=int(st[fast.STAT_INNER_ZERO_ROW]) + skip if st[fast.STAT_INNER_ZERO_ROW] >= 0 else -1,
        norm_err=[float(st[k]) for k in (fast.STAT_ROOT_NORM, fast.STAT_OBJ_NORM, fast.STAT_BODY_NORM)],
        contact_human_bad=st[fast.STAT_CONTACT_HUMAN] > 0, contact_obj_bad=st[fast.STAT_CONTACT_OBJ] > 0,
    )  # fmt: skip
    t = Tensor591(root_pos=arr[skip:, ROOT_POS], root_quat=rq, dof_exp=dof, body_pos=bp, body_quat=bq, obj_pos=op,
                  obj_quat=oq, contact_obj=co, contact_human=ch)  # fmt: skip
    return t, _defect(float(st[fast.STAT_REACH]), float(st[fast.STAT_BONE_STD])), float(st[fast.STAT_ROOT_MISMATCH])


def _hinge_angles(dof_exp: np.ndarray) -> np.ndarray:
    """The 153 hinge angles (T, 153) rad of the file's 51 exp-maps (T, 51, 3): intrinsic XYZ Euler angles of each
    local rotation, by the compiled SMPL kernel (identity axis order) when numba is there."""
    rk = R._numba_kernels()
    if rk is None:
        return euler_xyz(R.axis_angle_to_quat(dof_exp)).reshape(len(dof_exp), -1)
    return rk.smpl_to_euler_xyz(dof_exp, _ALL_DOF_BODIES, (0, 1, 2), np.float32).reshape(len(dof_exp), -1)


# ------------------------------------------------------------------------------------------------ convert
def _object_name(stem: str) -> str:
    parts = stem.split("_")
    if len(parts) < 3:
        return parts[-1]
    return parts[-2]  # InterMimic: filename.split('_')[-2]


def _find_mesh(path: Path, name: str, options: ConvertOptions, root: str | None) -> Path:
    try:
        return Path(_mesh_lookup(str(path.parent), name, options.objects_dir, root))
    except LookupError as exc:
        raise InputError(path, "object", f"mesh for object {name!r} not found (looked for <objects>/{name}/{name}.obj "
                                         f"under {exc.args[0]}; pass --objects DIR)") from None


@functools.lru_cache(maxsize=4096)
def _mesh_lookup(folder: str, name: str, objects_dir: str | None, root: str | None) -> str:
    """The mesh of object ``name`` for a file in ``folder``: the first ``<r>/<name>/<name>.obj`` or
    ``<r>/objects/<name>/<name>.obj`` of the candidate roots. Memoised (the files of one folder share a few
    objects; a mesh removed later fails in ``load_mesh``, naming it); LookupError (not cached) when none exists."""
    roots = [Path(objects_dir)] if objects_dir else []
    for base in [Path(root)] if root else []:
        roots += [base / "objects", base / "assets" / "objects", base.parent / "assets" / "objects"]
    here = Path(folder)
    roots += [here / "objects", here.parent / "assets" / "objects", here.parent / "objects"]
    for r in roots:
        for cand in (r / name / f"{name}.obj", r / "objects" / name / f"{name}.obj"):
            if cand.is_file():
                return str(cand)
    raise LookupError(", ".join(str(r) for r in roots[:4]))


def _object_mesh(name: str, mesh_path: str | Path) -> tuple[ObjectMesh, np.ndarray]:
    """The canonical mesh of object ``name`` (with InterAct's 340 object sample points, moved into its frame, when
    ``sample_points.npy`` lies beside it) and its centroid c (3,) m in the file's object frame. Memoised per file
    path and mtime; each call returns a shallow copy with its own attrs/extra (as ``canonical_object``)."""
    mesh_path = os.fspath(mesh_path)
    sp = os.path.join(os.path.dirname(mesh_path), "sample_points.npy")  # string ops: pathlib's cost ~40 us a file
    stamps = []
    for f in (mesh_path, sp):
        try:
            stamps.append(os.stat(f).st_mtime_ns)
        except OSError:
            stamps.append(None)  # a missing mesh raises in load_mesh; missing sample points are optional
    mesh, c = _object_mesh_cached(name, mesh_path, *stamps)
    return dataclasses.replace(mesh, attrs=dict(mesh.attrs), extra=dict(mesh.extra)), c


@functools.lru_cache(maxsize=32)
def _object_mesh_cached(name: str, mesh_path: str, _mtime, sp_mtime) -> tuple[ObjectMesh, np.ndarray]:
    v, f = load_mesh(mesh_path)
    mesh, c = canonical_object(object_id("intermimic", name), v, f, mesh_path)
    if sp_mtime is not None:
        sp = Path(mesh_path).with_name("sample_points.npy")
        pts = as_array(np.load(sp, allow_pickle=False), sp, "sample_points", (None, 3))
        mesh.extra["source_sample_points"] = (pts - c).astype(np.float32)
        mesh.extra["source_sample_points"].setflags(write=False)  # shared by every sequence of this object
    c.setflags(write=False)
    return mesh, c


def convert_tensor(
    arr: np.ndarray, path: str | Path, options: ConvertOptions, mesh_path: str | Path | None, *, sequence_id: str,
    variant: str = "", source_sha256: str = "",
) -> Converted:
    """Pure conversion of one (T, 591) float32 tensor (``path`` is only named in errors and provenance)."""
    path = path if isinstance(path, Path) else Path(path)
    stem = path.stem  # pathlib properties re-parse on every access (~5 us each)
    notes: list[str] = []
    fast = _kernels() if arr.dtype == np.float32 and arr.ndim == 2 and arr.shape[1] == NUM_COLS else None
    if fast is not None:
        arr = np.ascontiguousarray(arr)
        bad, skip = fast.scan_kernel(arr)
    else:
        bad = int((~np.isfinite(arr)).sum())
        skip = leading_zero_rows(arr) if not bad else 0
    if bad:
        raise InputError(path, "tensor", f"{bad} NaN/Inf values")
    if skip == arr.shape[0]:
        raise InputError(path, "tensor", "every row is zero")
    if skip:
        notes.append(f"dropped {skip} leading all-zero row(s)")
    t, defect, root_mismatch = _split_compiled(fast, arr, skip, path) if fast else _split_numpy(arr[skip:], path, skip)
    body_pos, contact_h = t.body_pos, t.contact_human
    extra = {"skipped_leading_rows": skip, "finger_defect": "none", "skeleton_kind": "source_joints",
             "floor_rule": "source", "source_variant": variant}
    if defect["defective"]:
        if options.finger_defect == "refuse":
            raise InputError(path, "body_pos (cols 162:318)",
                             f"mis-indexed finger positions (finger up to {defect['max_reach_m']:.2f} m from its "
                             f"wrist, bone-length std {defect['max_bone_std_m']:.3f} m); use OMOMO_new/ files or "
                             "--finger-defect repair")  # fmt: skip
        body_pos = repair_fingers(body_pos.astype(np.float64), t.body_quat)  # never moves body 0 (root check)
        contact_h = repair_contact_labels(contact_h)
        after = finger_defect(body_pos)
        if after["defective"]:
            raise InputError(path, "body_pos (cols 162:318)", "finger positions are wrong and the repair failed")
        extra["finger_defect"] = "repaired"
        notes.append(f"finger positions repaired (reach {defect['max_reach_m']:.2f} m -> {after['max_reach_m']:.2f} m)")
    if root_mismatch > 1e-4:
        raise InputError(path, "root_pos (cols 0:3)", "root position differs from body_pos[0]")

    name = _object_name(stem)
    objects = {}
    obj_pos, obj_quat = t.obj_pos, t.obj_quat
    if mesh_path is not None:
        mesh, c = _object_mesh(name, mesh_path)
        objects[mesh.object_id] = mesh
        k = _assemble_kernels()  # the compiled twin of the numpy expression below (same bits, ~0.05 ms less)
        obj_pos = k.rotate_offset(obj_pos, obj_quat, c) if k is not None else (
            obj_pos + R.quat_rotate(obj_quat, np.broadcast_to(c, obj_pos.shape)))

    body_quat, root_quat = t.body_quat, t.root_quat
    if options.canonicalize_heading:
        G, d = heading_transform(root_quat[0], body_pos[0, 0])
        body_pos, body_quat = rigid_transform(G, d, body_pos, body_quat)
        obj_pos, obj_quat = rigid_transform(G, d, obj_pos, obj_quat)
        extra["heading_canonicalized"] = 1

    subject = stem.split("_")[0]
    meta = SequenceMeta(
        dataset="intermimic", source_file=str(path), source_sha256=source_sha256, subject=subject,
        gender="neutral", object_id=object_id("intermimic", name), fps=30.0,
        split="test" if subject in OMOMO_TEST_SUBJECTS else "train", extra=extra,
    )  # fmt: skip
    contact = ContactTrack(body=contact_h, object=t.contact_obj, attrs={"source": "intermimic .pt labels"})
    dof = _hinge_angles(t.dof_exp)
    seq = make_sequence(sequence_id, meta, body_pos, body_quat, obj_pos, obj_quat, contact=contact, dof_pos=dof)
    return Converted(sequences=[seq], objects=objects, notes=notes)


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    """Every ``*.pt`` under ``src`` (or ``src`` itself), keyed ``<folder>/<stem>``, filtered by split."""
    src = Path(src)
    if not src.exists():
        raise InputError(src, None, "source not found")
    files = [(str(src), src.stat().st_size)] if src.is_file() else _pt_files(str(src))
    root = str(src if src.is_dir() else src.parent)
    items = []
    for path, size in files:
        folder, name = os.path.split(path)
        stem = name[:-3] if name.endswith(".pt") else Path(name).stem
        split = "test" if stem.split("_")[0] in OMOMO_TEST_SUBJECTS else "train"
        if options.split != "all" and split != options.split:
            continue
        items.append(SourceItem(key=f"{os.path.basename(folder)}/{stem}", path=path,
                                frames_hint=max(size // 2364, 1), info={"root": root}))
    return items


def _pt_files(top: str) -> list[tuple[str, int]]:
    """``(path, size)`` of every regular ``*.pt`` file under ``top`` (symlinked folders not followed, as
    ``Path.rglob``), in the order of ``sorted(Path(top).rglob("*.pt"))`` (by path components); one ``scandir``
    per folder (pathlib's glob cost ~0.2 ms per small tree)."""
    out, stack = [], [top]
    while stack:
        with os.scandir(stack.pop()) as it:
            for e in it:
                if e.is_dir(follow_symlinks=False):
                    stack.append(e.path)
                elif e.name.endswith(".pt") and e.is_file():
                    out.append((e.path, e.stat().st_size))
    return sorted(out, key=lambda f: f[0].split(os.sep))  # = Path.parts order: every path starts with top


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    path = Path(item.path)
    try:
        raw = path.read_bytes()  # read once: loaded and hashed from memory (~80 us per 150-frame file saved)
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file: {exc}") from exc
    arr = load_tensor(path, raw)
    stem = path.stem
    mesh = _find_mesh(path, _object_name(stem), options, item.info.get("root"))
    variant = path.parent.name
    return convert_tensor(arr, path, options, mesh, sequence_id=f"intermimic:{variant}:{stem}",
                          variant=variant, source_sha256=hashlib.sha256(raw).hexdigest())


register(Converter("intermimic", discover, convert, help="InterMimic reference tensors (*.pt, T x 591)"))
