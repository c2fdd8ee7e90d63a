"""Raw OMOMO (``*_diffusion_manip_seq_joints24.p`` + ``captured_objects/``) -> canonical sequences (formats.md §1).

Traps handled: ``obj_trans`` (T, 3, 1); per-frame ``obj_scale`` (a sequence whose scale changes is refused: a
rigid mesh cannot represent it); uncentred, unscaled meshes (re-centred at the scaled vertex centroid,
``p = s·R·c + t``); two-part mop/vacuum (top and bottom merged into one rigid mesh in the top part's frame when
their relative pose is constant; otherwise the whole mesh driven by the top part, as InterAct does, with the
deviation recorded); J0 = -trans2joint, so rotating the parameters needs no model file. The frame is z-up
already (G = I); the floor is re-derived from the feet and the object. Joblib files are read through the
restricted unpickler (``interprior.safe_load``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from interprior.body_models import skeleton as SK
from interprior.errors import InputError
from interprior.reference.schema import SequenceMeta

from .body import rest_joints
from .common import (
    Converted,
    Converter,
    ConvertOptions,
    SourceItem,
    as_array,
    as_str,
    canonical_object,
    check_gender,
    load_json,
    load_mesh,
    max_det_error,
    object_id,
    register,
    require,
    sha256_file,
)
from .smplseq import smpl_sequence

SPLIT_FILES = {"train": "train_diffusion_manip_seq_joints24.p", "test": "test_diffusion_manip_seq_joints24.p"}
OBJECTS = ("largetable", "woodchair", "plasticbox", "largebox", "smallbox", "trashcan", "monitor", "floorlamp",
           "clothesstand", "vacuum", "smalltable", "whitechair", "suitcase", "tripod", "mop")  # fmt: skip
TWO_PART = ("mop", "vacuum")
#: Relative top/bottom motion (m, max vertex deviation) above which the parts are not treated as one rigid body.
RIGID_PARTS_TOL_M = 0.005
SCALE_REL_TOL = 1e-4


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    """Load each split file (one joblib pickle each) and list its sequences as self-contained work items."""
    from interprior.safe_load import load_pickle

    src = Path(src)
    if not src.is_dir():
        raise InputError(src, None, "expected the OMOMO data folder (with *_diffusion_manip_seq_joints24.p)")
    splits = ("train", "test") if options.split == "all" else (options.split,)
    items = []
    found = False
    for split in splits:
        path = src / SPLIT_FILES[split]
        if not path.is_file():
            continue
        found = True
        data = load_pickle(path)
        if not isinstance(data, dict):
            raise InputError(path, None, f"expected a dict of sequences, got {type(data).__name__}")
        sha = sha256_file(path)
        for idx, seq in data.items():
            name = as_str(require(seq, "seq_name", path, f"[{idx}]."), path, f"[{idx}].seq_name")
            T = int(np.shape(seq.get("trans", np.zeros((0, 3))))[0])
            items.append(SourceItem(key=f"{split}/{idx}_{name}", path=str(path), frames_hint=T,
                                    info={"seq": seq, "index": idx, "split": split, "root": str(src),
                                          "sha256": sha}))  # fmt: skip
    if not found:
        raise InputError(src, None, f"none of {[SPLIT_FILES[s] for s in splits]} found")
    return items


def _scale(seq: dict, path: Path, key: str, T: int, where: str) -> float:
    s = as_array(require(seq, key, path, where), path, where + key, (T,))
    if np.any(s <= 0):
        raise InputError(path, where + key, "scale must be positive")
    if np.abs(s / s[0] - 1).max() > SCALE_REL_TOL:
        raise InputError(path, where + key, f"scale varies within the sequence ({s.min():.4f}..{s.max():.4f})")
    return float(s[0])


def _object(seq: dict, path: Path, where: str, name: str, root: Path, T: int, notes: list[str]):
    """Canonical mesh (one rigid body) and its source-frame pose (T,3), (T,3,3) for ``name``."""
    rot = as_array(require(seq, "obj_rot", path, where), path, where + "obj_rot", (T, 3, 3))
    trans = as_array(require(seq, "obj_trans", path, where), path, where + "obj_trans", (T, 3, 1))[:, :, 0]
    s = _scale(seq, path, "obj_scale", T, where)
    if max_det_error(rot) > 1e-3:
        raise InputError(path, where + "obj_rot", "not a rotation matrix (det != 1)")
    cap = root / "captured_objects"
    if name in TWO_PART and "obj_bottom_rot" in seq:
        vt, ft = load_mesh(cap / f"{name}_cleaned_simplified_top.obj")
        vb, fb = load_mesh(cap / f"{name}_cleaned_simplified_bottom.obj")
        b_rot = as_array(seq["obj_bottom_rot"], path, where + "obj_bottom_rot", (T, 3, 3))
        b_trans = as_array(require(seq, "obj_bottom_trans", path, where), path, where + "obj_bottom_trans",
                           (T, 3, 1))[:, :, 0]
        sb = _scale(seq, path, "obj_bottom_scale", T, where)
        # bottom vertices in the top part's (scaled raw) frame at every frame; rigid iff constant over time
        world_b = np.einsum("tij,vj->tvi", b_rot, sb * vb) + b_trans[:, None]
        in_top = np.einsum("tji,tvj->tvi", rot, world_b - trans[:, None])
        dev = float(np.linalg.norm(in_top - in_top[0], axis=-1).max())
        if dev <= RIGID_PARTS_TOL_M:
            v = np.concatenate([s * vt, in_top[0]]) / s
            f = np.concatenate([ft, fb + len(vt)])
            notes.append(f"{name}: top+bottom merged into one rigid mesh (relative motion {dev * 1000:.2f} mm)")
            rule = "top+bottom merged"
        else:
            v, f = load_mesh(cap / f"{name}_cleaned_simplified.obj")
            notes.append(f"{name}: parts move relative to each other by {dev:.3f} m; whole mesh on the top pose")
            rule = "whole mesh, top-part pose"
    else:
        v, f = load_mesh(cap / f"{name}_cleaned_simplified.obj")
        rule = "single part"
    oid = object_id("omomo", name if abs(s - 1.0) < 1e-6 else f"{name}@scale{s:.6g}")
    mesh, c = canonical_object(oid, v, f, cap, scale=s)
    mesh.attrs["two_part_rule"] = rule
    pos = np.einsum("tij,j->ti", rot, c) + trans  # world centroid: p = R (s c_raw) + t
    return mesh, pos, rot


def convert_sequence(seq: dict, path: Path, options: ConvertOptions, *, root: Path, index, split: str,
                     sha256: str = "") -> Converted:
    """One raw OMOMO sequence dict -> one canonical sequence (pure; ``path`` is named in errors)."""
    where = f"[{index}]."
    name = as_str(require(seq, "seq_name", path, where), path, where + "seq_name")
    parts = name.split("_")
    if len(parts) < 3:
        raise InputError(path, where + "seq_name", f"expected sub<N>_<object>_<idx>, got {name!r}")
    obj = parts[1]
    if obj not in OBJECTS:
        raise InputError(path, where + "seq_name", f"unknown OMOMO object {obj!r} (known: {', '.join(OBJECTS)})")
    trans = as_array(require(seq, "trans", path, where), path, where + "trans", (None, 3))
    T = trans.shape[0]
    if T < 2:
        raise InputError(path, where + "trans", f"need >= 2 frames, got {T}")
    root_orient = as_array(require(seq, "root_orient", path, where), path, where + "root_orient", (T, 3))
    pose_body = as_array(require(seq, "pose_body", path, where), path, where + "pose_body", (T, 63))
    betas = as_array(require(seq, "betas", path, where), path, where + "betas", (1, 16))[0]
    t2j = as_array(require(seq, "trans2joint", path, where), path, where + "trans2joint", (3,))
    gender = check_gender(as_str(require(seq, "gender", path, where), path, where + "gender"), path, where + "gender")

    notes: list[str] = []
    mesh, obj_pos, obj_rot = _object(seq, path, where, obj, root, T, notes)
    pose = np.zeros((T, 55, 3))
    pose[:, 0] = root_orient
    pose[:, 1:22] = pose_body.reshape(T, 21, 3)
    rest, kind = rest_joints("smplx", gender, betas, options.body_models_dir)
    if kind == "mean_shape":  # the subject's own pelvis and body offsets are in the file
        rest, kind = _rest_from_offsets(seq, path, where, rest, -t2j, notes)
    text = None
    tfile = root / "omomo_text_anno_json_data" / f"{name}.json"
    if tfile.is_file():
        text = str(load_json(tfile).get(name, "")) or None
    meta = SequenceMeta(dataset="omomo", source_file=str(path), source_sha256=sha256, subject=parts[0],
                        gender=gender, object_id=mesh.object_id, fps=30.0, text=text, split=split,
                        extra={"source_index": str(index), "seq_name": name})  # fmt: skip
    seq_out = smpl_sequence(sequence_id=f"omomo:{name}", meta=meta, model_type="smplx", pose=pose, trans=trans,
                            betas=betas, rest=rest, skeleton_kind=kind, G=np.eye(3), mesh=mesh, obj_pos=obj_pos,
                            obj_rot=obj_rot, options=options, gender=gender)  # fmt: skip
    return Converted(sequences=[seq_out], objects={mesh.object_id: mesh}, notes=notes)


#: Plausibility window (m) of the parent->child offsets along SMPL's -y (down) for hips->knees and knees->ankles.
_LEG_DOWN_M = (0.25, 0.55)


def _rest_from_offsets(seq: dict, path: Path, where: str, rest: np.ndarray, j0: np.ndarray,
                       notes: list[str]) -> tuple[np.ndarray, str]:
    """SMPL-X rest joints with the subject's pelvis ``J0 = -trans2joint`` and body offsets from ``rest_offsets``
    (rows 1-21: joint minus parent, SMPL canonical frame, y-up); hands and face keep the mean-shape offsets.
    Offsets whose thigh/shin segments do not point down by a human length are not trusted (mean shape kept)."""
    out = SK.positions_to_offsets(rest, SK.SMPLX_PARENTS)
    out[0] = j0
    kind = "omomo_pelvis+mean_shape"
    if "rest_offsets" in seq:
        ro = as_array(seq["rest_offsets"], path, where + "rest_offsets", (None, 3))
        if ro.shape[0] not in (22, 24):
            raise InputError(path, where + "rest_offsets", f"expected (24, 3) or (22, 3), got {ro.shape}")
        down = -ro[[4, 5, 7, 8], 1]  # knees (from hips) and ankles (from knees)
        if np.all((down > _LEG_DOWN_M[0]) & (down < _LEG_DOWN_M[1])):
            out[1:22] = ro[1:22]
            kind = "omomo_rest_offsets"
        else:
            notes.append("rest_offsets do not look like SMPL canonical (y-up) offsets: mean-shape body kept")
    return SK.offsets_to_positions(out, SK.SMPLX_PARENTS), kind


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    info = item.info
    return convert_sequence(info["seq"], Path(item.path), options, root=Path(info["root"]), index=info["index"],
                            split=info["split"], sha256=info.get("sha256", ""))


register(Converter("omomo", discover, convert, help="raw OMOMO joblib files + captured_objects/"))
