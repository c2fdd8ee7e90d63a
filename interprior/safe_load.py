"""Loading third-party pickles without running their code.

* :func:`load_pickle` — ``.p`` / ``.pkl`` / ``.pickle`` / joblib files (plain or gzip/bz2/xz/zlib compressed).
  A restricted unpickler resolves only an allow-list of plain-data classes (numpy arrays, dtypes and scalars,
  builtin containers, ``collections.OrderedDict``, scipy sparse matrices, joblib's array wrapper).  Any other
  global — ``os.system``, ``builtins.eval``, ``builtins.open``, an unknown class — raises
  :class:`~interprior.errors.UnsafePickleError` naming the file *before* anything is called.
  ``chumpy`` objects (SMPL model files) are mapped to numpy arrays without importing chumpy.
* :func:`load_torch` — ``torch.load(weights_only=True)`` (tensors and plain containers only).
"""

from __future__ import annotations

import bz2
import gzip
import io
import lzma
import pickle
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from interprior.errors import InputError, UnsafePickleError

#: ``(module, name)`` globals a pickle may reference.  Everything here is a data constructor with no side effects.
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset({
    *((m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")),
    *((m, "_frombuffer") for m in ("numpy.core.numeric", "numpy._core.numeric")),
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "ndarray"),
    ("numpy._core.multiarray", "ndarray"), ("numpy", "matrix"),
    ("copyreg", "_reconstructor"), ("copy_reg", "_reconstructor"),
    ("builtins", "object"), ("builtins", "set"), ("builtins", "frozenset"), ("builtins", "slice"),
    ("builtins", "complex"), ("builtins", "bytearray"), ("builtins", "range"), ("builtins", "dict"),
    ("builtins", "list"), ("builtins", "tuple"), ("builtins", "str"), ("builtins", "int"), ("builtins", "float"),
    ("builtins", "bool"), ("builtins", "bytes"),
    ("collections", "OrderedDict"), ("_codecs", "encode"),
    *(("scipy.sparse." + m, c) for m in ("csc", "_csc", "csr", "_csr", "coo", "_coo")
      for c in ("csc_matrix", "csr_matrix", "coo_matrix")),
    ("joblib.numpy_pickle", "NumpyArrayWrapper"), ("sklearn.externals.joblib.numpy_pickle", "NumpyArrayWrapper"),
})  # fmt: skip
ALLOWED_GLOBALS = ALLOWED_GLOBALS | {("__builtin__", n) for m, n in ALLOWED_GLOBALS if m == "builtins"}
_NUMPY_DTYPE_MODULES = ("numpy", "numpy.dtypes")


class _ChumpyPlaceholder:
    """Stands in for any ``chumpy`` class while unpickling; converted to an ndarray afterwards."""

    def __init__(self, *args, **kwargs):
        self.state: Any = None
        self.args = args

    def __setstate__(self, state):
        self.state = state

    def to_array(self) -> np.ndarray | None:
        st = self.state
        if isinstance(st, dict):
            for key in ("x", "r", "_r"):
                if key in st and not isinstance(st[key], _ChumpyPlaceholder):
                    return np.asarray(st[key])
            if "a" in st:  # e.g. chumpy.reordering.Select of a Ch
                inner = st["a"]
                return inner.to_array() if isinstance(inner, _ChumpyPlaceholder) else np.asarray(inner)
            arrays = [v for v in st.values() if isinstance(v, np.ndarray)]
            if len(arrays) == 1:
                return arrays[0]
        if self.args:
            return np.asarray(self.args[0])
        return None


class _JoblibArrayWrapper:
    """Safe stand-in for ``joblib.numpy_pickle.NumpyArrayWrapper``: the array bytes follow it in the stream."""

    def __setstate__(self, state):
        self.__dict__.update(state)

    def read(self, unpickler: _RestrictedUnpickler) -> np.ndarray:
        dtype = np.dtype(self.dtype)
        shape = tuple(self.shape)
        if dtype.hasobject:
            return _RestrictedUnpickler(unpickler.file_handle, unpickler.path).load()
        fh = unpickler.file_handle
        if self.__dict__.get("numpy_array_alignment_bytes") is not None:
            pad = int.from_bytes(fh.read(1), "little")
            if pad:
                fh.read(pad)
        count = int(np.prod(shape)) if shape else 1
        data = fh.read(count * dtype.itemsize)
        if len(data) != count * dtype.itemsize:
            raise InputError(unpickler.path, None, "truncated joblib array data")
        arr = np.frombuffer(data, dtype=dtype, count=count).copy()
        arr = arr.reshape(shape[::-1]).T if self.order == "F" else arr.reshape(shape)
        return arr.astype(dtype.newbyteorder("="), copy=False) if not dtype.isnative else arr


class _RestrictedUnpickler(pickle._Unpickler):  # the pure-Python unpickler lets BUILD be overridden (joblib)
    def __init__(self, fh, path: Path, encoding: str = "latin1"):
        super().__init__(fh, encoding=encoding)
        self.file_handle = fh
        self.path = path

    def find_class(self, module: str, name: str):
        if module.split(".")[0] == "chumpy":
            return _ChumpyPlaceholder
        if (module, name) in ALLOWED_GLOBALS:
            if module.startswith("joblib") or module.startswith("sklearn"):
                return _JoblibArrayWrapper
            return super().find_class(module, name)
        if module in _NUMPY_DTYPE_MODULES and name.endswith("DType"):  # numpy >= 1.25 dtype classes
            return super().find_class(module, name)
        raise UnsafePickleError(self.path, f"{module}.{name}",
                                "refused: the pickle references a global that is not plain data "
                                "(possible code execution); nothing was executed")

    def load_build(self):
        super().load_build()
        top = self.stack[-1]
        if isinstance(top, _JoblibArrayWrapper):
            self.stack[-1] = top.read(self)

    dispatch = dict(pickle._Unpickler.dispatch)
    dispatch[pickle.BUILD[0]] = load_build

    def persistent_load(self, pid):
        raise UnsafePickleError(self.path, "persistent_id", "refused: persistent references are not plain data")


def _open_decompressed(path: Path):
    """A binary stream of the pickle bytes: the file itself, or a streaming decompressor (no full copy in
    memory for gzip/bz2/xz; joblib's raw zlib streams are decompressed in one go)."""
    with open(path, "rb") as fh:
        head = fh.read(6)
    if head[:2] == b"\x1f\x8b":
        return gzip.open(path, "rb")
    if head[:3] == b"BZh":
        return bz2.open(path, "rb")
    if head[:6] == b"\xfd7zXZ\x00" or head[:3] == b"]\x00\x00":  # xz, or legacy .lzma (joblib 'lzma')
        return lzma.open(path, "rb")
    if head[:1] == b"\x78" and head[1:2] in (b"\x01", b"\x5e", b"\x9c", b"\xda"):  # joblib zlib
        return io.BytesIO(zlib.decompress(path.read_bytes()))
    if head[:2] == b"ZF":  # joblib < 0.10 zlib container
        raise InputError(path, None, "old joblib 'ZF' container not supported; re-save with joblib >= 0.10")
    return open(path, "rb")  # noqa: SIM115 (closed by load_pickle)


def _convert(obj):
    """Replace chumpy placeholders by arrays, recursively through containers and object attributes."""
    if isinstance(obj, _ChumpyPlaceholder):
        arr = obj.to_array()
        return arr if arr is not None else obj
    if isinstance(obj, dict):
        return type(obj)((k, _convert(v)) for k, v in obj.items())
    if isinstance(obj, list):
        return [_convert(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_convert(v) for v in obj)
    return obj


def load_pickle(path: str | Path, encoding: str = "latin1") -> Any:
    """Unpickle ``path`` admitting only plain data (see module docstring); chumpy objects become ndarrays.

    Raises :class:`UnsafePickleError` (naming the file and the refused global) before running anything, and
    :class:`InputError` for unreadable or truncated files.  ``encoding='latin1'`` reads Python 2 numpy pickles.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        with _open_decompressed(path) as fh:
            obj = _RestrictedUnpickler(fh, path, encoding=encoding).load()
    except UnsafePickleError:
        raise
    except (EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError, IndexError, OSError,
            zlib.error, lzma.LZMAError) as exc:
        raise InputError(path, None, f"not a readable pickle (truncated or corrupt?): {exc}") from exc
    return _convert(obj)


def load_torch(path: str | Path, map_location: str = "cpu", data: bytes | None = None) -> Any:
    """``torch.load(path, weights_only=True)``: tensors, numpy-free plain containers; code is never run.

    ``data``: the file's bytes when the caller has read them already (e.g. to hash them); ``path`` then only
    names the file in errors."""
    import io

    import torch

    path = Path(path)
    if data is None and not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        return torch.load(path if data is None else io.BytesIO(data), map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise UnsafePickleError(path, None, f"refused by torch.load(weights_only=True): {exc}") from exc
    except (RuntimeError, EOFError) as exc:
        raise InputError(path, None, f"not a readable torch file (truncated or corrupt?): {exc}") from exc
