"""What every converter shares: the registry, the task type, input validation and object canonicalisation.

A converter is two pure functions registered with one line (``register(Converter(...))``):

* ``discover(src, options) -> list[SourceItem]`` lists the units of work of a source tree (one sequence, or one
  file that holds one sequence); it reads as little as possible.
* ``convert(item, options) -> Converted`` turns one unit into canonical :class:`~interprior.reference.schema.Sequence`
  objects (30 Hz, z-up, floor at z = 0, wxyz) plus the canonical :class:`ObjectMesh` es they reference.

Writing, resuming and parallelism live in :mod:`interprior.jobs`. Every bad input raises
:class:`~interprior.errors.InputError` naming the file and the field; nothing here writes files.

Conventions: positions in metres, rotations as wxyz quaternions or 3x3 matrices acting on column vectors,
``G`` (3, 3) and ``d`` (3,) describe the world change ``x' = G x + d`` from a source frame to the common frame.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import hashlib
import json
import zipfile
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import ObjectMesh, Sequence

#: Name of the one human embodiment every converter lands on (the 52 bodies of the simulated SMPL-X humanoid).
EMBODIMENT = "smplx_humanoid"
#: Height of the ankle/toe joints above the sole when standing, used by the joint-based floor rule (m).
#: [inferred: the lowest body joint in the InterMimic fixtures sits 0-4.8 cm above the floor, formats.md §7.4]
FOOT_JOINT_SOLE_OFFSET_M = 0.02

#: Axis changes to z-up (formats.md §7.1), each a rotation matrix G with x' = G x.
RX_MINUS_90 = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # (x, y, z) -> (x, z, -y): y-down -> z-up
RX_PLUS_90 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) -> (x, -z, y): y-up -> z-up


# ------------------------------------------------------------------------------------------------ registry
@dataclass(frozen=True)
class ConvertOptions:
    """User options shared by all converters (the resolved copy is saved beside every output)."""

    body_models_dir: str | None = None  # licensed SMPL-family model files; None -> mean-shape skeleton
    canonicalize_heading: bool = False  # rotate about z so frame 0 faces +x and move frame-0 pelvis xy to 0
    split: str = "all"  # "train" | "test" | "all"
    objects_dir: str | None = None  # where object meshes live when not found next to the source
    finger_defect: str = "repair"  # InterMimic OMOMO/ files: "repair" | "refuse"

    def __post_init__(self) -> None:
        if self.split not in ("train", "test", "all"):
            raise InputError(None, "split", f"must be train, test or all, got {self.split!r}")
        if self.finger_defect not in ("repair", "refuse"):
            raise InputError(None, "finger_defect", f"must be repair or refuse, got {self.finger_defect!r}")


@dataclass(frozen=True)
class SourceItem:
    """One unit of work: ``key`` is stable across runs (it names the shard), ``path`` the file errors name."""

    key: str
    path: str
    frames_hint: int = 0
    info: Mapping = field(default_factory=dict)  # small picklable extras (split, object folder, ...)


@dataclass
class Converted:
    """What one unit of work produced."""

    sequences: list[Sequence]
    objects: dict[str, ObjectMesh]
    notes: list[str] = field(default_factory=list)  # repairs and dropped rows, for the summary


@dataclass(frozen=True)
class Converter:
    name: str
    discover: Callable[[Path, ConvertOptions], list[SourceItem]]
    convert: Callable[[SourceItem, ConvertOptions], Converted]
    help: str = ""


REGISTRY: dict[str, Converter] = {}


def register(converter: Converter) -> Converter:
    """Make ``converter`` available to ``interprior convert <name>`` (one line per dataset module)."""
    REGISTRY[converter.name] = converter
    return converter


def get_converter(name: str) -> Converter:
    import importlib

    if name not in REGISTRY:
        try:
            importlib.import_module(f"interprior.datasets.{name}")
        except ModuleNotFoundError:
            pass
    if name not in REGISTRY:
        raise InputError(None, "dataset", f"unknown dataset {name!r}; known: {sorted(REGISTRY)}")
    return REGISTRY[name]


# ------------------------------------------------------------------------------------------- file reading
@functools.lru_cache(maxsize=256)
def _sha256_cached(path: str, mtime_ns: int, size: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (cached per path, mtime and size)."""
    st = Path(path).stat()
    return _sha256_cached(str(path), st.st_mtime_ns, st.st_size)


def combine_sha256(digests: list[str]) -> str:
    """The provenance hash of several files from their SHA-256 hex digests (in order): the digest itself for one
    file, else the SHA-256 of the concatenated digests."""
    return digests[0] if len(digests) == 1 else hashlib.sha256("".join(digests).encode()).hexdigest()


def sha256_files(paths: list[str | Path]) -> str:
    """One hash over several source files (in the given order): :func:`combine_sha256` of their digests."""
    return combine_sha256([sha256_file(p) for p in paths])


def load_npz(path: str | Path, keys: Collection[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` (all, or those of ``keys`` that it holds; no pickles allowed); a truncated or
    corrupt archive is an InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files if keys is None or k in keys}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(path, None, "array stored as a pickled object (refused; plain arrays only)") from exc
        raise InputError(path, None, f"corrupt npz: {exc}") from exc
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise InputError(path, None, f"truncated or corrupt npz: {exc}") from exc


def load_json(path: str | Path) -> object:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, None, f"truncated or corrupt JSON: {exc}") from exc


def max_det_error(rot: np.ndarray) -> float:
    """``max |det(R) - 1|`` over rotation matrices ``rot`` (..., 3, 3), by the closed-form 3 x 3 determinant in
    float64 (the validity check of source rotations; ``np.linalg.det``'s LU per matrix cost ~0.8 ms per 6000 and
    differs from this only by rounding, ~1e-16)."""
    m = np.asarray(rot, dtype=np.float64)
    if m.size == 0:
        return 0.0
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, i = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return float(np.max(np.abs(det - 1.0)))


def require(container: Mapping, key: str, path: str | Path, where: str = "") -> object:
    """``container[key]`` or an InputError naming the missing field."""
    if not isinstance(container, Mapping) or key not in container:
        raise InputError(path, f"{where}{key}", "missing key")
    return container[key]


def as_array(
    value: object,
    path: str | Path,
    fld: str,
    shape: tuple[int | None, ...],
    *,
    kind: str = "float",
    finite: bool = True,
    keep_float: bool = False,
) -> np.ndarray:
    """Validate ``value`` as an array of ``shape`` (None = any size) and ``kind`` ("float" accepts float32/64
    and integers; "int"; "str"), returning float64 for floats (``keep_float``: float32/float64 input as it is, for
    callers that convert only the rows they use). Wrong shape, dtype, NaN or Inf -> InputError."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is bad input
        raise InputError(path, fld, f"not an array: {exc}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)):
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        raise InputError(path, fld, f"expected shape {want}, got {tuple(arr.shape)}")
    if kind == "float":
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise InputError(path, fld, f"expected a float array, got dtype {arr.dtype}")
        if not (keep_float and arr.dtype in (np.float32, np.float64)):
            arr = arr.astype(np.float64, copy=False)  # no copy of float64 input (nothing here writes into it)
        if finite and not np.isfinite(np.add.reduce(arr, axis=None)) and not np.isfinite(arr).all():  # sum first:
            # NaN/Inf anywhere make the sum non-finite; a finite sum proves all finite (one pass, no bool array)
            bad = int((~np.isfinite(arr)).sum())
            raise InputError(path, fld, f"{bad} NaN/Inf values")
    elif kind == "int" and not np.issubdtype(arr.dtype, np.integer):
        raise InputError(path, fld, f"expected an integer array, got dtype {arr.dtype}")
    elif kind == "str" and arr.dtype.kind not in "US":
        raise InputError(path, fld, f"expected a string, got dtype {arr.dtype}")
    return arr


def as_str(value: object, path: str | Path, fld: str) -> str:
    """A string field stored as str, bytes or a 0-d/1-element numpy string array."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, str):
        return value
    arr = np.asarray(value)
    if arr.dtype.kind in "US" and arr.size == 1:
        out = arr.reshape(()).item()
        return out.decode("utf-8") if isinstance(out, bytes) else str(out)
    raise InputError(path, fld, f"expected a string, got {type(value).__name__} {getattr(arr, 'dtype', '')}")


def check_gender(gender: str, path: str | Path, fld: str = "gender") -> str:
    g = gender.strip().lower()
    if g not in ("male", "female", "neutral"):
        raise InputError(path, fld, f"gender must be male, female or neutral, got {gender!r}")
    return g


# ------------------------------------------------------------------------------------------------ meshes
@functools.lru_cache(maxsize=32)
def _load_mesh_cached(path: str, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types on corrupt files
        raise InputError(path, None, f"cannot read mesh: {exc}") from exc
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if v.ndim != 2 or v.shape[0] < 4 or v.shape[1] != 3:
        raise InputError(path, "vertices", f"mesh has {v.shape[0] if v.ndim == 2 else 0} vertices (need >= 4)")
    if not np.isfinite(v).all():
        raise InputError(path, "vertices", "NaN/Inf vertex coordinates")
    if f.ndim != 2 or f.shape[0] == 0 or f.shape[1] != 3:
        raise InputError(path, "faces", f"expected triangle faces (F, 3), got {tuple(f.shape)}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(path, "faces", "face index out of range")
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def load_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 in the file's units and triangle faces (F, 3); missing/corrupt -> InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "object mesh not found")
    return _load_mesh_cached(str(path), path.stat().st_mtime_ns)


def canonical_object(
    object_id: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    source: str | Path,
    *,
    G: np.ndarray | None = None,
    scale: float = 1.0,
    center: np.ndarray | None = None,
) -> tuple[ObjectMesh, np.ndarray]:
    """The canonical mesh of an object: ``V' = G · (scale · V - c)``, metric, z-up, centred at its vertex centroid.

    ``vertices`` (V, 3) are in the source mesh frame and units; ``G`` (3, 3) is the source's axis change to z-up
    (so the mesh frame's up axis follows the world's); ``c`` is the centroid of ``scale · V`` unless ``center``
    (in source mesh units, before scaling) names another reference point, e.g. BEHAVE's simplified template.
    Returns the :class:`ObjectMesh` and ``c`` (3,) (scaled source frame). A source pose ``(R, t)`` of the raw mesh
    (``x = R · scale·V + t``) becomes ``(G R Gᵀ, G (R c + t) + d)`` — see :func:`object_pose_to_canonical`.
    """
    G = np.eye(3) if G is None else np.asarray(G, dtype=np.float64)
    key = (object_id, str(source), id(vertices), id(faces), np.shape(vertices), G.tobytes(), float(scale),
           None if center is None else np.asarray(center, dtype=np.float64).tobytes())
    hit = _CANON_CACHE.get(key)
    if hit is not None and hit[2] is vertices and hit[3] is faces:  # many sequences share one mesh
        _CANON_CACHE.move_to_end(key)
        mesh, c = hit[0], hit[1]
        return dataclasses.replace(mesh, attrs=dict(mesh.attrs), extra=dict(mesh.extra)), c.copy()
    mesh, c = _canonical_object(object_id, vertices, faces, source, G, scale, center)
    _CANON_CACHE[key] = (mesh, c, vertices, faces)  # the arrays are held so their ids stay theirs
    while len(_CANON_CACHE) > 16:
        _CANON_CACHE.popitem(last=False)
    return dataclasses.replace(mesh, attrs=dict(mesh.attrs), extra=dict(mesh.extra)), c.copy()


_CANON_CACHE: collections.OrderedDict = collections.OrderedDict()


def _canonical_object(object_id, vertices, faces, source, G, scale, center) -> tuple[ObjectMesh, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64) * float(scale)
    c = v.mean(axis=0) if center is None else np.asarray(center, dtype=np.float64) * float(scale)
    canon = (v - c) @ G.T
    if center is not None:  # re-centre exactly on the canonical vertices' own centroid
        shift = canon.mean(axis=0)
        canon = canon - shift
        c = c + G.T @ shift
    canon32 = canon.astype(np.float32)
    faces32 = np.asarray(faces, dtype=np.int32)
    digest = hashlib.sha256(canon32.tobytes() + faces32.tobytes()).hexdigest()
    mesh = ObjectMesh(
        object_id=object_id,
        vertices=canon32,
        faces=faces32,
        source=str(source),
        centering="vertex_centroid",
        mesh_sha256=digest,
        attrs={"scale_applied": float(scale), "up_axis": "z (source axis change applied)"},
    )
    return mesh, c


def object_pose_to_canonical(
    rot: np.ndarray, trans: np.ndarray, c: np.ndarray, G: np.ndarray | None = None, d: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the canonical mesh from a source pose of the raw mesh.

    ``rot`` (T, 3, 3), ``trans`` (T, 3) m: the source world vertex is ``x = rot · v_raw + trans`` where ``v_raw`` is
    the (scaled) raw mesh vertex; ``c`` (3,) the centroid returned by :func:`canonical_object`. Returns world
    position (T, 3) m of the canonical origin and orientation (T, 4) wxyz in the common frame ``x' = G x + d``.
    """
    G = np.eye(3) if G is None else np.asarray(G, dtype=np.float64)
    d = np.zeros(3) if d is None else np.asarray(d, dtype=np.float64)
    pos = np.einsum("tij,j->ti", rot, c) + trans
    pos = pos @ G.T + d
    rot_c = G @ rot @ G.T
    return pos, R.matrix_to_quat(rot_c)


def posed_vertices(mesh: ObjectMesh, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World vertices (T, V, 3) m of a canonical mesh at poses ``pos`` (T, 3), ``quat`` (T, 4) wxyz."""
    m = R.quat_to_matrix(np.asarray(quat, dtype=np.float64))
    return np.einsum("tij,vj->tvi", m, mesh.vertices.astype(np.float64)) + np.asarray(pos)[:, None, :]


def object_min_z(mesh: ObjectMesh, pos: np.ndarray, quat: np.ndarray, max_vertices: int = 2048) -> np.ndarray:
    """Per-frame lowest world z (T,) m of a posed mesh (on an evenly strided vertex subset for speed)."""
    v = mesh.vertices
    if v.shape[0] > max_vertices:
        v = v[:: int(np.ceil(v.shape[0] / max_vertices))]
    m = R.quat_to_matrix(np.asarray(quat, dtype=np.float64))
    z = np.einsum("tj,vj->tv", m[:, 2, :], v.astype(np.float64)) + np.asarray(pos)[:, 2:3]
    return z.min(axis=1)


# -------------------------------------------------------------------------------------------------- floor
def joint_floor_height(foot_z: np.ndarray, object_min: np.ndarray | None = None) -> tuple[float, str]:
    """Floor height (m) from per-frame foot-joint heights ``foot_z`` (T, K) and optional object lowest z (T,).

    Rule (recorded as ``floor_rule``): the 5th percentile over frames of the lowest foot joint, minus
    :data:`FOOT_JOINT_SOLE_OFFSET_M`; lowered further if the object ever goes below it (objects rest on the floor).
    """
    lowest = np.min(foot_z, axis=1)
    floor = float(np.percentile(lowest, 5.0)) - FOOT_JOINT_SOLE_OFFSET_M
    rule = f"foot_joints_p5_minus_{FOOT_JOINT_SOLE_OFFSET_M:.3f}m"
    if object_min is not None and object_min.size:
        obj_floor = float(np.min(object_min))
        if obj_floor < floor:
            floor, rule = obj_floor, rule + "+object_min"
    return floor, rule


# --------------------------------------------------------------------------------------------- resampling
def resample_indices(times: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For source sample times (T,) s (increasing), the target times on a ``fps`` grid over the same span and, per
    target time, the left source index and interpolation weight in [0, 1]."""
    times = np.asarray(times, dtype=np.float64)
    n = int(np.floor((times[-1] - times[0]) * fps + 1e-6)) + 1
    target = times[0] + np.arange(n) / fps
    left = np.clip(np.searchsorted(times, target, side="right") - 1, 0, len(times) - 1)
    right = np.minimum(left + 1, len(times) - 1)
    span = np.where(right > left, times[right] - times[left], 1.0)
    w = np.clip((target - times[left]) / span, 0.0, 1.0)
    w = np.where(right > left, w, 0.0)
    return target, left, w


def lerp_at(x: np.ndarray, left: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``x`` (T, ...) at left indices and weights from :func:`resample_indices`."""
    right = np.minimum(left + 1, x.shape[0] - 1)
    ww = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return x[left] * (1.0 - ww) + x[right] * ww


def slerp_at(q: np.ndarray, left: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Slerp of wxyz quaternions ``q`` (T, ..., 4) at left indices and weights from :func:`resample_indices`."""
    right = np.minimum(left + 1, q.shape[0] - 1)
    ww = np.broadcast_to(w.reshape((-1,) + (1,) * (q.ndim - 2)), q[left].shape[:-1])
    return R.slerp(q[left], q[right], ww)


def object_id(dataset: str, name: str) -> str:
    """The corpus-wide id of a source object: ``<dataset>:<name>`` (meshes of one physical object differ between
    sources — raw OMOMO scan vs InterAct's processed mesh — so ids never collide when corpora are merged)."""
    return f"{dataset}:{name}"
