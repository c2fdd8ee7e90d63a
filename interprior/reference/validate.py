"""Validator of reference files: schema, dtypes, shapes, finiteness, unit quaternions, fps, velocities,
floor contact, foot skating and teleports.

Reads the HDF5 file directly (not through :mod:`interprior.reference.io`) so a broken file yields a report
rather than an exception.  Every check of every sequence gets a row (``ok`` / ``warning`` / ``error`` /
``skipped``) so ``interprior validate`` can print one table per sequence.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import h5py
import numpy as np

from interprior.geometry import rotations as R
from interprior.reference import schema as S

CHECKS = ("schema", "dtype", "shape", "finite", "unit_quat", "fps", "velocity", "floor", "foot_skating",
          "teleport")  # fmt: skip
_FOOT_RE = re.compile(r"(ankle|toe|foot)", re.IGNORECASE)


@dataclass
class ValidationConfig:
    """Thresholds (SI units) of the physical checks."""

    quat_tol: float = 1e-3  # | |q| - 1 |
    velocity_rel_tol: float = 0.25  # RMS(stored - finite difference) / RMS(finite difference)
    velocity_abs_floor: float = 0.05  # m/s or rad/s: below this RMS a track counts as static
    floor_tol: float = 0.03  # m below z = 0 tolerated (joint centres, mesh noise)
    floor_error: float = 0.15  # m below z = 0 is an error
    float_height: float = 0.25  # m: a human whose lowest body never comes closer to the floor is not floor-aligned
    foot_contact_height: float = 0.03  # m above the foot's lowest height counts as ground contact
    foot_skate_speed: float = 0.3  # m/s horizontal speed of a foot in contact counts as skating
    foot_skate_ratio: float = 0.25  # fraction of contact frames skating that triggers a warning
    teleport_speed: float = 10.0  # m/s between two frames is a jump (0.33 m per frame at 30 fps)
    teleport_ang_speed: float = 60.0  # rad/s between two frames is a jump


@dataclass
class Issue:
    level: str  # "error" | "warning"
    check: str
    field: str
    message: str


@dataclass
class SequenceReport:
    sequence_id: str
    num_frames: int = 0
    issues: list[Issue] = field(default_factory=list)
    checks: dict[str, str] = field(default_factory=dict)  # check -> ok | warning | error | skipped
    stats: dict[str, float] = field(default_factory=dict)

    def add(self, level: str, check: str, fld: str, message: str) -> None:
        self.issues.append(Issue(level, check, fld, message))
        if level == "error" or self.checks.get(check) != "error":
            self.checks[check] = level

    def passed(self, check: str) -> None:
        self.checks.setdefault(check, "ok")

    @property
    def errors(self) -> list[Issue]:
        return [i for i in self.issues if i.level == "error"]

    @property
    def warnings(self) -> list[Issue]:
        return [i for i in self.issues if i.level == "warning"]


@dataclass
class ValidationReport:
    path: str
    strict: bool = False
    file_issues: list[Issue] = field(default_factory=list)
    sequences: list[SequenceReport] = field(default_factory=list)

    @property
    def errors(self) -> list[tuple[str, Issue]]:
        out = [("", i) for i in self.file_issues if i.level == "error"]
        return out + [(s.sequence_id, i) for s in self.sequences for i in s.errors]

    @property
    def warnings(self) -> list[tuple[str, Issue]]:
        out = [("", i) for i in self.file_issues if i.level == "warning"]
        return out + [(s.sequence_id, i) for s in self.sequences for i in s.warnings]

    @property
    def ok(self) -> bool:
        """No errors (and, with ``strict``, no warnings either)."""
        return not self.errors and not (self.strict and self.warnings)

    def to_dict(self) -> dict:
        return {"path": self.path, "strict": self.strict, "ok": self.ok,
                "file_issues": [asdict(i) for i in self.file_issues],
                "sequences": [asdict(s) for s in self.sequences]}


# ------------------------------------------------------------------------------------------------ file level
def validate_file(path: str | Path, strict: bool = False, config: ValidationConfig | None = None,
                  progress: bool = False) -> ValidationReport:
    """Validate every part of a reference file; never raises on bad content (see :class:`ValidationReport`)."""
    cfg = config or ValidationConfig()
    report = ValidationReport(str(path), strict)

    def file_err(fld, msg, level="error"):
        report.file_issues.append(Issue(level, "schema", fld, msg))

    try:
        import hdf5plugin  # noqa: F401
    except ImportError:  # pragma: no cover
        pass
    try:
        h5 = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as exc:
        file_err("", f"not a readable HDF5 file (missing, truncated or corrupt): {exc}")
        return report
    with h5:
        a = h5.attrs
        fmt = a.get("format", None)
        if fmt != S.FORMAT_NAME:
            file_err("format", f"format attribute is {fmt!r}, expected {S.FORMAT_NAME!r}")
            return report
        version = int(a.get("format_version", -1))
        if version > S.FORMAT_VERSION:
            file_err("format_version", f"format version {version} is newer than this validator ({S.FORMAT_VERSION})")
            return report
        for k, want in (("up", "z"), ("quat", "wxyz"), ("units", "m")):
            if a.get(k) != want:
                file_err(k, f"attribute {k} is {a.get(k)!r}, expected {want!r}")
        for k in ("fps", "created_by", "created_at"):
            if k not in a:
                file_err(k, "missing file attribute")
        fps = float(a.get("fps", S.DEFAULT_FPS))
        bodies = _check_embodiments(h5, file_err)
        objects = _check_objects(h5, file_err)
        seqs = h5.get("sequences")
        if seqs is None:
            file_err("sequences", "missing /sequences group")
            return report
        names = list(seqs.keys())
        leftovers = [n for n in names if n.startswith("__")]
        if leftovers:
            file_err("sequences", f"leftovers of an interrupted update: {leftovers}", "warning")
        ids = [n for n in names if not n.startswith("__")]
        it = ids
        if progress:
            from rich.progress import track

            it = track(ids, description="validate", transient=True)
        for sid in it:
            report.sequences.append(validate_sequence_group(seqs[sid], sid, fps, bodies, objects, cfg))
        has_index = "index" in h5
    if has_index:
        _check_index(path, report)
    return report


def _check_index(path, report: ValidationReport) -> None:
    """The consolidated ``/index`` (docs/format.md) must agree with every sequence's HDF5 objects.  Readers only
    spot-check it, so a tool that replaced datasets behind interprior's back is caught here."""
    from interprior.reference.io import open_reference

    with open_reference(path) as ref:
        idx = ref._get_index()
        if not idx:
            report.file_issues.append(Issue("warning", "index", "index", "the consolidated index is stale and not "
                                            "used (reads take the slower per-object path); rebuild it with "
                                            "interprior.reference.io.consolidate_file"))
            return
        bad = [sid for sid in ref.sequence_ids if not idx._agrees(ref, sid)]
    if bad:
        report.file_issues.append(Issue("error", "index", "index", f"index entries of {len(bad)} sequences disagree "
                                        f"with their HDF5 objects (e.g. {bad[:3]}); rebuild it with "
                                        "interprior.reference.io.consolidate_file"))


def _check_embodiments(h5, err) -> dict[str, list[str]]:
    out = {}
    for name, g in h5.get("embodiments", {}).items():
        try:
            names = [n.decode() if isinstance(n, bytes) else str(n) for n in g["body_names"][()]]
            parents = g["parents"][()]
        except (KeyError, OSError) as exc:
            err(f"embodiments/{name}", f"needs body_names and parents: {exc}")
            continue
        if parents.shape != (len(names),) or not np.issubdtype(parents.dtype, np.integer):
            err(f"embodiments/{name}/parents", f"expected ({len(names)},) integers, got {parents.shape} {parents.dtype}")
        elif (parents < 0).sum() != 1 or np.any(parents >= np.arange(len(names))):
            err(f"embodiments/{name}/parents", "must have one root (-1) and parents listed before children")
        if "kind" not in g.attrs:
            err(f"embodiments/{name}", "missing attribute kind")
        if "rest_offsets" in g and g["rest_offsets"].shape != (len(names), 3):
            err(f"embodiments/{name}/rest_offsets", f"expected ({len(names)}, 3), got {g['rest_offsets'].shape}")
        out[name] = names
    return out


def _check_objects(h5, err) -> dict[str, np.ndarray]:
    out = {}
    for name, g in h5.get("objects", {}).items():
        try:
            v, f = g["vertices"][()], g["faces"][()]
        except (KeyError, OSError) as exc:
            err(f"objects/{name}", f"needs vertices and faces: {exc}")
            continue
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            err(f"objects/{name}/vertices", f"expected finite (V, 3), got {v.shape}")
            continue
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer) or (f.size and (
                f.min() < 0 or f.max() >= len(v))):
            err(f"objects/{name}/faces", f"expected (F, 3) integer indices into {len(v)} vertices")
        for k in ("source", "mesh_sha256", "centering"):
            if k not in g.attrs:
                err(f"objects/{name}", f"missing attribute {k}", "warning")
        out[name] = v[:: max(1, len(v) // 512)].astype(np.float64)
    return out


# ------------------------------------------------------------------------------------------------ sequence level
_REQUIRED = [f"human/{n}" for n in S.HUMAN_FIELDS] + [f"object/{n}" for n in S.OBJECT_FIELDS]


def validate_sequence_group(g: h5py.Group, sid: str, file_fps: float, bodies: dict, objects: dict,
                            cfg: ValidationConfig) -> SequenceReport:
    rep = SequenceReport(sid)
    a = g.attrs
    for k in S.SEQUENCE_ATTRS:
        if k not in a:
            rep.add("error", "schema", k, "missing attribute")
    T = int(a.get("num_frames", 0))
    rep.num_frames = T
    if T < 1:
        rep.add("error", "schema", "num_frames", f"num_frames must be >= 1, got {T}")
    emb = str(a.get("embodiment", ""))
    B = len(bodies[emb]) if emb in bodies else None
    if emb not in bodies:
        rep.add("error", "schema", "embodiment", f"embodiment {emb!r} is not in /embodiments")
    obj_id = str(a.get("object_id", ""))
    if obj_id and obj_id not in objects:
        rep.add("warning", "schema", "object_id", f"object {obj_id!r} is not in /objects")
    arrays = _read_arrays(g, rep, T, B)
    rep.passed("schema"), rep.passed("dtype"), rep.passed("shape")
    fps = float(a.get("fps", 0.0))
    if fps <= 0:
        rep.add("error", "fps", "fps", f"fps must be > 0, got {fps}")
    elif abs(fps - file_fps) > 1e-6:
        rep.add("error", "fps", "fps", f"sequence fps {fps:g} differs from the file's fps {file_fps:g}")
    rep.passed("fps")
    for name, arr in arrays.items():
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1) if arr.ndim else np.array([True])
            rep.add("error", "finite", name, f"{int(bad.sum())} frame(s) with NaN/inf, first at frame "
                                             f"{int(np.argmax(bad))}")
    rep.passed("finite")
    for name in ("human/root_quat", "human/body_quat", "object/quat"):
        if name in arrays:
            dev = np.abs(np.linalg.norm(arrays[name].astype(np.float64), axis=-1) - 1.0)
            dev = np.nan_to_num(dev, nan=0.0)
            rep.stats[f"max_quat_norm_error:{name}"] = float(dev.max()) if dev.size else 0.0
            if dev.size and dev.max() > cfg.quat_tol:
                rep.add("error", "unit_quat", name, f"{int((dev > cfg.quat_tol).reshape(T, -1).any(1).sum())} "
                                                   f"frame(s) with | |q| - 1 | up to {dev.max():.3g}")
    rep.passed("unit_quat")
    if fps > 0 and T >= 3:
        _check_velocities(rep, arrays, fps, cfg)
        _check_floor(rep, arrays, objects.get(obj_id), cfg)
        _check_feet(rep, arrays, bodies.get(emb), fps, cfg)
        _check_teleports(rep, arrays, fps, cfg)
    else:
        for c in ("velocity", "floor", "foot_skating", "teleport"):
            rep.checks.setdefault(c, "skipped")
    return rep


def _read_arrays(g, rep: SequenceReport, T: int, B: int | None) -> dict[str, np.ndarray]:
    """Read and shape-check every known dataset; arrays failing their checks are left out of the result."""
    from interprior.reference.io import LAST_DIM, PER_BODY, SEQUENCE_DTYPES, STATIC_FIELDS

    out = {}
    for name in _REQUIRED:
        if name not in g:
            rep.add("error", "schema", name, "missing dataset")
    for name, want in SEQUENCE_DTYPES.items():
        if name not in g:
            continue
        try:
            arr = g[name][()]
        except OSError as exc:
            rep.add("error", "schema", name, f"unreadable (truncated file?): {exc}")
            continue
        if arr.dtype != want:
            ok_kind = arr.dtype.kind == want.kind
            rep.add("warning" if ok_kind else "error", "dtype", name, f"dtype {arr.dtype}, expected {want}")
            if not ok_kind:
                continue
        if name in STATIC_FIELDS:
            out[name] = arr
            continue
        last, per_body = LAST_DIM.get(name), name in PER_BODY
        problem = None
        if arr.ndim == 0 or arr.shape[0] != T:
            problem = f"first axis must be num_frames={T}, got shape {arr.shape}"
        elif per_body and B is not None and (arr.ndim < 2 or arr.shape[1] != B):
            problem = f"second axis must be the embodiment's {B} bodies, got shape {arr.shape}"
        elif last is not None and arr.shape[-1] != last:
            problem = f"last axis must be {last}, got shape {arr.shape}"
        if problem:
            rep.add("error", "shape", name, problem)
            continue
        if name in ("contact/body", "contact/object", "contact/ground") and not np.isin(arr, (-1, 0, 1)).all():
            rep.add("error", "schema", name, "values must be in {-1, 0, 1}")
        out[name] = arr
    return out


def _rel_residual(stored: np.ndarray, candidates: list[np.ndarray], floor: float) -> float:
    """Smallest RMS(stored - c) / max(RMS(c), floor) over candidate finite differences, frames 1..T-2."""
    best = np.inf
    s = stored[1:-1].astype(np.float64)
    for c in candidates:
        c = c[1:-1]
        res = np.sqrt(np.nanmean((s - c) ** 2))
        scale = max(float(np.sqrt(np.nanmean(c**2))), floor)
        best = min(best, res / scale)
    return float(best)


def _check_velocities(rep, arrays, fps, cfg) -> None:
    pairs = (("human/body_lin_vel", "human/body_pos", "lin"), ("human/body_ang_vel", "human/body_quat", "ang"),
             ("object/lin_vel", "object/pos", "lin"), ("object/ang_vel", "object/quat", "ang"))
    for vel_name, src_name, kind in pairs:
        if vel_name not in arrays or src_name not in arrays:
            continue
        src = arrays[src_name].astype(np.float64)
        if kind == "lin":
            back = R.linear_velocity(src, fps)
            central = np.concatenate([back[:1], (src[2:] - src[:-2]) * fps / 2, back[-1:]], axis=0)
        else:
            src = R.quat_normalize(src)
            back = R.angular_velocity(src, fps)
            central = np.concatenate([back[:1], (back[1:-1] + back[2:]) / 2, back[-1:]], axis=0)
        forward = np.concatenate([back[1:], back[-1:]], axis=0)
        rel = _rel_residual(arrays[vel_name], [back, central, forward], cfg.velocity_abs_floor)
        rep.stats[f"velocity_rel_residual:{vel_name}"] = rel
        if rel > cfg.velocity_rel_tol:
            rep.add("error", "velocity", vel_name,
                    f"inconsistent with finite differences of {src_name} at {fps:g} fps (relative RMS residual "
                    f"{rel:.2f} > {cfg.velocity_rel_tol}); wrong fps or stale velocities?")
    rep.passed("velocity")


def _check_floor(rep, arrays, obj_vertices, cfg) -> None:
    if "human/body_pos" in arrays:
        low = np.nan_to_num(arrays["human/body_pos"][..., 2].min(axis=1), nan=0.0)
        rep.stats["human_min_z"] = float(low.min())
        _penetration(rep, "human/body_pos", low, cfg)
        if low.min() > cfg.float_height:
            rep.add("warning", "floor", "human/body_pos",
                    f"the lowest body never comes closer than {low.min():.2f} m to the floor (not floor-aligned?)")
    if obj_vertices is not None and "object/pos" in arrays and "object/quat" in arrays:
        q = R.quat_normalize(np.nan_to_num(arrays["object/quat"].astype(np.float64)))
        world = R.quat_rotate(q[:, None], obj_vertices[None]) + arrays["object/pos"][:, None].astype(np.float64)
        low = np.nan_to_num(world[..., 2].min(axis=1), nan=0.0)
        rep.stats["object_min_z"] = float(low.min())
        _penetration(rep, "object/pos", low, cfg)
    rep.passed("floor")


def _penetration(rep, name, low, cfg) -> None:
    n = int((low < -cfg.floor_tol).sum())
    if low.min() < -cfg.floor_error:
        rep.add("error", "floor", name, f"{n} frame(s) below the floor, deepest {-low.min():.3f} m")
    elif n:
        rep.add("warning", "floor", name, f"{n} frame(s) below the floor by > {cfg.floor_tol} m, deepest "
                                          f"{-low.min():.3f} m")


def _check_feet(rep, arrays, body_names, fps, cfg) -> None:
    if body_names is None or "human/body_pos" not in arrays:
        rep.checks.setdefault("foot_skating", "skipped")
        return
    feet = [i for i, n in enumerate(body_names) if _FOOT_RE.search(n)]
    if not feet:
        rep.checks.setdefault("foot_skating", "skipped")
        return
    p = arrays["human/body_pos"][:, feet].astype(np.float64)  # (T, F, 3)
    z = p[..., 2]
    contact = z < (np.nanmin(z, axis=0) + cfg.foot_contact_height)
    speed = np.linalg.norm(R.linear_velocity(p[..., :2], fps), axis=-1)
    n_contact = int(contact.sum())
    skating = contact & (speed > cfg.foot_skate_speed)
    ratio = float(skating.sum() / max(n_contact, 1))
    rep.stats["foot_skate_ratio"] = ratio
    rep.stats["foot_contact_speed_mean"] = float(np.nanmean(speed[contact])) if n_contact else 0.0
    if ratio > cfg.foot_skate_ratio:
        rep.add("warning", "foot_skating", "human/body_pos",
                f"{ratio:.0%} of foot-contact frames slide faster than {cfg.foot_skate_speed} m/s")
    rep.passed("foot_skating")


def _check_teleports(rep, arrays, fps, cfg) -> None:
    for pos_name, quat_name in (("object/pos", "object/quat"), ("human/root_pos", "human/root_quat")):
        if pos_name in arrays:
            step = np.linalg.norm(np.diff(arrays[pos_name].astype(np.float64), axis=0), axis=-1) * fps
            step = np.nan_to_num(step)
            rep.stats[f"max_speed:{pos_name}"] = float(step.max())
            bad = np.flatnonzero(step > cfg.teleport_speed)
            if bad.size:
                rep.add("error", "teleport", pos_name, f"{bad.size} jump(s) faster than {cfg.teleport_speed} m/s, "
                                                       f"first between frames {bad[0]} and {bad[0] + 1}")
        if quat_name in arrays:
            q = R.quat_normalize(np.nan_to_num(arrays[quat_name].astype(np.float64)) + 1e-12)
            ang = np.asarray(R.quat_angle_between(q[1:], q[:-1])) * fps
            bad = np.flatnonzero(ang > cfg.teleport_ang_speed)
            if bad.size:
                rep.add("error", "teleport", quat_name, f"{bad.size} orientation jump(s) faster than "
                                                        f"{cfg.teleport_ang_speed} rad/s, first at frame {bad[0]}")
    rep.passed("teleport")
