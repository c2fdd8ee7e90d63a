"""BEHAVE 30 fps parameters (``sequences/<seq>/{smpl,object}_fit_all.npz``) -> canonical sequences (formats.md §2).

Traps handled: the y-down Kinect camera frame (``G = Rx(-90°)``, then a floor from the feet and the object); the
object pose refers to the vertex mean of the **simplified** ``<obj>_fXXXX.ply`` template, for the simplified and
the full mesh alike (the full ``<obj>.obj`` scan is shipped when present, else the template; either is re-centred
on its own vertex centroid with the matching pose change); hands are absolute (flat mean, SMPL-H); rows are keyed by ``frame_times``:
a gap longer than 1.5 frames splits the sequence into segments (never resampled); float32 human vs float64 object
arrays; axis-angle norms up to pi (converted through matrices/quaternions only); per-frame betas (first row used,
deviation recorded); gender from ``info.json``, else the npz, else the subject table.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import SequenceMeta

from .body import rest_joints
from .common import (
    RX_MINUS_90,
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
    load_npz,
    object_id,
    register,
    require,
    sha256_files,
)
from .smplseq import smpl_sequence

FPS = 30.0
#: A step between consecutive frame_times larger than this many frames starts a new segment.
GAP_FRAMES = 1.5
#: Subject -> gender (``xiexh20/behave-dataset: data/const.py: _sub_gender``).
SUBJECT_GENDER = {f"Sub0{i}": "male" for i in range(1, 6)} | {f"Sub0{i}": "female" for i in range(6, 9)}
#: Simplified templates named in ``tools/parse_obj_pose.py`` where an object folder holds several.
TEMPLATES = {"chairblack": "chairblack_f2500.ply", "tablesquare": "tablesquare_f2000.ply",
             "monitor": "monitor_closed_f1000.ply", "backpack": "backpack_f1000.ply"}  # fmt: skip
_TIME_RE = re.compile(r"^t(\d+)\.(\d+)$")


_TIMES_RE = re.compile(r"^t(\d+\.\d+)$", re.MULTILINE)


def frame_seconds(times: np.ndarray, path: Path, fld: str = "frame_times") -> np.ndarray:
    """``'t0003.033'`` strings (T,) -> seconds (T,); malformed or non-increasing -> InputError.

    Rows of one width (BEHAVE's) are parsed on their character codes; any other layout goes through one regex
    pass over all rows (a per-row match was 12 % of a BEHAVE conversion), whose row-by-row check runs only to name
    the first malformed row. Both give ``float()`` of the digits."""
    out = _fixed_width_seconds(np.asarray(times))
    if out is None:
        out = _regex_seconds(times, path, fld)
    if len(out) > 1 and np.any(np.diff(out) <= 0):
        raise InputError(path, fld, f"frame times not increasing at row {int(np.argmin(np.diff(out)) + 1)}")
    return out


def _fixed_width_seconds(times: np.ndarray) -> np.ndarray | None:
    """Seconds (T,) of ``'t<digits>.<digits>'`` rows that all have one width and the point in one column (the
    BEHAVE layout), parsed on the character codes without Python strings; None when they do not (or ``times`` is
    not a str array): the regex path then parses and names a bad row. ``n / 10^k`` of exact integers is the
    correctly rounded decimal, i.e. what ``float()`` gives."""
    if times.dtype.kind != "U" or times.ndim != 1 or times.size == 0:
        return None
    width = times.dtype.itemsize // 4
    codes = np.ascontiguousarray(times).view(np.uint32).reshape(-1, width)
    dots = np.flatnonzero(codes[0] == ord("."))
    if width > 17 or dots.size != 1 or not 2 <= int(dots[0]) <= width - 2:
        return None
    dot = int(dots[0])
    digits = np.delete(codes[:, 1:], dot - 1, axis=1).astype(np.int64) - ord("0")
    if not ((codes[:, 0] == ord("t")).all() and (codes[:, dot] == ord(".")).all()
            and ((digits >= 0) & (digits <= 9)).all()):
        return None
    n = digits @ (10 ** np.arange(digits.shape[1] - 1, -1, -1, dtype=np.int64))
    return n.astype(np.float64) / float(10 ** (width - 1 - dot))


def _regex_seconds(times: np.ndarray, path: Path, fld: str) -> np.ndarray:
    rows = [str(s) for s in times.tolist()]
    joined = "\n".join(rows)
    found = _TIMES_RE.findall(joined)
    if len(found) != len(rows) or joined.count("\n") != max(len(rows) - 1, 0):  # a row with a newline: slow path
        for i, s in enumerate(rows):
            if not _TIME_RE.match(s):
                raise InputError(path, fld, f"row {i}: malformed frame time {s!r} (expected like 't0003.033')")
    return np.array(found, dtype=np.float64)


def segments(seconds: np.ndarray, fps: float = FPS) -> list[tuple[int, int]]:
    """Row ranges [start, stop) without gaps longer than :data:`GAP_FRAMES` frames."""
    breaks = np.where(np.diff(seconds) > GAP_FRAMES / fps)[0] + 1
    edges = [0, *breaks.tolist(), len(seconds)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _split_of(src: Path) -> tuple[dict[str, str], str]:
    split_file = src / "split.json"
    if split_file.is_file():
        data = load_json(split_file)
        out = {}
        for split in ("train", "test"):
            for name in data.get(split, []) if isinstance(data, dict) else []:
                out[str(name)] = split
        return out, "split.json"
    return {}, "Date03 = test (official split rule)"


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    """Every ``sequences/<seq>/smpl_fit_all.npz`` under ``src`` (or ``src`` itself being one sequence folder)."""
    src = Path(src)
    if (src / "smpl_fit_all.npz").is_file():
        seq_dirs, root = [src], src.parent.parent
    elif (src / "sequences").is_dir():
        seq_dirs, root = sorted(p.parent for p in (src / "sequences").glob("*/smpl_fit_all.npz")), src
    else:
        raise InputError(src, None, "expected a BEHAVE root with sequences/<seq>/smpl_fit_all.npz")
    table, rule = _split_of(root)
    items = []
    for d in seq_dirs:
        split = table.get(d.name) or ("test" if d.name.startswith("Date03") else "train")
        if options.split != "all" and split != options.split:
            continue
        items.append(SourceItem(key=d.name, path=str(d / "smpl_fit_all.npz"), frames_hint=0,
                                info={"root": str(root), "split": split, "split_rule": rule}))
    return items


def _template(root: Path, obj: str, seq_path: Path) -> Path:
    folder = root / "objects" / obj
    if obj in TEMPLATES and (folder / TEMPLATES[obj]).is_file():
        return folder / TEMPLATES[obj]
    cands = sorted(folder.glob(f"{obj}_f*.ply"))
    if not cands:
        raise InputError(seq_path, "object", f"simplified template {folder}/{obj}_fXXXX.ply not found")
    return cands[0]


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    hpath = Path(item.path)
    seq_dir = hpath.parent
    opath = seq_dir / "object_fit_all.npz"
    root = Path(item.info.get("root", seq_dir.parent.parent))
    h, o = load_npz(hpath), load_npz(opath)
    poses = as_array(require(h, "poses", hpath), hpath, "poses", (None, 156))
    T = poses.shape[0]
    if T < 1:
        raise InputError(hpath, "poses", "no frames")
    betas_all = as_array(require(h, "betas", hpath), hpath, "betas", (T, 10))
    trans = as_array(require(h, "trans", hpath), hpath, "trans", (T, 3))
    times = as_array(require(h, "frame_times", hpath), hpath, "frame_times", (T,), kind="str")
    angles = as_array(require(o, "angles", opath), opath, "angles", (T, 3))
    otrans = as_array(require(o, "trans", opath), opath, "trans", (T, 3))
    otimes = as_array(require(o, "frame_times", opath), opath, "frame_times", (T,), kind="str")
    if not np.array_equal(times, otimes):
        raise InputError(opath, "frame_times", "object frame_times differ from the SMPL file's")
    seconds = frame_seconds(times, hpath)

    name = seq_dir.name
    parts = name.split("_")
    info_path = seq_dir / "info.json"
    info = load_json(info_path) if info_path.is_file() else {}
    obj = str(info.get("cat") or (parts[2] if len(parts) > 2 else ""))
    if not obj:
        raise InputError(seq_dir, "object", f"cannot tell the object of {name!r} (no info.json 'cat')")
    subject = parts[1] if len(parts) > 1 else ""
    if "gender" in info:
        gender = check_gender(str(info["gender"]), info_path)
    elif "gender" in h:
        gender = check_gender(as_str(h["gender"], hpath, "gender"), hpath)
    elif subject in SUBJECT_GENDER:
        gender = SUBJECT_GENDER[subject]
    else:
        raise InputError(hpath, "gender", f"no gender in info.json or the npz, and unknown subject {subject!r}")

    tpath = _template(root, obj, seq_dir)
    v, f = load_mesh(tpath)
    c_simp = v.mean(axis=0)  # BEHAVE poses every mesh of the object relative to the simplified template's mean
    full = root / "objects" / obj / f"{obj}.obj"
    if full.is_file():  # the full scan is the better mesh to ship; it is posed with the same centre
        v, f = load_mesh(full)
        tpath = full
    oid = object_id("behave", obj)
    mesh, c = canonical_object(oid, v, f, tpath, G=RX_MINUS_90, center=c_simp)
    betas = betas_all[0]
    notes = []
    beta_dev = float(np.abs(betas_all - betas).max())
    if beta_dev > 1e-6:
        notes.append(f"betas vary over rows by up to {beta_dev:.3g}; row 0 used")
    rest, kind = rest_joints("smplh", gender, betas, options.body_models_dir, flat_hand_mean=True)
    obj_rot = R.axis_angle_to_matrix(angles)
    otrans = otrans + np.einsum("tij,j->ti", obj_rot, c - c_simp)  # the shipped mesh's own centroid (0 for the template)
    segs = segments(seconds)
    if len(segs) > 1:
        notes.append(f"frame_times gaps: split into {len(segs)} segments")
    sha = sha256_files([hpath, opath])
    seqs = []
    for k, (a, b) in enumerate(segs):
        sid = f"behave:{name}" if len(segs) == 1 else f"behave:{name}:seg{k}"
        meta = SequenceMeta(dataset="behave", source_file=str(hpath), source_sha256=sha, subject=subject,
                            gender=gender, object_id=oid, fps=FPS, split=item.info.get("split"),
                            action=parts[3] if len(parts) > 3 else None,
                            extra={"start_time_s": float(seconds[a]), "source_rows": f"{a}:{b}",
                                   "hands": "absolute (flat mean)", "split_rule": item.info.get("split_rule", ""),
                                   "beta_row_deviation": beta_dev})  # fmt: skip
        seqs.append(smpl_sequence(
            sequence_id=sid, meta=meta, model_type="smplh", pose=poses[a:b].reshape(-1, 52, 3),
            trans=trans[a:b], betas=betas, rest=rest, skeleton_kind=kind, G=RX_MINUS_90, mesh=mesh,
            obj_pos=otrans[a:b], obj_rot=obj_rot[a:b], options=options, gender=gender,
        ))  # fmt: skip
    return Converted(sequences=seqs, objects={oid: mesh}, notes=notes)


register(Converter("behave", discover, convert, help="BEHAVE 30 fps parameter release"))
