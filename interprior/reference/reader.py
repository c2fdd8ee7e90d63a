"""Reading reference files: version-checked open, whole sequences, windows ``[t, t+H)``, metadata, meshes.

Uncompressed datasets are contiguous and read by file offset (``os.preadv`` straight into the output array);
their offsets and every sequence's attributes come from the consolidated ``/index`` when it is current, so a
window costs no HDF5 call.  Compressed (chunked) datasets go through low-level ``h5py.h5d`` ids with a
hyperslab selection, so only the chunks a window touches are read and decompressed.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from interprior import __version__
from interprior.errors import FormatVersionError, InputError
from interprior.reference import schema as S
from interprior.reference.index import (
    GROUP_ORDER,
    INDEX_GROUP,
    INDEX_KEY_ATTR,
    ConsolidatedIndex,
    dataset_entry,
    read_into,
)
from interprior.reference.layout import HIDDEN_PREFIX, STATIC_FIELDS, _attr_value, _strings, read_attrs

MAX_OPEN_SEQUENCES = 2048
"""Sequences whose dataset ids a :class:`ReferenceFile` keeps open (least recently used are closed)."""


def open_h5_checked(path: str | Path, mode: str = "r", **h5_kwargs) -> h5py.File:
    """Open a reference file, refusing non-reference files and newer format versions with a clear message.

    Opening for writing (any ``mode`` but ``"r"``) drops the consolidated ``/index``
    (:func:`interprior.reference.index.consolidate` rebuilds it)."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, "file not found")
    try:
        import hdf5plugin  # noqa: F401  (registers the Blosc filter)
    except ImportError:  # pragma: no cover - hdf5plugin is a core dependency
        pass
    try:
        h5 = h5py.File(path, mode, **h5_kwargs)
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
    if mode != "r":  # whoever writes may move datasets: the consolidated index is no longer to be trusted
        drop_index(h5)
    return h5


def drop_index(h5: h5py.File) -> None:
    """Delete the consolidated ``/index`` and its root key (call before changing a file's layout in place)."""
    if INDEX_KEY_ATTR in h5.attrs:
        del h5.attrs[INDEX_KEY_ATTR]
    if INDEX_GROUP in h5:
        del h5[INDEX_GROUP]


class ReferenceFile:
    """Read access to one reference file: metadata, whole sequences and windows ``[start, start+length)``.

    Only the datasets (and, for windows, the frames) asked for are read.  Uncompressed data is stored contiguous
    and read by file offset (one ``preadv`` per dataset, no HDF5 call per read); each sequence's offsets and
    attributes come from the file's consolidated ``/index`` when it is current, otherwise from its HDF5 objects
    (opened once, then cached).  Compressed or chunked datasets are read through HDF5 hyperslabs.  Use as a
    context manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        # no chunk cache: random windows rarely revisit a chunk, and without one many sequences can stay open
        # cheaply (HDF5 then decompresses straight into the output buffer)
        self.h5 = open_h5_checked(self.path, rdcc_nbytes=0)
        self._seqs = self.h5["sequences"] if "sequences" in self.h5 else {}
        self._handles: OrderedDict[str, tuple] = OrderedDict()  # LRU of per-sequence records
        self._mspaces: dict[tuple, h5py.h5s.SpaceID] = {}
        self._embodiments: dict[str, S.Embodiment] | None = None
        self._objects: dict[str, S.ObjectMesh] | None = None
        self._ids: list[str] | None = None
        self._fh = open(self.path, "rb", buffering=0)  # noqa: SIM115  (raw reads by offset; closed in close())
        self._size = os.fstat(self._fh.fileno()).st_size
        self._index: ConsolidatedIndex | None | bool = None  # None: not loaded yet; False: absent or stale

    def __enter__(self) -> ReferenceFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._handles.clear()
        self._mspaces.clear()
        self._fh.close()
        self.h5.close()

    @property
    def attrs(self) -> dict:
        """The file attributes (without ``index_key``, which only tells whether ``/index`` is current)."""
        a = read_attrs(self.h5)
        a.pop(INDEX_KEY_ATTR, None)
        return a

    @property
    def fps(self) -> float:
        return float(self.h5.attrs.get("fps", S.DEFAULT_FPS))

    @property
    def sequence_ids(self) -> list[str]:
        if self._ids is None:
            self._ids = [k for k in self._seqs.keys() if not k.startswith(HIDDEN_PREFIX)]
        return list(self._ids)

    def __len__(self) -> int:
        return len(self.sequence_ids)

    def __contains__(self, seq_id: str) -> bool:
        return seq_id in self._seqs

    @property
    def has_index(self) -> bool:
        """Whether the file's consolidated ``/index`` is present and current (checked on first use)."""
        return bool(self._get_index())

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
        h = self._handles.get(seq_id)
        if h is not None:
            return h[0]
        idx = self._get_index()
        if idx and seq_id in idx.row:
            meta = idx.meta(seq_id)
            if meta is not None:
                return meta
        return meta_from_attrs(read_attrs(self._group(seq_id)))

    def num_frames(self, seq_id: str) -> int:
        idx = self._get_index()
        if idx and seq_id in idx.row:
            return int(idx.num_frames[idx.row[seq_id]])
        return int(self._group(seq_id).attrs["num_frames"])

    # ------------------------------------------------------------------------------------------ records
    def _get_index(self):
        if self._index is None:
            self._index = ConsolidatedIndex.load(self) or False
        return self._index

    def _datasets(self, seq_id: str) -> tuple:
        """Cached per-sequence record ``(meta, num_frames, fields, contact attrs)``, ``fields`` a list of
        ``(key, dataset id or None, shape, dtype, timed, file space or None, file offset or None)``."""
        h = self._handles.get(seq_id)
        if h is None:
            h = self._record(seq_id)
            self._handles[seq_id] = h
            if len(self._handles) > MAX_OPEN_SEQUENCES:  # bound open ids (each holds an HDF5 chunk cache)
                self._handles.popitem(last=False)
        else:
            self._handles.move_to_end(seq_id)
        return h

    def _record(self, seq_id: str, use_index: bool = True) -> tuple:
        idx = self._get_index() if use_index else None
        if idx and seq_id in idx.row:
            rec = idx.record(self, seq_id)
            if rec is not None:
                return rec
        g = self._group(seq_id)
        attrs = read_attrs(g)
        meta = meta_from_attrs(attrs)
        dsets = []
        contact_attrs: dict = {}
        gid = g.id
        for grp in GROUP_ORDER:  # low-level ids: the high-level wrappers cost more than HDF5 itself here
            bgrp = grp.encode()
            if not gid.__contains__(bgrp) or h5py.h5g.get_objinfo(gid, bgrp).type != h5py.h5g.GROUP:
                continue
            sub = h5py.h5g.open(gid, bgrp)
            for k in range(sub.get_num_objs()):  # in HDF5's name order, as Group.items()
                bname = sub.get_objname_by_idx(k)
                if bname.startswith(b"__") or sub.get_objtype_by_idx(k) != h5py.h5g.DATASET:
                    continue
                dsid = h5py.h5d.open(sub, bname)
                off, shape, dtype = dataset_entry(dsid)
                dsets.append(self._field(seq_id, f"{grp}/{bname.decode('utf-8')}", dsid, shape, dtype, off))
            if grp == "contact":
                contact_attrs = read_attrs(h5py.Group(sub))
        return meta, int(attrs["num_frames"]), dsets, contact_attrs

    def _field(self, seq_id: str, key: str, dsid, shape: tuple, dtype: np.dtype, off: int) -> tuple:
        timed = key not in STATIC_FIELDS and len(shape) > 0
        nbytes = math.prod(shape) * dtype.itemsize
        if off < 0 or off + nbytes > self._size:
            if dsid is None:
                dsid = h5py.h5d.open(self.h5.id, f"sequences/{seq_id}/{key}".encode())
            return key, dsid, shape, dtype, timed, dsid.get_space(), None
        return key, None, shape, dtype, timed, None, off

    def read_arrays(self, seq_id: str, start: int = 0, length: int | None = None) -> dict[str, np.ndarray]:
        """The raw arrays of a sequence (or of frames ``[start, start+length)``) keyed ``group/name``."""
        meta, T, dsets, _ = self._datasets(seq_id)
        stop = T if length is None else start + int(length)
        if start < 0 or stop > T or stop <= start:
            raise InputError(self.path, f"sequences/{seq_id}",
                             f"window [{start}, {stop}) is outside the sequence's {T} frames")
        out = {}
        for key, dsid, shape, dtype, timed, fspace, off in dsets:
            if timed and shape[0] < stop:  # never read past a short dataset's end (its bytes belong to others)
                raise InputError(self.path, f"sequences/{seq_id}/{key}",
                                 f"has {shape[0]} rows, the window ends at frame {stop} (num_frames {T})")
            whole = not timed or (start == 0 and stop == shape[0])
            wshape = shape if whole else (stop - start,) + shape[1:]
            arr = np.empty(wshape, dtype=dtype)
            if off is not None:
                if arr.size:
                    row = arr.nbytes // wshape[0] if not whole else 0
                    self._pread(arr, off + start * row, f"sequences/{seq_id}/{key}")
            elif whole:
                if arr.size:
                    dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, arr)
            else:
                fspace.select_hyperslab((start,) + (0,) * (len(shape) - 1), wshape)
                mspace = self._mspaces.get(wshape)
                if mspace is None:
                    mspace = self._mspaces[wshape] = h5py.h5s.create_simple(wshape)
                dsid.read(mspace, fspace, arr)
            out[key] = arr
        return out

    def _pread(self, arr: np.ndarray, offset: int, field: str) -> None:
        if read_into(self._fh, [arr], offset) != arr.nbytes:
            raise InputError(self.path, field, "file is shorter than its datasets (truncated?)")

    def read_window(self, seq_id: str, start: int, length: int | None) -> S.Sequence:
        """Frames ``[start, start+length)`` of ``seq_id`` (all fields) without reading the other frames."""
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
