"""HODome / NeuralDome -> canonical sequences (formats.md §3), both public layouts:

* legacy per-frame JSON (``mocap/<Seq>/smplh/<frame:06d>.json`` with EasyMocap ``poses, shapes, Rh, Th[, handl,
  handr]`` and ``mocap/<Seq>/object/refine/json/<frame:06d>.json`` with ``object_R`` (6D) and ``object_T``), meshes
  ``scaned_object/<obj>/<obj>_face1000.obj`` (uncentred);
* ground-aligned npz (``smplx/<Seq>.npz`` + ``object/<Seq>.npz``; object on the vertex-mean-centred mesh).

Traps handled: the 6D object rotation decodes to the **transpose** of the rotation (legacy; ``v = v_tmpl·Rᵀ + T``);
EasyMocap ``Rh`` rotates about the model origin, so ``transl = Th - J0 + R(Rh)·J0`` (and a non-zero ``poses[0:3]``
composes after ``Rh``); the native 60 fps is resampled to 30 fps (slerp for every rotation, lerp for
translations; gaps in the frame numbers split the sequence instead). 12-PCA hands are decoded only with MANO
files (``--body-models``); otherwise the hands are left at rest (noted). Up axis: +y (inferred for the ground
npz, assumed for the legacy dome frame — unverified); the legacy floor is re-derived from the feet.
The 6D layout is SPIN/EasyMocap's ``rot6d_to_rotmat`` (the six numbers are the (3, 2) first two columns,
row-major) **(unverified for NeuralDome)**.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import SequenceMeta

from .body import decode_pca_hands, rest_joints
from .common import (
    RX_PLUS_90,
    Converted,
    Converter,
    ConvertOptions,
    SourceItem,
    as_array,
    canonical_object,
    combine_sha256,
    lerp_at,
    load_mesh,
    load_npz,
    max_det_error,
    object_id,
    register,
    require,
    resample_indices,
    sha256_files,
    slerp_at,
)
from .smplseq import smpl_sequence

SOURCE_FPS = 60.0
TARGET_FPS = 30.0
#: The keys of a ground-layout ``smplx/<Seq>.npz`` that the converter reads.
GROUND_KEYS = frozenset({"frame_ids", "global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "transl",
                         "betas", "jaw_pose", "leye_pose", "reye_pose"})
GAP_FRAMES = 2.5  # source frames: one missing 60 fps frame is interpolated, longer gaps split


def sixd_easymocap_to_matrix(x: np.ndarray) -> np.ndarray:
    """SPIN/EasyMocap 6D (..., 6) = the (3, 2) first two columns, row-major -> rotation matrices (..., 3, 3)."""
    x = np.asarray(x, dtype=np.float64).reshape(*np.shape(x)[:-1], 3, 2)
    return R.sixd_to_matrix(np.concatenate([x[..., 0], x[..., 1]], axis=-1), layout="columns")


def matrix_to_sixd_easymocap(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sixd_easymocap_to_matrix` (for fixture writers)."""
    return np.asarray(m)[..., :, :2].reshape(*np.shape(m)[:-2], 6)


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    src = Path(src)
    items = []
    if (src / "mocap").is_dir():
        for d in sorted((src / "mocap").iterdir()):
            if (d / "smplh").is_dir():
                items.append(SourceItem(key=f"legacy/{d.name}", path=str(d / "smplh"),
                                        info={"root": str(src), "layout": "legacy", "seq": d.name}))
    if (src / "smplx").is_dir():
        for f in sorted((src / "smplx").glob("*.npz")):
            items.append(SourceItem(key=f"ground/{f.stem}", path=str(f),
                                    info={"root": str(src), "layout": "ground", "seq": f.stem}))
    if not items:
        raise InputError(src, None, "expected a HODome root with mocap/<Seq>/smplh/ or smplx/<Seq>.npz")
    if options.split != "all":
        raise InputError(src, "split", f"--split {options.split}: HODome has no official train/test split")
    return items  # HODome has no official split: every sequence is kept (split unset)


def _frames(folder: Path) -> list[tuple[int, str]]:
    """``(frame number, path)`` of the per-frame JSON files in ``folder``, sorted by file name (``os.scandir``:
    ``Path.glob`` + sorting Paths was ~40 % of a legacy conversion)."""
    try:
        names = sorted(e.name for e in os.scandir(folder) if e.name.endswith(".json"))
    except FileNotFoundError:
        names = []
    if not names:
        raise InputError(folder, None, "no per-frame JSON files")
    out = []
    for name in names:
        stem = name[:-5]
        if not stem.isdigit():
            raise InputError(folder / name, None, "per-frame files must be named <frame:06d>.json")
        out.append((int(stem), os.path.join(folder, name)))
    return out


def _read_all(files: list[tuple[int, str]], digests: list[str]) -> dict[int, bytes]:
    """Each file's bytes, read once: its SHA-256 (appended to ``digests``, the per-file digests that
    ``common.combine_sha256`` combines, as ``sha256_files``) and its JSON both come from them."""
    data = {}
    for fr, path in files:
        try:
            with open(path, "rb") as fh:
                b = fh.read()
        except OSError as exc:
            raise InputError(path, None, f"unreadable: {exc}") from exc
        digests.append(hashlib.sha256(b).hexdigest())
        data[fr] = b
    return data


def _parse_json(path: str, b: bytes) -> object:
    try:
        return json.loads(b)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, None, f"truncated or corrupt JSON: {exc}") from exc


def _legacy_arrays(seq_dir: Path) -> tuple[dict, str]:
    """Stack the per-frame JSON of one legacy sequence (only frames present for both human and object); also the
    provenance hash of every JSON file of the sequence (``sha256_files`` over the human then the object files)."""
    hlist, olist = _frames(seq_dir / "smplh"), _frames(seq_dir / "object" / "refine" / "json")
    digests: list[str] = []
    hdata, odata = _read_all(hlist, digests), _read_all(olist, digests)
    hfiles, ofiles = dict(hlist), dict(olist)
    frames = sorted(set(hfiles) & set(ofiles))
    if not frames:
        raise InputError(seq_dir, "frames", "no frame has both a human and an object JSON")
    cols = {k: [] for k in ("poses", "shapes", "Rh", "Th", "handl", "handr", "object_R", "object_T")}
    for fr in frames:
        hp = hfiles[fr]
        annots = require(_parse_json(hp, hdata[fr]), "annots", hp)
        if not isinstance(annots, list) or not annots or not isinstance(annots[0], dict):
            raise InputError(hp, "annots", "expected a non-empty list of parameter dicts")
        a = annots[0]
        for k in ("poses", "shapes", "Rh", "Th"):
            cols[k].append(np.asarray(require(a, k, hp, "annots[0]."), dtype=np.float64).reshape(-1))
        for k in ("handl", "handr"):
            cols[k].append(np.asarray(a.get(k, np.zeros(0)), dtype=np.float64).reshape(-1))
        op = ofiles[fr]
        o = _parse_json(op, odata[fr])
        cols["object_R"].append(np.asarray(require(o, "object_R", op), dtype=np.float64).reshape(-1))
        cols["object_T"].append(np.asarray(require(o, "object_T", op), dtype=np.float64).reshape(-1))
    out = {"frames": np.asarray(frames)}
    for k, v in cols.items():
        lens = {x.size for x in v}
        if len(lens) != 1:
            raise InputError(seq_dir, k, f"per-frame lengths differ: {sorted(lens)}")
        out[k] = np.stack(v)
    return out, combine_sha256(digests)


def _source_rows(seconds: np.ndarray):
    """How the 30 fps samples of source times ``seconds`` (T,) s are taken: ``(rows, None, None)`` when every
    target time falls on a source sample (regular 60 fps capture: weights < 1e-9 of a frame) — ``rows`` a slice
    when evenly spaced (a view, no copy), else an index array — or ``(None, left, w)`` for slerp/lerp."""
    _, left, w = resample_indices(seconds, TARGET_FPS)
    if not np.all(w < 1e-9):
        return None, left, w
    step = int(left[1] - left[0]) if len(left) > 1 else 1
    if step > 0 and np.array_equal(left, left[0] + step * np.arange(len(left))):
        return slice(int(left[0]), int(left[-1]) + 1, step), None, None
    return left, None, None


def _interpolate(left: np.ndarray, w: np.ndarray, pose: np.ndarray, trans: np.ndarray, orot: np.ndarray,
                 otrans: np.ndarray):
    """Slerp every joint (axis-angle (T, J, 3)) and object rotation ((T, 3, 3)), lerp the translations (T, 3) m."""
    q = slerp_at(R.axis_angle_to_quat(pose), left, w)
    oq = slerp_at(R.matrix_to_quat(orot), left, w)
    return (R.quat_to_axis_angle(q), lerp_at(trans, left, w), R.quat_to_matrix(oq), lerp_at(otrans, left, w))


def _resample(seconds: np.ndarray, pose: np.ndarray, trans: np.ndarray, orot: np.ndarray, otrans: np.ndarray):
    """60 fps -> 30 fps: slerp every joint and object rotation, lerp the translations.  When every 30 fps time
    falls on a source sample (regular 60 fps capture: weights < 1e-9 of a frame) this is a gather of every second
    frame, taken directly: the same rotations, the source's own axis-angle values, and 3x faster."""
    rows, left, w = _source_rows(seconds)
    if rows is not None:
        return pose[rows], trans[rows], orot[rows], otrans[rows]
    return _interpolate(left, w, pose, trans, orot, otrans)


def _f64(x: np.ndarray) -> np.ndarray:
    """float64 view or exact copy (the ground npz stores float32: only the rows kept are converted)."""
    return np.asarray(x, dtype=np.float64)


def _offset_rows(rows, s0: int):
    """``rows`` (slice or index array) of a segment starting at row ``s0`` as rows of the whole sequence."""
    if isinstance(rows, slice):
        return slice(rows.start + s0, rows.stop + s0, rows.step)
    return rows + s0


def _segments(frames: np.ndarray) -> list[tuple[int, int]]:
    breaks = np.where(np.diff(frames) > GAP_FRAMES)[0] + 1
    edges = [0, *breaks.tolist(), len(frames)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b - a >= 2]


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    root, seq_name, layout = Path(item.info["root"]), item.info["seq"], item.info["layout"]
    obj = seq_name.split("_")[-1]
    notes: list[str] = []
    if layout == "legacy":
        seq_dir = root / "mocap" / seq_name
        a, sha = _legacy_arrays(seq_dir)
        where = seq_dir / "smplh"
        T = len(a["frames"])
        poses = a["poses"]
        if poses.shape[1] not in (66, 156):
            raise InputError(where, "annots[0].poses", f"expected 66 (body) or 156 (body + hands) values, "
                                                       f"got {poses.shape[1]}")  # fmt: skip
        for k in ("poses", "Rh", "Th", "shapes"):
            as_array(a[k], where, f"annots[0].{k}", (T, None))
        betas = as_array(a["shapes"][0], where, "annots[0].shapes", (16,))
        pose = np.zeros((T, 52, 3))
        pose[:, : poses.shape[1] // 3] = poses.reshape(T, -1, 3)
        if poses.shape[1] == 66 and a["handl"].shape[1]:
            decoded = decode_pca_hands("smplh", "neutral", options.body_models_dir, 16, pose, a["handl"], a["handr"])
            if decoded is None:
                notes.append("12-PCA hands need MANO files to decode: hands left at rest")
            else:
                pose = decoded
                notes.append(f"hands decoded from {a['handl'].shape[1]} PCA coefficients (MANO basis)")
        rest, kind = rest_joints("smplh", "neutral", betas, options.body_models_dir, flat_hand_mean=False)
        j0 = rest[0]
        rh = R.axis_angle_to_matrix(as_array(a["Rh"], where, "annots[0].Rh", (T, 3)))
        th = as_array(a["Th"], where, "annots[0].Th", (T, 3))
        pose[:, 0] = R.matrix_to_axis_angle(rh @ R.axis_angle_to_matrix(pose[:, 0]))  # Rh after poses[0:3]
        trans = th - j0 + np.einsum("tij,j->ti", rh, j0)  # EasyMocap Rh about the origin -> smplx transl
        opath = seq_dir / "object" / "refine" / "json"
        orot = np.swapaxes(sixd_easymocap_to_matrix(as_array(a["object_R"], opath, "object_R", (T, 6))), -1, -2)
        otrans = as_array(a["object_T"], opath, "object_T", (T, 3))
        mpath = root / "scaned_object" / obj / f"{obj}_face1000.obj"
        v, f = load_mesh(mpath)
        mesh, c = canonical_object(object_id("hodome", obj), v, f, mpath, G=RX_PLUS_90)
        otrans = otrans + np.einsum("tij,j->ti", orot, c)  # uncentred template: p = R c + T
        frames, floor, model = a["frames"], "feet+object", "smplh"

        def pose_rows(rows, pose=pose):
            return pose[rows]
    else:
        hpath = Path(item.path)
        opath = root / "object" / f"{seq_name}.npz"
        h, o = load_npz(hpath, GROUND_KEYS), load_npz(opath)  # not the unused expression coefficients
        frames = as_array(require(h, "frame_ids", hpath), hpath, "frame_ids", (None,), kind="int")
        T = len(frames)
        go = as_array(require(h, "global_orient", hpath), hpath, "global_orient", (T, 3), keep_float=True)
        body = as_array(require(h, "body_pose", hpath), hpath, "body_pose", (T, 63), keep_float=True)
        lh = as_array(require(h, "left_hand_pose", hpath), hpath, "left_hand_pose", (T, 45), keep_float=True)
        rhp = as_array(require(h, "right_hand_pose", hpath), hpath, "right_hand_pose", (T, 45), keep_float=True)
        trans = as_array(require(h, "transl", hpath), hpath, "transl", (T, 3), keep_float=True)
        b = as_array(require(h, "betas", hpath), hpath, "betas", (None,) * np.ndim(h["betas"]))
        betas = b.reshape(-1, b.shape[-1])[0]
        if betas.size != 10:
            raise InputError(hpath, "betas", f"expected 10 betas (smplx neutral), got {betas.size}")
        blocks = [(slice(0, 1), go.reshape(T, 1, 3)), (slice(1, 22), body.reshape(T, 21, 3))]
        for k, sl in (("jaw_pose", 22), ("leye_pose", 23), ("reye_pose", 24)):
            if k in h:
                blk = as_array(h[k], hpath, k, (T, 3), keep_float=True)
                blocks.append((slice(sl, sl + 1), blk.reshape(T, 1, 3)))
        blocks += [(slice(25, 40), lh.reshape(T, 15, 3)), (slice(40, 55), rhp.reshape(T, 15, 3))]

        def pose_rows(rows, blocks=blocks):  # the (n, 55, 3) SMPL-X pose of source rows ``rows`` only
            n = len(range(T)[rows]) if isinstance(rows, slice) else len(rows)
            out = np.zeros((n, 55, 3))
            for sl, block in blocks:
                out[:, sl] = block[rows]  # float32 -> float64 is exact
            return out

        rest, kind = rest_joints("smplx", "neutral", betas, options.body_models_dir, flat_hand_mean=True)
        orot = as_array(require(o, "object_R", opath), opath, "object_R", (T, 3, 3), keep_float=True)
        otrans = as_array(require(o, "object_T", opath), opath, "object_T", (T, 3), keep_float=True)
        mpath = root / "scaned_object" / obj / f"{obj}_face1000.obj"
        v, f = load_mesh(mpath)
        mesh, _ = canonical_object(object_id("hodome", obj), v, f, mpath, G=RX_PLUS_90)  # the npz poses the vertex-mean-centred mesh
        floor, model = "source", "smplx"
        sha = sha256_files([hpath, opath])
    if max_det_error(orot) > 1e-3:
        raise InputError(item.path, "object_R", "not a rotation (det != 1)")

    seqs = []
    segs = _segments(np.asarray(frames))
    if not segs:
        raise InputError(item.path, "frames", "no run of >= 2 consecutive frames")
    if len(segs) > 1:
        notes.append(f"frame-number gaps: split into {len(segs)} segments")
    for k, (s0, s1) in enumerate(segs):
        secs = np.asarray(frames[s0:s1], dtype=np.float64) / SOURCE_FPS
        rows, left, w = _source_rows(secs)
        if rows is not None:  # regular clock: the 30 fps samples are source rows (the pose is built on those only)
            rows = _offset_rows(rows, s0)
            p30, t30, r30, o30 = pose_rows(rows), _f64(trans[rows]), _f64(orot[rows]), _f64(otrans[rows])
        else:
            p30, t30, r30, o30 = _interpolate(left, w, pose_rows(slice(s0, s1)), _f64(trans[s0:s1]),
                                              _f64(orot[s0:s1]), _f64(otrans[s0:s1]))
        sid = f"hodome:{layout}:{seq_name}" + ("" if len(segs) == 1 else f":seg{k}")
        meta = SequenceMeta(dataset="hodome", source_file=str(item.path), source_sha256=sha,
                            subject=seq_name.split("_")[0], gender="neutral", object_id=mesh.object_id, fps=TARGET_FPS,
                            extra={"layout": layout, "source_fps": SOURCE_FPS, "resampled": "slerp/lerp 60->30",
                                   "start_frame": int(frames[s0]), "up_axis_assumed": "+y"})  # fmt: skip
        seqs.append(smpl_sequence(sequence_id=sid, meta=meta, model_type=model, pose=p30, trans=t30, betas=betas,
                                  rest=rest, skeleton_kind=kind, G=RX_PLUS_90, mesh=mesh, obj_pos=o30, obj_rot=r30,
                                  options=options, floor=floor, gender="neutral",
                                  flat_hand_mean=(model == "smplx")))  # fmt: skip
    return Converted(sequences=seqs, objects={mesh.object_id: mesh}, notes=notes)


register(Converter("hodome", discover, convert, help="HODome/NeuralDome legacy per-frame JSON or ground npz"))
