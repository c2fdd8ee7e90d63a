"""HDF5 reader and writer of the canonical reference format v1 (``docs/format.md`` is the full specification).

One file holds a corpus::

    /                       attrs format, format_version, fps, up, quat, units, created_by, created_at, compression
    /embodiments/<name>/    attrs kind; body_names (B,) str, parents (B,) int32, [joint_names, dof_names, rest_offsets]
    /objects/<id>/          attrs source, mesh_sha256, centering; vertices (V,3) f32, faces (F,3) i32, [extra...]
    /sequences/<id>/        attrs dataset, source_file, ..., num_frames, fps; human/*, object/*, [contact/*]

    /index/                 optional consolidated index: attributes and dataset offsets of every sequence

Uncompressed (the default, chosen by ``benchmarks/bench_reference.py``: fastest, and any HDF5 reader opens the
files without plugins), every dataset is contiguous, so a window ``[t, t+H)`` is one byte range; with a filter
(``compression="blosc-lz4"`` through hdf5plugin trades speed for size) per-frame datasets are chunked along time
(``CHUNK_FRAMES`` frames per chunk) so a window reads only the chunks it touches.  The writer ends with
``/index`` (``docs/format.md``, "Consolidated index"), which lets readers skip opening every HDF5 object.
Writes are atomic: a :class:`ReferenceWriter` writes a temporary sibling and renames it on success.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import h5py
import numpy as np

from interprior import __version__
from interprior.atomic import atomic_path
from interprior.errors import InputError
from interprior.reference import schema as S
from interprior.reference.index import (  # noqa: F401
    INDEX_VIA_HDF5,
    ConsolidatedIndex,
    attrs_json,
    consolidate,
    dataset_entry,
    read_into,
    write_index,
)
from interprior.reference.layout import (  # noqa: F401  (re-exported: the public io namespace)
    CHUNK_FRAMES,
    COMPRESSIONS,
    CREATE_KWARGS,
    DEFAULT_COMPRESSION,
    HIDDEN_PREFIX,
    LAST_DIM,
    PER_BODY,
    RAW_KINDS,
    SEQUENCE_DTYPES,
    SMALL_FILE_SEQUENCES,
    STATIC_FIELDS,
    _set_attrs,
    check_name,
    chunk_frames,
    create_contiguous,
    create_group,
    filter_kwargs,
    read_attrs,
    set_new_attrs,
    write_time_dataset,
)
from interprior.reference.reader import (  # noqa: F401
    ReferenceFile,
    drop_index,
    load_corpus,
    meta_from_attrs,
    open_h5_checked,
    open_reference,
    read_embodiment,
    read_object,
    sequence_from_arrays,
)


# ------------------------------------------------------------------------------------------------ writer
class ReferenceWriter:
    """Write a reference file atomically::

        with ReferenceWriter("corpus.h5") as w:
            w.add_embodiment(emb); w.add_object(mesh); w.add_sequence(seq)

    The file appears under its name only when the ``with`` block exits without an exception.
    """

    def __init__(self, path: str | Path, fps: float = S.DEFAULT_FPS, compression: str = DEFAULT_COMPRESSION,
                 attrs: dict | None = None, small: bool = False):
        self.path = Path(path)
        self.small = bool(small)  # a few sequences (e.g. a corpus job's shard): HDF5's default metadata blocks
        self.fps = float(fps)
        self.compression = compression
        filter_kwargs(compression)  # fail early on a bad name
        self.attrs = dict(attrs or {})
        self._ctx = None
        self._h5: h5py.File | None = None
        self._bodies: dict[str, int] = {}
        self._index_rows: list[tuple] = []
        self._seqs_id = None

    def __enter__(self) -> ReferenceWriter:
        self._ctx = atomic_path(self.path, suffix=".h5.tmp")
        tmp = self._ctx.__enter__()
        self._h5 = h5py.File(tmp, "w", **({} if self.small else CREATE_KWARGS))
        write_root_attrs(self._h5, self.fps, self.compression, self.attrs)
        for g in ("embodiments", "objects", "sequences"):
            self._h5.create_group(g)
        return self

    def __exit__(self, exc_type, exc, tb):
        assert self._h5 is not None and self._ctx is not None
        self._seqs_id = None
        try:
            if exc_type is None:
                write_index(self._h5, self._index_rows)
        finally:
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
        """Write ``/sequences/<sequence_id>``; shapes are checked against ``num_frames`` and the embodiment.

        Through the low-level h5py API (groups, attributes and contiguous datasets cost a fraction of the
        high-level calls); the file layout is the same as the high-level calls would make."""
        name = check_name(self.path, "sequences", seq.sequence_id)
        if self._seqs_id is None:
            self._seqs_id = self.h5["sequences"].id
        if self._seqs_id.__contains__(name.encode("utf-8")):
            raise InputError(self.path, f"sequences/{name}", "sequence added twice")
        arrays = sequence_arrays(seq)
        check_sequence_arrays(self.path, seq, arrays, self._bodies.get(seq.meta.embodiment))
        gid = create_group(self._seqs_id, name)
        attrs = sequence_attrs(seq)
        set_new_attrs(gid, attrs)
        T = seq.num_frames
        subs: dict[str, object] = {}
        fields = {}
        for key, arr in arrays.items():
            grp, ds = key.split("/")
            sub = subs.get(grp)
            if sub is None:
                sub = subs[grp] = create_group(gid, grp)
            arr = np.ascontiguousarray(arr.astype(SEQUENCE_DTYPES.get(key, arr.dtype), copy=False))
            if self.compression == "none" and arr.ndim >= 1 and arr.dtype.kind in RAW_KINDS:
                dsid = create_contiguous(sub, ds, arr)
                off = dsid.get_offset() if arr.size else None
                fields[key] = (INDEX_VIA_HDF5 if off is None else off, arr.shape, arr.dtype)
            else:
                dset = write_time_dataset(h5py.Group(sub), ds, arr, self.compression,
                                          None if key in STATIC_FIELDS else T)
                fields[key] = dataset_entry(dset.id)
        contact_attrs = seq.contact.attrs if seq.contact is not None and seq.contact.attrs else {}
        if contact_attrs:
            set_new_attrs(subs["contact"], contact_attrs)
        self._index_rows.append((name, T, attrs_json(attrs), attrs_json(contact_attrs), fields))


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
    small = len(corpus.sequences) < SMALL_FILE_SEQUENCES
    with ReferenceWriter(path, fps=fps, compression=compression, attrs=extra, small=small) as w:
        for emb in corpus.embodiments.values():
            w.add_embodiment(emb)
        for mesh in corpus.objects.values():
            w.add_object(mesh)
        for seq in corpus.sequences.values():
            w.add_sequence(seq)
    return Path(path)


_ROOT_OWN = {"format", "format_version", "fps", "up", "quat", "units", "created_by", "created_at", "compression",
             "index_key"}


def consolidate_file(path: str | Path) -> Path:
    """(Re)build the consolidated ``/index`` of an existing file in place (files from older writers, merges,
    in-place updates).  Only ``/index`` and the root's ``index_key`` change; a crash part-way leaves a file whose
    index is simply not used (the key is written last), HDF5's metadata-flush caveat aside (``docs/format.md``)."""
    h5 = open_h5_checked(path, "r+")
    try:
        consolidate(h5)
    finally:
        h5.close()
    return Path(path)


from interprior.reference.edit import merge_references, update_sequence_group, update_sequences  # noqa: E402

__all__ = [
    "CHUNK_FRAMES", "COMPRESSIONS", "DEFAULT_COMPRESSION", "ReferenceWriter", "ReferenceFile", "open_reference",
    "write_corpus", "load_corpus", "merge_references", "update_sequence_group", "update_sequences", "consolidate",
    "consolidate_file",
]  # fmt: skip
