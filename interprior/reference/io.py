"""HDF5 reader and writer of the canonical reference format v1 (``docs/format.md`` is the full specification).

One file holds a corpus::

    /                       attrs format, format_version, fps, up, quat, units, created_by, created_at, compression
    /embodiments/<name>/    attrs kind; body_names (B,) str, parents (B,) int32, [joint_names, dof_names, rest_offsets]
    /objects/<id>/          attrs source, mesh_sha256, centering; vertices (V,3) f32, faces (F,3) i32, [extra...]
    /sequences/<id>/        attrs dataset, source_file, ..., num_frames, fps; human/*, object/*, [contact/*]

Every per-frame dataset is chunked along time (``CHUNK_FRAMES`` frames per chunk) so a window ``[t, t+H)`` reads
only the chunks it touches.  Compression is Blosc-LZ4 + byte shuffle through ``hdf5plugin`` by default (chosen by
``benchmarks/bench_reference.py``; ``compression="none"`` writes files any HDF5 reader opens without plugins).
Writes are atomic: a :class:`ReferenceWriter` writes a temporary sibling and renames it on success.
"""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from interprior import __version__
from interprior.atomic import atomic_path
from interprior.errors import FormatVersionError, InputError
from interprior.reference import schema as S

CHUNK_FRAMES = 64
"""Frames per HDF5 chunk of every per-frame dataset (a 32-frame window touches at most 2 chunks)."""

COMPRESSIONS = ("blosc-lz4", "none", "gzip", "lzf")
DEFAULT_COMPRESSION = "blosc-lz4"
HIDDEN_PREFIX = "__"
"""Names starting with this are internal (in-progress in-place updates); readers and the validator skip them."""

#: dtype of every dataset of a sequence, by ``group/name``.
SEQUENCE_DTYPES: dict[str, np.dtype] = {
    **{f"human/{n}": np.dtype(np.float32) for n in S.HUMAN_FIELDS + S.HUMAN_OPTIONAL},
    **{f"object/{n}": np.dtype(np.float32) for n in S.OBJECT_FIELDS},
    "contact/body": np.dtype(np.int8), "contact/object": np.dtype(np.int8), "contact/ground": np.dtype(np.int8),
    "contact/signed_distance": np.dtype(np.float32), "contact/nearest": np.dtype(np.float32),
}  # fmt: skip
#: Required size of the last axis, by ``group/name`` (fields not listed have free trailing axes).
LAST_DIM: dict[str, int] = {
    "human/root_pos": 3, "human/root_quat": 4, "human/body_pos": 3, "human/body_quat": 4, "human/body_lin_vel": 3,
    "human/body_ang_vel": 3, "human/smpl_pose": 3, "human/smpl_trans": 3, "object/pos": 3, "object/quat": 4,
    "object/lin_vel": 3, "object/ang_vel": 3, "contact/nearest": 3,
}  # fmt: skip
#: Datasets whose second axis is the embodiment's bodies.
PER_BODY = frozenset({"human/body_pos", "human/body_quat", "human/body_lin_vel", "human/body_ang_vel",
                      "contact/body", "contact/signed_distance", "contact/nearest", "contact/ground"})
#: Sequence datasets whose first axis is time (everything except ``human/betas``).
STATIC_FIELDS = frozenset({"human/betas"})
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-+:@ ]*$")


# ------------------------------------------------------------------------------------------------ helpers
def filter_kwargs(compression: str) -> dict:
    """``create_dataset`` keyword arguments of a compression name in :data:`COMPRESSIONS`."""
    if compression == "none":
        return {}
    if compression == "blosc-lz4":
        import hdf5plugin

        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    if compression == "lzf":
        return {"compression": "lzf", "shuffle": True}
    raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")


def chunk_frames(num_frames: int) -> int:
    """Frames per chunk: at most :data:`CHUNK_FRAMES`, balanced so the last chunk is nearly full (e.g. 250
    frames -> 4 chunks of 63, not 4 of 64 with 6 frames of padding)."""
    n = -(-num_frames // CHUNK_FRAMES)
    return -(-num_frames // n)


def check_name(path, kind: str, name: str) -> str:
    """Refuse names that cannot be an HDF5 link name (``/``) or collide with internal names."""
    if not isinstance(name, str) or not _NAME_RE.match(name) or name.startswith(HIDDEN_PREFIX):
        raise InputError(path, kind, f"invalid name {name!r}: letters, digits and _ . - + : @ space; no '/'")
    return name


def write_time_dataset(group: h5py.Group, name: str, data: np.ndarray, compression: str, num_frames: int | None):
    """Create ``group[name]``; arrays whose first axis is time are chunked by :data:`CHUNK_FRAMES` frames."""
    data = np.ascontiguousarray(data)
    kw = filter_kwargs(compression) if data.size else {}
    if data.ndim >= 1 and num_frames is not None and data.shape[0] == num_frames and data.size:
        kw["chunks"] = (chunk_frames(num_frames),) + data.shape[1:]
    elif data.size and kw:
        kw["chunks"] = data.shape
    return group.create_dataset(name, data=data, **kw)


def _attr_value(v):
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_attrs(obj) -> dict:
    """HDF5 attributes as plain Python values (str, int, float, or arrays)."""
    return {k: _attr_value(v) for k, v in obj.attrs.items()}


def _set_attrs(obj, attrs: dict) -> None:
    for k, v in attrs.items():
        if v is None:
            continue
        obj.attrs[k] = v


def _strings(ds) -> list[str]:
    return [s.decode("utf-8") if isinstance(s, bytes) else str(s) for s in ds[()]]


# ------------------------------------------------------------------------------------------------ writer
class ReferenceWriter:
    """Write a reference file atomically::

        with ReferenceWriter("corpus.h5") as w:
            w.add_embodiment(emb); w.add_object(mesh); w.add_sequence(seq)

    The file appears under its name only when the ``with`` block exits without an exception.
    """

    def __init__(self, path: str | Path, fps: float = S.DEFAULT_FPS, compression: str = DEFAULT_COMPRESSION,
                 attrs: dict | None = None):
        self.path = Path(path)
        self.fps = float(fps)
        self.compression = compression
        filter_kwargs(compression)  # fail early on a bad name
        self.attrs = dict(attrs or {})
        self._ctx = None
        self._h5: h5py.File | None = None
        self._bodies: dict[str, int] = {}

    def __enter__(self) -> ReferenceWriter:
        self._ctx = atomic_path(self.path, suffix=".h5.tmp")
        tmp = self._ctx.__enter__()
        self._h5 = h5py.File(tmp, "w")
        write_root_attrs(self._h5, self.fps, self.compression, self.attrs)
        for g in ("embodiments", "objects", "sequences"):
            self._h5.create_group(g)
        return self

    def __exit__(self, exc_type, exc, tb):
        assert self._h5 is not None and self._ctx is not None
        self._h5.close()
        self._h5 = None
        return self._ctx.__exit__(exc_type, exc, tb)

    @property
    def h5(self) -> h5py.File:
        if self._h5 is None:
            raise RuntimeError("ReferenceWriter must be used as a context manager")
        return self._h5

    def add_embodiment(self, emb: S.Embodiment) -> None:
        """Write ``/embodiments/<name>`` (replacing nothing: a second one of the same name is an error)."""
        name = check_name(self.path, "embodiments", emb.name)
        if name in self.h5["embodiments"]:
            raise InputError(self.path, f"embodiments/{name}", "embodiment added twice")
        write_embodiment(self.h5["embodiments"].create_group(name), emb, self.path)
        self._bodies[name] = emb.num_bodies

    def add_object(self, mesh: S.ObjectMesh) -> None:
        """Write ``/objects/<object_id>`` with its mesh and any ``extra`` arrays."""
        name = check_name(self.path, "objects", mesh.object_id)
        if name in self.h5["objects"]:
            raise InputError(self.path, f"objects/{name}", "object added twice")
        write_object(self.h5["objects"].create_group(name), mesh, self.compression)

    def add_sequence(self, seq: S.Sequence) -> None:
        """Write ``/sequences/<sequence_id>``; shapes are checked against ``num_frames`` and the embodiment."""
        name = check_name(self.path, "sequences", seq.sequence_id)
        if name in self.h5["sequences"]:
            raise InputError(self.path, f"sequences/{name}", "sequence added twice")
        arrays = sequence_arrays(seq)
        check_sequence_arrays(self.path, seq, arrays, self._bodies.get(seq.meta.embodiment))
        g = self.h5["sequences"].create_group(name)
        _set_attrs(g, sequence_attrs(seq))
        T = seq.num_frames
        for key, arr in arrays.items():
            grp, ds = key.split("/")
            sub = g.require_group(grp)
            write_time_dataset(sub, ds, arr.astype(SEQUENCE_DTYPES.get(key, arr.dtype), copy=False),
                               self.compression, None if key in STATIC_FIELDS else T)
        if seq.contact is not None and seq.contact.attrs:
            _set_attrs(g["contact"], seq.contact.attrs)


def write_root_attrs(h5: h5py.File, fps: float, compression: str, extra: dict | None = None) -> None:
    h5.attrs["format"] = S.FORMAT_NAME
    h5.attrs["format_version"] = S.FORMAT_VERSION
    h5.attrs["fps"] = float(fps)
    h5.attrs["up"] = "z"
    h5.attrs["quat"] = "wxyz"
    h5.attrs["units"] = "m"
    h5.attrs["created_by"] = f"interprior {__version__}"
    h5.attrs["created_at"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    h5.attrs["compression"] = compression
    _set_attrs(h5, extra or {})


def write_embodiment(g: h5py.Group, emb: S.Embodiment, path=None) -> None:
    B = emb.num_bodies
    parents = np.asarray(emb.parents, dtype=np.int32)
    if parents.shape != (B,):
        raise InputError(path, f"embodiments/{emb.name}/parents", f"expected shape ({B},), got {parents.shape}")
    g.attrs["kind"] = emb.kind
    _set_attrs(g, emb.attrs)
    g.create_dataset("body_names", data=list(emb.body_names), dtype=h5py.string_dtype())
    g.create_dataset("parents", data=parents)
    for key in ("joint_names", "dof_names"):
        names = getattr(emb, key)
        if names is not None:
            g.create_dataset(key, data=list(names), dtype=h5py.string_dtype())
    if emb.rest_offsets is not None:
        off = np.asarray(emb.rest_offsets, dtype=np.float32)
        if off.shape != (B, 3):
            raise InputError(path, f"embodiments/{emb.name}/rest_offsets", f"expected ({B}, 3), got {off.shape}")
        g.create_dataset("rest_offsets", data=off)


def write_object(g: h5py.Group, mesh: S.ObjectMesh, compression: str) -> None:
    g.attrs["source"] = mesh.source
    g.attrs["mesh_sha256"] = mesh.mesh_sha256
    g.attrs["centering"] = mesh.centering
    for k, v in mesh.attrs.items():  # "sub/key" attributes go onto subgroup "sub"
        where, _, key = k.rpartition("/")
        _set_attrs(g.require_group(where) if where else g, {key: v})
    write_time_dataset(g, "vertices", np.asarray(mesh.vertices, dtype=np.float32), compression, None)
    write_time_dataset(g, "faces", np.asarray(mesh.faces, dtype=np.int32), compression, None)
    for rel, arr in mesh.extra.items():
        where, _, key = rel.rpartition("/")
        write_time_dataset(g.require_group(where) if where else g, key, np.asarray(arr), compression, None)


def sequence_attrs(seq: S.Sequence) -> dict:
    m = seq.meta
    attrs = {k: getattr(m, k) for k in ("dataset", "source_file", "source_sha256", "subject", "gender",
                                        "object_id", "embodiment")}
    attrs["num_frames"] = np.int64(seq.num_frames)
    attrs["fps"] = float(m.fps)
    for k in S.SEQUENCE_OPTIONAL_ATTRS:
        if getattr(m, k) is not None:
            attrs[k] = getattr(m, k)
    attrs.update(m.extra)
    return attrs


def sequence_arrays(seq: S.Sequence) -> dict[str, np.ndarray]:
    """All arrays of a sequence keyed ``group/name`` (absent optional fields are left out)."""
    out = {f"human/{k}": v for k, v in S.dataclass_arrays(seq.human).items()}
    out.update({f"object/{k}": v for k, v in S.dataclass_arrays(seq.object).items()})
    if seq.contact is not None:
        out.update({f"contact/{k}": v for k, v in S.dataclass_arrays(seq.contact).items()})
    return out


def check_sequence_arrays(path, seq: S.Sequence, arrays: dict[str, np.ndarray], num_bodies: int | None) -> None:
    """Shape checks cheap enough for every write; the validator does the rest (finite, unit, physics)."""
    T = seq.num_frames
    if T < 1:
        raise InputError(path, f"sequences/{seq.sequence_id}/human/root_pos", "a sequence needs >= 1 frame")
    B = num_bodies if num_bodies is not None else seq.human.body_pos.shape[1]
    for key, arr in arrays.items():
        field = f"sequences/{seq.sequence_id}/{key}"
        if key in STATIC_FIELDS:
            continue
        if arr.ndim == 0 or arr.shape[0] != T:
            raise InputError(path, field, f"first axis must be num_frames={T}, got shape {arr.shape}")
        if key in PER_BODY and (arr.ndim < 2 or arr.shape[1] != B):
            raise InputError(path, field, f"second axis must be the embodiment's {B} bodies, got {arr.shape}")
        want = LAST_DIM.get(key)
        if want is not None and arr.shape[-1] != want:
            raise InputError(path, field, f"last axis must be {want}, got shape {arr.shape}")


def write_corpus(path: str | Path, corpus: S.Corpus, compression: str = DEFAULT_COMPRESSION) -> Path:
    """Write a whole in-memory :class:`~interprior.reference.schema.Corpus` atomically; returns the path."""
    fps = float(corpus.attrs.get("fps", S.DEFAULT_FPS))
    extra = {k: v for k, v in corpus.attrs.items() if k not in _ROOT_OWN}
    with ReferenceWriter(path, fps=fps, compression=compression, attrs=extra) as w:
        for emb in corpus.embodiments.values():
            w.add_embodiment(emb)
        for mesh in corpus.objects.values():
            w.add_object(mesh)
        for seq in corpus.sequences.values():
            w.add_sequence(seq)
    return Path(path)


_ROOT_OWN = {"format", "format_version", "fps", "up", "quat", "units", "created_by", "created_at", "compression"}


# ------------------------------------------------------------------------------------------------ reader
def open_h5_checked(path: str | Path, mode: str = "r") -> h5py.File:
    """Open a reference file, refusing non-reference files and newer format versions with a clear message."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, "file not found")
    try:
        import hdf5plugin  # noqa: F401  (registers the Blosc filter)
    except ImportError:  # pragma: no cover - hdf5plugin is a core dependency
        pass
    try:
        h5 = h5py.File(path, mode)
    except OSError as exc:
        raise InputError(path, None, f"not a readable HDF5 file (truncated or corrupt?): {exc}") from exc
    fmt = _attr_value(h5.attrs.get("format", ""))
    if fmt != S.FORMAT_NAME:
        h5.close()
        raise InputError(path, "format", f"not an interprior reference file (format attribute {fmt!r})")
    version = int(_attr_value(h5.attrs.get("format_version", -1)))
    if version > S.FORMAT_VERSION:
        h5.close()
        raise FormatVersionError(path, "format_version",
                                 f"file is format version {version}, this interprior {__version__} reads up to "
                                 f"version {S.FORMAT_VERSION}: upgrade interprior (pip install -U interprior)")
    if version < 1:
        h5.close()
        raise InputError(path, "format_version", f"invalid format version {version}")
    return h5


class ReferenceFile:
    """Read access to one reference file: metadata, whole sequences and windows ``[start, start+length)``.

    Only the datasets (and, for windows, the chunks) asked for are read.  Use as a context manager or call
    :meth:`close`.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.h5 = open_h5_checked(self.path)
        self._seqs = self.h5["sequences"] if "sequences" in self.h5 else {}
        self._handles: dict[str, tuple] = {}
        self._embodiments: dict[str, S.Embodiment] | None = None
        self._objects: dict[str, S.ObjectMesh] | None = None

    def __enter__(self) -> ReferenceFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._handles.clear()
        self.h5.close()

    @property
    def attrs(self) -> dict:
        return read_attrs(self.h5)

    @property
    def fps(self) -> float:
        return float(self.h5.attrs.get("fps", S.DEFAULT_FPS))

    @property
    def sequence_ids(self) -> list[str]:
        return [k for k in self._seqs.keys() if not k.startswith(HIDDEN_PREFIX)]

    def __len__(self) -> int:
        return len(self.sequence_ids)

    def __contains__(self, seq_id: str) -> bool:
        return seq_id in self._seqs

    @property
    def embodiments(self) -> dict[str, S.Embodiment]:
        if self._embodiments is None:
            g = self.h5.get("embodiments", {})
            self._embodiments = {k: read_embodiment(g[k], k) for k in g.keys()}
        return self._embodiments

    @property
    def objects(self) -> dict[str, S.ObjectMesh]:
        if self._objects is None:
            g = self.h5.get("objects", {})
            self._objects = {k: read_object(g[k], k) for k in g.keys()}
        return self._objects

    def object(self, object_id: str) -> S.ObjectMesh | None:
        """One object's mesh (and extras), or None when the file has no such object."""
        if self._objects is not None:
            return self._objects.get(object_id)
        g = self.h5.get("objects", {})
        return read_object(g[object_id], object_id) if object_id in g else None

    def _group(self, seq_id: str) -> h5py.Group:
        if seq_id not in self._seqs or seq_id.startswith(HIDDEN_PREFIX):
            raise InputError(self.path, f"sequences/{seq_id}", "no such sequence")
        return self._seqs[seq_id]

    def meta(self, seq_id: str) -> S.SequenceMeta:
        """Provenance attributes of one sequence (no arrays are read)."""
        return meta_from_attrs(read_attrs(self._group(seq_id)))

    def num_frames(self, seq_id: str) -> int:
        return int(self._group(seq_id).attrs["num_frames"])

    def _datasets(self, seq_id: str) -> tuple:
        """Cached per-sequence handles: (meta, num_frames, [(key, low-level dataset id, shape, dtype, timed)],
        contact attrs).  Low-level ``h5py.h5d`` ids skip the high-level wrappers' per-call overhead."""
        h = self._handles.get(seq_id)
        if h is None:
            g = self._group(seq_id)
            meta = self.meta(seq_id)
            dsets = []
            for grp in ("human", "object", "contact"):
                if grp in g:
                    for name, ds in g[grp].items():
                        if isinstance(ds, h5py.Dataset) and not name.startswith(HIDDEN_PREFIX):
                            key = f"{grp}/{name}"
                            dsets.append((key, ds.id, ds.shape, ds.dtype, key not in STATIC_FIELDS and ds.ndim > 0))
            contact_attrs = read_attrs(g["contact"]) if "contact" in g else {}
            h = (meta, int(g.attrs["num_frames"]), dsets, contact_attrs)
            self._handles[seq_id] = h
        return h

    def read_arrays(self, seq_id: str, start: int = 0, length: int | None = None) -> dict[str, np.ndarray]:
        """The raw arrays of a sequence (or of frames ``[start, start+length)``) keyed ``group/name``."""
        meta, T, dsets, _ = self._datasets(seq_id)
        stop = T if length is None else start + int(length)
        if start < 0 or stop > T or stop <= start:
            raise InputError(self.path, f"sequences/{seq_id}",
                             f"window [{start}, {stop}) is outside the sequence's {T} frames")
        out = {}
        for key, dsid, shape, dtype, timed in dsets:
            if not timed or (start == 0 and stop == shape[0]):
                arr = np.empty(shape, dtype=dtype)
                if arr.size:
                    dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, arr)
            else:
                arr = np.empty((stop - start,) + shape[1:], dtype=dtype)
                fspace = dsid.get_space()
                fspace.select_hyperslab((start,) + (0,) * (len(shape) - 1), arr.shape)
                dsid.read(h5py.h5s.create_simple(arr.shape), fspace, arr)
            out[key] = arr
        return out

    def read_window(self, seq_id: str, start: int, length: int | None) -> S.Sequence:
        """Frames ``[start, start+length)`` of ``seq_id`` (all fields) without reading the other chunks."""
        meta, _, _, contact_attrs = self._datasets(seq_id)
        arrays = self.read_arrays(seq_id, start, length)
        return sequence_from_arrays(seq_id, meta, arrays, contact_attrs)

    def read_sequence(self, seq_id: str) -> S.Sequence:
        """The whole sequence ``seq_id`` as a :class:`~interprior.reference.schema.Sequence`."""
        return self.read_window(seq_id, 0, None)

    def iter_sequences(self, ids: Iterable[str] | None = None):
        for sid in ids if ids is not None else self.sequence_ids:
            yield self.read_sequence(sid)


def open_reference(path: str | Path) -> ReferenceFile:
    """Open a reference file for reading (checks the format name and version)."""
    return ReferenceFile(path)


def meta_from_attrs(a: dict) -> S.SequenceMeta:
    known = {k: a[k] for k in ("dataset", "source_file", "source_sha256", "subject", "gender", "object_id",
                               "embodiment") if k in a}
    opt = {k: a[k] for k in S.SEQUENCE_OPTIONAL_ATTRS if k in a}
    skip = set(known) | set(opt) | {"num_frames", "fps"}
    return S.SequenceMeta(**{"dataset": "", **known}, fps=float(a.get("fps", S.DEFAULT_FPS)), **opt,
                          extra={k: v for k, v in a.items() if k not in skip})


def sequence_from_arrays(seq_id: str, meta: S.SequenceMeta, arrays: dict[str, np.ndarray],
                         contact_attrs: dict | None = None) -> S.Sequence:
    def group(prefix: str) -> dict:
        return {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith(prefix + "/")}

    human = S.HumanTrack(**{k: v for k, v in group("human").items() if k in S.HUMAN_FIELDS + S.HUMAN_OPTIONAL})
    obj = S.ObjectTrack(**{k: v for k, v in group("object").items() if k in S.OBJECT_FIELDS})
    c = group("contact")
    contact = None
    if "body" in c and "object" in c:
        contact = S.ContactTrack(**{k: v for k, v in c.items() if k in S.CONTACT_FIELDS},
                                 attrs=dict(contact_attrs or {}))
    return S.Sequence(seq_id, meta, human, obj, contact)


def read_embodiment(g: h5py.Group, name: str) -> S.Embodiment:
    a = read_attrs(g)
    return S.Embodiment(
        name=name, kind=str(a.pop("kind", "")), body_names=_strings(g["body_names"]),
        parents=g["parents"][()].astype(np.int32),
        joint_names=_strings(g["joint_names"]) if "joint_names" in g else None,
        dof_names=_strings(g["dof_names"]) if "dof_names" in g else None,
        rest_offsets=g["rest_offsets"][()] if "rest_offsets" in g else None, attrs=a,
    )  # fmt: skip


def read_object(g: h5py.Group, name: str) -> S.ObjectMesh:
    a = read_attrs(g)
    extra: dict[str, np.ndarray] = {}
    sub_attrs: dict = {}

    def visit(rel, obj):
        if isinstance(obj, h5py.Dataset) and rel not in ("vertices", "faces"):
            extra[rel] = obj[()]
        elif isinstance(obj, h5py.Group):
            sub_attrs.update({f"{rel}/{k}": v for k, v in read_attrs(obj).items()})

    g.visititems(visit)
    return S.ObjectMesh(
        object_id=name, vertices=g["vertices"][()], faces=g["faces"][()], source=str(a.pop("source", "")),
        centering=str(a.pop("centering", "")), mesh_sha256=str(a.pop("mesh_sha256", "")), extra=extra,
        attrs={**a, **sub_attrs},
    )  # fmt: skip


def load_corpus(path: str | Path) -> S.Corpus:
    """Read a whole reference file into memory (small corpora; see ``InMemoryCorpus`` for training)."""
    with open_reference(path) as ref:
        seqs = {sid: ref.read_sequence(sid) for sid in ref.sequence_ids}
        attrs = ref.attrs
        return S.Corpus(embodiments=dict(ref.embodiments), objects=dict(ref.objects), sequences=seqs, attrs=attrs)


from interprior.reference.edit import merge_references, update_sequence_group, update_sequences  # noqa: E402

__all__ = [
    "CHUNK_FRAMES", "COMPRESSIONS", "DEFAULT_COMPRESSION", "ReferenceWriter", "ReferenceFile", "open_reference",
    "write_corpus", "load_corpus", "merge_references", "update_sequence_group", "update_sequences",
]  # fmt: skip
