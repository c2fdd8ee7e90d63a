"""The consolidated index ``/index`` of a reference file (``docs/format.md``, "Consolidated index").

Every sequence's attributes and every dataset's file offset, shape and dtype in eight arrays, so readers need
not open the ~17 HDF5 objects of each sequence (the idea of zarr's consolidated metadata).  Writers build it
(:func:`write_index`, :func:`consolidate`); :class:`ConsolidatedIndex` reads it and decides whether it is current.
Also :func:`read_into`, the offset reads of contiguous datasets.
"""

from __future__ import annotations

import json
import math
import os
import uuid

import h5py
import numpy as np

from interprior.reference.layout import (
    HIDDEN_PREFIX,
    RAW_KINDS,
    _attr_value,
    _numeric_scalar,
    _strings,
    read_attrs,
)

INDEX_GROUP = "index"
"""Optional ``/index`` group: every sequence's attributes and every dataset's file offset and shape in a few
arrays, so readers need not open ~15 HDF5 objects per sequence (``docs/format.md``, "Consolidated index")."""
INDEX_VERSION = 1
INDEX_KEY_ATTR = "index_key"
"""Root attribute equal to ``/index``'s ``key`` attribute while the index is current.  Opening a file for writing
through :func:`interprior.reference.reader.open_h5_checked` deletes it (and the index)."""
INDEX_ABSENT, INDEX_VIA_HDF5 = -1, -2
"""``/index/offsets`` codes: the sequence has no such dataset / it is not contiguous raw data (read by HDF5)."""
GROUP_ORDER = ("human", "object", "contact")


def attrs_json(attrs: dict) -> str:
    """JSON of attributes as :func:`read_attrs` returns them after an HDF5 round trip (str, int, float); ``""``
    when some value is of another kind (arrays, bools, bytes): readers then read that group's attributes."""
    out = {}
    for k, v in attrs.items():
        if v is None:
            continue
        if isinstance(v, str):
            out[k] = v
            continue
        arr = _numeric_scalar(v)
        if arr is None:
            return ""
        out[k] = arr.item()
    return json.dumps(out)


def field_order(key: str) -> tuple:
    """The order in which readers list a sequence's datasets (group order, then HDF5's byte-wise name order)."""
    grp, _, name = key.partition("/")
    return (GROUP_ORDER.index(grp) if grp in GROUP_ORDER else len(GROUP_ORDER), name.encode("utf-8"))


def write_index(h5: h5py.File, rows: list[tuple]) -> None:
    """Write ``/index`` for ``rows`` of ``(sequence_id, num_frames, attrs_json, contact_attrs_json, fields)``
    where ``fields`` maps ``group/name`` to ``(offset or INDEX_VIA_HDF5, shape, dtype)``, and mark it current."""
    if INDEX_KEY_ATTR in h5.attrs:
        del h5.attrs[INDEX_KEY_ATTR]
    if INDEX_GROUP in h5:
        del h5[INDEX_GROUP]
    if not rows:
        return
    keys: dict[str, np.dtype] = {}
    for row in rows:
        for k, (_, _, dt) in row[4].items():
            keys.setdefault(k, np.dtype(dt))
    names = sorted(keys, key=field_order)
    col = {k: j for j, k in enumerate(names)}
    rank = max((len(f[1]) for row in rows for f in row[4].values()), default=1)
    offsets = np.full((len(rows), len(names)), INDEX_ABSENT, np.int64)
    shapes = np.full((len(rows), len(names), max(rank, 1)), -1, np.int64)
    for i, row in enumerate(rows):
        for k, (off, shape, dt) in row[4].items():
            j = col[k]
            offsets[i, j] = off if (off is not None and off >= 0 and np.dtype(dt) == keys[k]) else INDEX_VIA_HDF5
            shapes[i, j, :len(shape)] = shape
    g = h5.create_group(INDEX_GROUP)
    strs = h5py.string_dtype()
    g.create_dataset("sequence_ids", data=[r[0] for r in rows], dtype=strs)
    g.create_dataset("num_frames", data=np.array([r[1] for r in rows], np.int64))
    g.create_dataset("attrs_json", data=[r[2] for r in rows], dtype=strs)
    g.create_dataset("contact_attrs_json", data=[r[3] for r in rows], dtype=strs)
    g.create_dataset("fields", data=names, dtype=strs)
    g.create_dataset("dtypes", data=[keys[k].str for k in names], dtype=strs)
    g.create_dataset("offsets", data=offsets)
    g.create_dataset("shapes", data=shapes)
    key = uuid.uuid4().hex
    g.attrs["key"] = key
    g.attrs["index_version"] = INDEX_VERSION
    h5.attrs[INDEX_KEY_ATTR] = key


def dataset_entry(dsid) -> tuple:
    """``(offset or INDEX_VIA_HDF5, shape, dtype)`` of an open dataset for the index."""
    dt, shape = dsid.dtype, tuple(dsid.shape)
    off = dsid.get_offset() if dt.kind in RAW_KINDS and dt.fields is None and dt.subdtype is None else None
    nbytes = math.prod(shape) * dt.itemsize
    if off is None or not nbytes or dsid.get_storage_size() != nbytes:
        off = INDEX_VIA_HDF5
    return off, shape, dt


def index_rows_from_file(h5: h5py.File) -> list[tuple]:
    """Index rows of every sequence of an open file, by walking its groups (for files written without an index,
    e.g. by older writers, merges or in-place updates)."""
    rows = []
    seqs = h5.get("sequences", {})
    for sid in seqs:
        if sid.startswith(HIDDEN_PREFIX):
            continue
        g = seqs[sid]
        attrs = read_attrs(g)
        fields = {}
        for grp in GROUP_ORDER:
            if grp in g and isinstance(g[grp], h5py.Group):
                for name, ds in g[grp].items():
                    if isinstance(ds, h5py.Dataset) and not name.startswith(HIDDEN_PREFIX):
                        fields[f"{grp}/{name}"] = dataset_entry(ds.id)
        contact = attrs_json(read_attrs(g["contact"])) if "contact" in g else "{}"
        rows.append((sid, int(attrs.get("num_frames", 0)), attrs_json(attrs), contact, fields))
    return rows


def consolidate(h5: h5py.File) -> None:
    """(Re)build ``/index`` of a file open for writing from its contents (e.g. at the end of a merge)."""
    write_index(h5, index_rows_from_file(h5))


def read_into(fh, buffers: list, offset: int) -> int:
    """Read consecutive file bytes from ``offset`` straight into ``buffers`` (C-contiguous numpy arrays);
    returns the number of bytes read, less than their total only at the end of the file.  ``os.preadv`` where
    available (one system call for all buffers, no intermediate copy), short reads continued."""
    views = [memoryview(b).cast("B") for b in buffers]
    total = 0
    while views:
        if _HAS_PREADV:
            n = os.preadv(fh.fileno(), views, offset + total)
        else:  # pragma: no cover - platforms without preadv
            fh.seek(offset + total)
            n = fh.readinto(views[0]) or 0
        if n <= 0:
            break
        total += n
        while views and n >= views[0].nbytes:
            n -= views.pop(0).nbytes
        if views and n:
            views[0] = views[0][n:]
    return total


_HAS_PREADV = hasattr(os, "preadv")


class ConsolidatedIndex:
    """The consolidated ``/index`` of a file (``docs/format.md``), trusted only while current: its ``key``
    equals the root's ``index_key``, it lists exactly the file's sequences, and a spot check of up to
    :data:`INDEX_SPOT_CHECKS` sequences agrees with their HDF5 objects."""

    def __init__(self, g: h5py.Group):
        self.ids = _strings(g["sequence_ids"])
        self.row = {sid: i for i, sid in enumerate(self.ids)}
        self.num_frames = g["num_frames"][()]
        self.attrs_json = g["attrs_json"][()]
        self.contact_json = g["contact_attrs_json"][()]
        self.fields = _strings(g["fields"])
        self.dtypes = [np.dtype(d) for d in _strings(g["dtypes"])]
        self.offsets = g["offsets"][()]
        self.shapes = g["shapes"][()]
        self._metas: dict = {}

    @classmethod
    def load(cls, ref):
        h5 = ref.h5
        key = _attr_value(h5.attrs.get(INDEX_KEY_ATTR, ""))
        if not key or INDEX_GROUP not in h5:
            return None
        g = h5[INDEX_GROUP]
        if _attr_value(g.attrs.get("key", "")) != key or int(g.attrs.get("index_version", 0)) != INDEX_VERSION:
            return None
        try:
            idx = cls(g)
        except (KeyError, ValueError, TypeError, OSError):
            return None
        if sorted(idx.ids) != sorted(ref.sequence_ids) or idx.offsets.shape != (len(idx.ids), len(idx.fields)):
            return None
        n = len(idx.ids)
        for i in sorted({0, n // 3, (2 * n) // 3, n - 1})[:INDEX_SPOT_CHECKS] if n else []:
            if not idx._agrees(ref, idx.ids[i]):
                return None
        return idx

    def _agrees(self, ref, sid: str) -> bool:
        a, b = self.record(ref, sid), ref._record(sid, use_index=False)
        if a is None:
            return True  # this sequence is read from its HDF5 objects anyway
        fa = [(k, s, d, o) for k, _, s, d, _, _, o in a[2]]
        fb = [(k, s, d, o) for k, _, s, d, _, _, o in b[2]]
        return a[0] == b[0] and a[1] == b[1] and fa == fb and a[3] == b[3]

    def meta(self, sid: str):
        """The :class:`~interprior.reference.schema.SequenceMeta` of ``sid``, or None (read its group)."""
        from interprior.reference.reader import meta_from_attrs

        m = self._metas.get(sid)
        if m is None:
            raw = self.attrs_json[self.row[sid]]
            raw = raw.decode("utf-8") if isinstance(raw, bytes) else raw
            if not raw:
                return None
            m = self._metas[sid] = meta_from_attrs(json.loads(raw))
        return m

    def record(self, ref, sid: str) -> tuple | None:
        """The same record as :meth:`ReferenceFile._record` builds from HDF5, or None (then read from HDF5)."""
        i = self.row[sid]
        meta = self.meta(sid)
        raw = self.contact_json[i]
        raw = raw.decode("utf-8") if isinstance(raw, bytes) else raw
        if meta is None or not raw:
            return None
        offs, shapes = self.offsets[i], self.shapes[i]
        dsets = []
        for j in np.flatnonzero(offs != INDEX_ABSENT).tolist():
            shape = tuple(int(x) for x in shapes[j] if x >= 0)
            off = int(offs[j])
            key = self.fields[j]
            dsets.append(ref._field(sid, key, None, shape, self.dtypes[j], off))
        return meta, int(self.num_frames[i]), dsets, json.loads(raw)


INDEX_SPOT_CHECKS = 4
"""Sequences whose index entries are compared with their HDF5 objects when a file is opened."""
