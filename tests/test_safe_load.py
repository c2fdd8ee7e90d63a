"""Safe loading: malicious pickles are refused before anything runs; chumpy maps to numpy; joblib; torch."""

from __future__ import annotations

import gzip
import os
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from interprior.errors import InputError, UnsafePickleError
from interprior.safe_load import load_pickle, load_torch


class _CreatesFile:
    """Unpickling this would call ``open(target, "w")``: a file appearing is proof that code ran."""

    def __init__(self, target: Path):
        self.target = str(target)

    def __reduce__(self):
        return (open, (self.target, "w"))


class _RunsShell:
    def __init__(self, target: Path):
        self.cmd = f"touch {target}"

    def __reduce__(self):
        return (os.system, (self.cmd,))


@pytest.mark.parametrize("payload", [_CreatesFile, _RunsShell])
@pytest.mark.parametrize("protocol", [0, 2, 5])
def test_malicious_pickle_refused_without_side_effects(tmp_path: Path, payload, protocol):
    target = tmp_path / "pwned.txt"
    bad = tmp_path / "model.pkl"
    bad.write_bytes(pickle.dumps({"weights": np.zeros(3), "x": payload(target)}, protocol=protocol))
    with pytest.raises(UnsafePickleError) as e:
        load_pickle(bad)
    assert str(bad) in str(e.value) and e.value.path == str(bad)
    assert e.value.field in ("io.open", "builtins.open", "posix.system", "os.system", "nt.system")
    assert not target.exists()


def test_malicious_pickle_inside_gzip_and_torch(tmp_path: Path):
    target = tmp_path / "pwned.txt"
    gz = tmp_path / "data.pkl.gz"
    gz.write_bytes(gzip.compress(pickle.dumps(_CreatesFile(target))))
    with pytest.raises(UnsafePickleError, match="data.pkl.gz"):
        load_pickle(gz)
    import torch

    pt = tmp_path / "ckpt.pt"
    torch.save({"w": torch.zeros(2), "evil": _CreatesFile(target)}, pt)
    target.unlink(missing_ok=True)  # torch.save pickled (did not call) it; make sure nothing exists now
    with pytest.raises(UnsafePickleError, match="ckpt.pt"):
        load_torch(pt)
    assert not target.exists()


def test_plain_data_round_trips(tmp_path: Path):
    import scipy.sparse as sp

    data = {"a": np.arange(12.0).reshape(3, 4), "f": np.asfortranarray(np.arange(6).reshape(2, 3)),
            "s": np.float32(2.5), "l": [1, "two", (3.0, None)], "set": {1, 2}, "b": b"\x00\x01",
            "J": sp.csc_matrix(np.eye(3)), "obj": np.array(["x", None], dtype=object)}
    for protocol in (0, 2, 4, 5):
        p = tmp_path / f"p{protocol}.pkl"
        p.write_bytes(pickle.dumps(data, protocol=protocol))
        out = load_pickle(p)
        np.testing.assert_array_equal(out["a"], data["a"])
        np.testing.assert_array_equal(out["f"], data["f"])
        assert out["s"] == np.float32(2.5) and out["l"] == [1, "two", (3.0, None)] and out["set"] == {1, 2}
        assert out["b"] == b"\x00\x01" and (out["J"] != data["J"]).nnz == 0 and out["obj"][1] is None


def _fake_chumpy_pickle(protocol: int) -> bytes:
    """Pickle an object of class ``chumpy.ch.Ch`` (state {'x': array}) via temporary fake modules, then remove
    them: the bytes reference ``chumpy.ch Ch`` exactly as SMPL model files do."""
    chumpy = types.ModuleType("chumpy")
    ch = types.ModuleType("chumpy.ch")

    class Ch:
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch.Ch = Ch
    chumpy.ch = ch
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, ch
    try:
        shapedirs = Ch()
        shapedirs.__dict__.update({"x": np.arange(24.0).reshape(2, 3, 4), "_dirty_vars": set()})
        posedirs = Ch()
        posedirs.__dict__.update({"x": np.ones((2, 2)), "a": None})
        model = {"shapedirs": shapedirs, "posedirs": posedirs, "f": np.array([[0, 1, 2]], dtype=np.uint32),
                 "nested": [shapedirs]}
        return pickle.dumps(model, protocol=protocol)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]


@pytest.mark.parametrize("protocol", [0, 2])
def test_chumpy_objects_become_arrays_without_chumpy(tmp_path: Path, protocol):
    raw = _fake_chumpy_pickle(protocol)
    assert b"chumpy.ch" in raw
    with pytest.raises(ModuleNotFoundError):
        import chumpy  # noqa: F401  (the real package is not installed here)
    p = tmp_path / "SMPL_NEUTRAL.pkl"
    p.write_bytes(raw)
    out = load_pickle(p)
    assert isinstance(out["shapedirs"], np.ndarray) and out["shapedirs"].shape == (2, 3, 4)
    np.testing.assert_array_equal(out["shapedirs"], np.arange(24.0).reshape(2, 3, 4))
    np.testing.assert_array_equal(out["posedirs"], np.ones((2, 2)))
    assert isinstance(out["nested"][0], np.ndarray)
    assert out["f"].dtype == np.uint32


def test_hand_written_python2_opcodes(tmp_path: Path):
    """A protocol-2 stream as Python 2 wrote SMPL files: copy_reg._reconstructor + chumpy class + BUILD."""
    arr = pickle.dumps(np.array([1.5, 2.5]), protocol=2)[2:-1]  # the array's opcodes without PROTO/STOP
    raw = (b"\x80\x02}q\x00U\x01vq\x01"  # PROTO 2, EMPTY_DICT, key 'v'
           b"ccopy_reg\n_reconstructor\nq\x02cchumpy.ch\nCh\nq\x03c__builtin__\nobject\nq\x04N\x87q\x05Rq\x06"
           b"}q\x07U\x01xq\x08" + arr + b"sb" + b"s.")  # state {'x': array}, BUILD, SETITEM, STOP
    p = tmp_path / "py2.pkl"
    p.write_bytes(raw)
    out = load_pickle(p)
    np.testing.assert_array_equal(out["v"], [1.5, 2.5])


def test_joblib_files(tmp_path: Path):
    joblib = pytest.importorskip("joblib")
    data = {"poses": np.random.default_rng(0).normal(size=(50, 63)).astype(np.float32),
            "fortran": np.asfortranarray(np.arange(12.0).reshape(3, 4)), "name": "sub1_box_000",
            "objs": np.array([None, "a"], dtype=object)}
    for compress in (0, 3, ("gzip", 3), ("bz2", 3), ("xz", 3), ("lzma", 3)):
        p = tmp_path / f"seq_{compress}.p"
        joblib.dump({0: data}, p, compress=compress)
        out = load_pickle(p)[0]
        np.testing.assert_array_equal(out["poses"], data["poses"])
        np.testing.assert_array_equal(out["fortran"], data["fortran"])
        assert out["name"] == "sub1_box_000" and out["objs"][0] is None
    target = tmp_path / "pwned.txt"
    joblib.dump({"x": np.zeros(3), "e": _CreatesFile(target)}, tmp_path / "evil.joblib")
    with pytest.raises(UnsafePickleError, match="evil.joblib"):
        load_pickle(tmp_path / "evil.joblib")
    assert not target.exists()


def test_torch_weights_and_bad_files(tmp_path: Path):
    import torch

    p = tmp_path / "w.pt"
    torch.save({"layer.weight": torch.arange(6.0).reshape(2, 3), "step": 7}, p)
    out = load_torch(p)
    assert out["step"] == 7 and torch.equal(out["layer.weight"], torch.arange(6.0).reshape(2, 3))
    trunc = tmp_path / "t.pkl"
    trunc.write_bytes(pickle.dumps({"a": np.zeros(100)})[:40])
    with pytest.raises(InputError, match="truncated or corrupt"):
        load_pickle(trunc)
    with pytest.raises(InputError, match="not found"):
        load_pickle(tmp_path / "missing.pkl")
