"""One dense tensor out of a ``torch.save`` zip archive, read without unpickling anything.

InterMimic's reference files are ``torch.save`` archives of a single (T, 591) float32 tensor.  The restricted
``torch.load(f, weights_only=True)`` spends its time in Python: its restricted unpickler, archive reader and tensor rebuild.
:func:`read_single_tensor` reads such an archive with the standard library instead: the zip directory
(``zipfile``; members sliced from the bytes, without ``zipfile``'s CRC pass, which alone took longer than
``torch.load``), the ``data.pkl`` opcodes *listed* by ``pickletools.genops`` (nothing is resolved or called) and
matched against the one structure ``torch.save(tensor)`` writes, then the storage record as a numpy array.
Anything else — another structure, another global, a dtype outside :data:`STORAGE_DTYPES`, a compressed member, a
big-endian archive, sizes that do not add up — returns ``None``, and the caller falls back to
``torch.load(weights_only=True)``, which stays the reference (tests check equality on the real fixtures).

Measured on this session's Xeon VM, one core, idle: 95 µs per 150-frame InterMimic file against 145-246 µs for
``torch.load``; a whole InterMimic conversion of the four real fixtures 111k -> 135k frames/s (interleaved A/B,
median of 40 blocks).

The pickle of ``torch.save(t)`` (protocol 2), as :func:`read_single_tensor` accepts it::

    GLOBAL torch._utils _rebuild_tensor_v2
    MARK  (MARK 'storage' GLOBAL torch <Type>Storage <key> <location> <numel> TUPLE) BINPERSID
          <offset> (<shape> TUPLE) (<stride> TUPLE) <requires_grad> GLOBAL collections OrderedDict () REDUCE
    TUPLE REDUCE STOP
"""

from __future__ import annotations

import io
import pickletools
import zipfile

import numpy as np

#: torch storage classes accepted, by their ``GLOBAL`` name, and the numpy dtype of their bytes (little-endian).
STORAGE_DTYPES = {"FloatStorage": np.dtype("<f4"), "DoubleStorage": np.dtype("<f8"), "LongStorage": np.dtype("<i8"),
                  "IntStorage": np.dtype("<i4")}

_INTS = {"BININT", "BININT1", "BININT2", "LONG1"}
_STRS = {"BINUNICODE", "SHORT_BINUNICODE"}
_MEMO = {"BINPUT", "LONG_BINPUT", "MEMOIZE"}
_TUPLES = {"TUPLE1": 1, "TUPLE2": 2, "TUPLE3": 3}
_MARK = object()
_GLOBALS = frozenset({"torch._utils _rebuild_tensor_v2", "collections OrderedDict",
                      *(f"torch {s}" for s in STORAGE_DTYPES)})


class _Global:
    def __init__(self, name: str):
        self.name = name


class _Persistent:
    def __init__(self, pid: tuple):
        self.pid = pid


class _Tensor:
    def __init__(self, args: tuple):
        self.args = args


def _parse(pkl: bytes) -> tuple | None:
    """The ``_rebuild_tensor_v2`` arguments of a ``torch.save(tensor)`` pickle, or None for any other pickle.
    Opcodes are only listed and interpreted here as data; no global is imported or called."""
    stack: list = []
    memo: dict = {}
    for op, arg, _ in pickletools.genops(pkl):
        name = op.name
        if name in ("PROTO", "FRAME"):
            continue
        if name in _MEMO:
            if not stack:
                return None
            memo[len(memo) if name == "MEMOIZE" else arg] = stack[-1]
        elif name in ("BINGET", "LONG_BINGET"):
            if arg not in memo:
                return None
            stack.append(memo[arg])
        elif name == "GLOBAL":
            if arg not in _GLOBALS:
                return None
            stack.append(_Global(arg))
        elif name == "MARK":
            stack.append(_MARK)
        elif name in _INTS or name in _STRS:
            stack.append(arg)
        elif name in ("NEWTRUE", "NEWFALSE"):
            stack.append(name == "NEWTRUE")
        elif name == "EMPTY_TUPLE":
            stack.append(())
        elif name in _TUPLES:
            k = _TUPLES[name]
            if len(stack) < k or any(x is _MARK for x in stack[-k:]):
                return None
            stack[-k:] = [tuple(stack[-k:])]
        elif name == "TUPLE":
            if _MARK not in stack:
                return None
            i = len(stack) - 1 - stack[::-1].index(_MARK)
            stack[i:] = [tuple(stack[i + 1:])]
        elif name == "BINPERSID":
            if not stack or not isinstance(stack[-1], tuple):
                return None
            stack[-1] = _Persistent(stack[-1])
        elif name == "REDUCE":
            if len(stack) < 2 or not isinstance(stack[-2], _Global) or not isinstance(stack[-1], tuple):
                return None
            fn, args = stack[-2], stack[-1]
            if fn.name == "collections OrderedDict" and args == ():
                stack[-2:] = [{}]
            elif fn.name == "torch._utils _rebuild_tensor_v2":
                stack[-2:] = [_Tensor(args)]
            else:
                return None
        elif name == "STOP":
            return stack[0].args if len(stack) == 1 and isinstance(stack[0], _Tensor) else None
        else:
            return None
    return None


def _stored_member(data: bytes, info: zipfile.ZipInfo) -> memoryview | None:
    """The bytes of an uncompressed (STORED) zip member, sliced from ``data`` (no CRC pass; torch's own reader does
    not check it either).  None if compressed or out of bounds."""
    if info.compress_type != zipfile.ZIP_STORED:
        return None
    h = info.header_offset
    if data[h:h + 4] != b"PK\x03\x04":
        return None
    start = h + 30 + int.from_bytes(data[h + 26:h + 28], "little") + int.from_bytes(data[h + 28:h + 30], "little")
    if start + info.file_size > len(data):
        return None
    return memoryview(data)[start:start + info.file_size]


def read_single_tensor(data: bytes) -> np.ndarray | None:
    """The tensor of a ``torch.save(tensor)`` archive ``data`` as a new, writable, C-contiguous numpy array (its
    stored dtype, see :data:`STORAGE_DTYPES`), or None when ``data`` is anything else (then use ``torch.load``).
    Never unpickles: see the module docstring."""
    try:
        z = zipfile.ZipFile(io.BytesIO(data))
        names = z.namelist()
        pkl_names = [n for n in names if n.endswith("/data.pkl")]
        if len(pkl_names) != 1:
            return None
        root = pkl_names[0][: -len("data.pkl")]
        if f"{root}byteorder" in names and _stored_member(data, z.getinfo(f"{root}byteorder")) != b"little":
            return None
        pkl = _stored_member(data, z.getinfo(pkl_names[0]))
        args = None if pkl is None else _parse(bytes(pkl))
        if args is None or len(args) != 6:
            return None
        storage, offset, shape, stride, _requires_grad, hooks = args
        if not isinstance(storage, _Persistent) or hooks != {} or not isinstance(offset, int):
            return None
        pid = storage.pid
        if (len(pid) != 5 or pid[0] != "storage" or not isinstance(pid[1], _Global)
                or not isinstance(pid[2], str) or pid[3] != "cpu" or not isinstance(pid[4], int)):
            return None
        dtype = STORAGE_DTYPES[pid[1].name.split(" ", 1)[1]]
        if not (isinstance(shape, tuple) and isinstance(stride, tuple) and len(shape) == len(stride)
                and all(isinstance(x, int) and x >= 0 for x in shape + stride)):
            return None
        numel = pid[4]
        raw = _stored_member(data, z.getinfo(f"{root}data/{pid[2]}"))
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError, OSError, IndexError):
        return None
    if raw is None or len(raw) != numel * dtype.itemsize:
        return None
    flat = np.frombuffer(raw, dtype=dtype)
    if 0 in shape:
        return np.empty(shape, dtype=dtype)
    last = offset + sum((n - 1) * s for n, s in zip(shape, stride, strict=True))
    if offset < 0 or last >= numel:
        return None
    view = np.lib.stride_tricks.as_strided(flat[offset:], shape=shape, strides=[s * dtype.itemsize for s in stride])
    return np.array(view, order="C")  # a copy: writable, independent of ``data``
