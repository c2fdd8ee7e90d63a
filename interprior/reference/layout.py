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
CREATE_KWARGS: dict = {}
"""``h5py.File(path, "w", **CREATE_KWARGS)`` for every new reference file.  Empty: HDF5's default (earliest)
object formats, readable by any HDF5 >= 1.8.  ``libver=("v110", "latest")`` (fixed-array chunk indexes, v2 object
headers) was measured on an idle core and gave nothing (write 171 vs 172 MB/s, load 0.38 vs 0.36 GB/s on 400
sequences), so the wider compatibility wins."""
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


def _strings(ds) -> list[str]:
    return [s.decode("utf-8") if isinstance(s, bytes) else str(s) for s in ds[()]]
