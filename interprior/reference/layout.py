"""HDF5 layout of the reference format v1: names, dtypes, chunking, filters and attribute helpers.

Shared by the writer (:mod:`interprior.reference.io`), the reader (:mod:`interprior.reference.reader`), the
editors (:mod:`interprior.reference.edit`) and the validator; ``docs/format.md`` is the specification.
"""

from __future__ import annotations

import re

import h5py
import numpy as np

from interprior.errors import InputError
from interprior.reference import schema as S

CHUNK_FRAMES = 64
"""Frames per HDF5 chunk of every per-frame dataset (a 32-frame window touches at most 2 chunks)."""

COMPRESSIONS = ("blosc-lz4", "none", "gzip", "lzf")
DEFAULT_COMPRESSION = "none"
"""Chosen by ``benchmarks/bench_reference.py`` (docs/format.md, "Storage"): uncompressed chunks were the fastest
on every target (write, load, windows) and need no HDF5 plugin; lossless compression of float32 motion gains
only 1.1-1.26x on real data.  ``"blosc-lz4"`` (hdf5plugin) is the option for archives."""
CREATE_KWARGS: dict = {"meta_block_size": 1 << 20}
"""``h5py.File(path, "w", **CREATE_KWARGS)`` for every new reference file.  HDF5's default (earliest) object
formats, readable by any HDF5 >= 1.8 (``libver=("v108"|"v110", "latest")`` measured no faster); metadata is
allocated in 1 MiB blocks instead of 2 KiB ones, so object headers of many sequences sit together instead of
between their raw data (fewer, larger metadata writes; measured ~10 % faster writes, same size for the 1,000-sequence
benchmark file).  The block is reserved even in a small file (a one-sequence shard: 1.59 MB instead of 0.56 MB,
measured), so :func:`interprior.reference.io.write_corpus` keeps HDF5's default below
:data:`SMALL_FILE_SEQUENCES` sequences."""
SMALL_FILE_SEQUENCES = 8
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


def _contiguous_dcpl() -> h5py.h5p.PropDCID:
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_layout(h5py.h5d.CONTIGUOUS)
    dcpl.set_obj_track_times(False)  # h5py's default too: files do not change with the time of writing
    dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)  # the data is written whole right after creation
    return dcpl


_DCPL_CONTIGUOUS = _contiguous_dcpl()
_LCPL_UTF8 = h5py.h5p.create(h5py.h5p.LINK_CREATE)
_LCPL_UTF8.set_char_encoding(h5py.h5t.CSET_UTF8)  # link names as h5py's high-level API marks them
_FILE_TYPES: dict[np.dtype, h5py.h5t.TypeID] = {}
RAW_KINDS = "biuf"
"""dtype kinds whose HDF5 file bytes are exactly numpy's bytes (read by offset, written contiguous)."""


def create_group(parent_id, name: str):
    """``h5py.h5g.create`` with UTF-8 link names: a quarter of ``Group.create_group``'s cost."""
    return h5py.h5g.create(parent_id, name.encode("utf-8"), lcpl=_LCPL_UTF8)


def create_contiguous(parent_id, name: str, data: np.ndarray):
    """Create and write a contiguous (unchunked, unfiltered) dataset with the low-level API; returns its
    ``h5py.h5d.DatasetID``.  ``data`` must be C-contiguous with ``data.dtype.kind`` in :data:`RAW_KINDS`."""
    tid = _FILE_TYPES.get(data.dtype)
    if tid is None:
        tid = _FILE_TYPES[data.dtype] = h5py.h5t.py_create(data.dtype)
    dsid = h5py.h5d.create(parent_id, name.encode("utf-8"), tid, h5py.h5s.create_simple(data.shape),
                           dcpl=_DCPL_CONTIGUOUS, lcpl=_LCPL_UTF8)
    if data.size:
        dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, data)
    return dsid


def write_time_dataset(group: h5py.Group, name: str, data: np.ndarray, compression: str, num_frames: int | None):
    """Create ``group[name]``.  Uncompressed numeric arrays are stored **contiguous** (a window ``[t, t+H)`` is
    then one byte range, and readers can read it by file offset); with a filter, arrays whose first axis is time
    are chunked by :data:`CHUNK_FRAMES` frames."""
    data = np.ascontiguousarray(data)
    if compression == "none" and data.ndim >= 1 and data.dtype.kind in RAW_KINDS and "/" not in name:
        return h5py.Dataset(create_contiguous(group.id, name, data))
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
    """HDF5 attributes as plain Python values (str, int, float, or arrays).

    Reads through the low-level ``h5py.h5a`` ids (one open + read per attribute), about a third faster than
    ``obj.attrs.items()`` — it matters for the per-sequence attributes of a 1,000-sequence corpus."""
    out = {}
    oid = obj.id
    for k in range(h5py.h5a.get_num_attrs(oid)):
        aid = h5py.h5a.open(oid, index=k)
        shape, dt = aid.shape, aid.dtype
        if shape is None or dt.kind not in "biufcOS":  # empty or exotic (compound, enum): the high-level path
            name = aid.name.decode("utf-8")
            out[name] = _attr_value(obj.attrs[name])
            continue
        arr = np.empty(shape, dtype=dt)
        aid.read(arr)
        out[aid.name.decode("utf-8")] = _attr_value(arr[()] if arr.ndim == 0 else arr)
    return out


def _set_attrs(obj, attrs: dict) -> None:
    for k, v in attrs.items():
        if v is None:
            continue
        obj.attrs[k] = v


_STR_TYPE = h5py.h5t.py_create(h5py.string_dtype(), logical=True)  # file type: variable-length UTF-8
_STR_MEM = h5py.h5t.py_create(h5py.string_dtype())  # memory type of an object array of str (as h5py writes)
_SCALAR = h5py.h5s.create(h5py.h5s.SCALAR)


def set_new_attrs(oid, attrs: dict) -> None:
    """Attributes on a freshly created object (none of these names exist yet), through ``h5py.h5a``: str,
    int and float scalars are stored exactly as ``obj.attrs[k] = v`` stores them (variable-length UTF-8
    string, int64, float64 / the numpy scalar's own type) at about a fifth of the cost; other values go through
    the high-level API.  ``None`` values are skipped."""
    for k, v in attrs.items():
        if v is None:
            continue
        if isinstance(v, str):
            aid = h5py.h5a.create(oid, k.encode("utf-8"), _STR_TYPE, _SCALAR)
            aid.write(np.array(v, dtype=h5py.string_dtype()), mtype=_STR_MEM)
            continue
        arr = _numeric_scalar(v)
        if arr is None:
            h5py.AttributeManager(_wrap(oid))[k] = v
            continue
        tid = _FILE_TYPES.get(arr.dtype)
        if tid is None:
            tid = _FILE_TYPES[arr.dtype] = h5py.h5t.py_create(arr.dtype)
        h5py.h5a.create(oid, k.encode("utf-8"), tid, _SCALAR).write(arr, mtype=tid)


def _numeric_scalar(v) -> np.ndarray | None:
    if isinstance(v, (bool, np.bool_)):
        return None
    if isinstance(v, int):
        return np.array(v, dtype=np.int64) if -(2 ** 63) <= v < 2 ** 63 else None
    if isinstance(v, float):
        return np.array(v, dtype=np.float64)
    if isinstance(v, (np.integer, np.floating)) and v.dtype.byteorder in "=|":
        return np.array(v)
    return None


def _wrap(oid):
    return h5py.Dataset(oid) if isinstance(oid, h5py.h5d.DatasetID) else h5py.Group(oid)


def _strings(ds) -> list[str]:
    return [s.decode("utf-8") if isinstance(s, bytes) else str(s) for s in ds[()]]
