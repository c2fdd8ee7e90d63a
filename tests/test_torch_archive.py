"""read_single_tensor: equal to torch.load(weights_only=True) for one saved tensor, None for anything else, and
never runs pickle code."""

import io
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from interprior.torch_archive import read_single_tensor

FIXTURES = Path(__file__).resolve().parents[1] / ".." / "shared" / "fixtures" / "intermimic"


def _saved(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _reference(data: bytes) -> np.ndarray:
    return torch.load(io.BytesIO(data), weights_only=True).detach().numpy()


def _rewritten(data: bytes, compression=zipfile.ZIP_STORED, replace=None) -> bytes:
    """The archive ``data`` written again member by member (``replace``: name suffix -> new bytes)."""
    src, out = zipfile.ZipFile(io.BytesIO(data)), io.BytesIO()
    with zipfile.ZipFile(out, "w", compression) as z:
        for info in src.infolist():
            body = next((v for k, v in (replace or {}).items() if info.filename.endswith(k)), None)
            z.writestr(info.filename, src.read(info) if body is None else body)
    return out.getvalue()


@pytest.mark.skipif(not FIXTURES.is_dir(), reason="../shared/fixtures/intermimic not present")
def test_real_intermimic_files_equal_torch_load():
    files = sorted(FIXTURES.glob("*/*.pt"))
    assert files
    for p in files:
        data = p.read_bytes()
        got, ref = read_single_tensor(data), _reference(data)
        assert got is not None, p
        assert got.dtype == ref.dtype and got.shape == ref.shape and got.flags.writeable and got.flags.c_contiguous
        np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("make", [
    lambda: torch.randn(7, 5),
    lambda: torch.randn(7, 5, requires_grad=True),
    lambda: torch.randn(4, 3, 2, dtype=torch.float64),
    lambda: torch.arange(10, dtype=torch.int64),
    lambda: torch.arange(12, dtype=torch.int32).reshape(3, 4).T,  # non-contiguous strides
    lambda: torch.randn(6, 4)[2:],  # a view with a storage offset (the whole storage is saved)
    lambda: torch.randn(6, 4)[:, 1],  # strided view
    lambda: torch.tensor(3.5),  # 0-d
    lambda: torch.zeros(0, 591),  # empty
    lambda: torch.randn(300, 591),  # > 255 and > 65535 elements: BININT2 / BININT in the pickle
])
def test_saved_tensors_equal_torch_load(make):
    data = _saved(make())
    got = read_single_tensor(data)
    ref = _reference(data)
    assert got is not None and got.dtype == ref.dtype and got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("obj", [
    {"a": torch.zeros(3)}, [torch.zeros(3)], (torch.zeros(2), torch.zeros(2)), torch.zeros(3, dtype=torch.float16),
    torch.zeros(3, dtype=torch.bool), 3, "text",
])
def test_anything_else_is_left_to_torch_load(obj):
    assert read_single_tensor(_saved(obj)) is None


class _Boom:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/interprior_torch_archive_pwned",))


def test_code_in_the_pickle_is_never_run():
    """A torch archive whose data.pkl calls os.system: refused (None) without calling anything."""
    marker = Path("/tmp/interprior_torch_archive_pwned")
    marker.unlink(missing_ok=True)
    bad = _rewritten(_saved(torch.zeros(3)), replace={"data.pkl": pickle.dumps(_Boom(), protocol=2)})
    assert read_single_tensor(bad) is None
    assert not marker.exists()


def test_truncated_compressed_and_big_endian_archives():
    good = _saved(torch.randn(20, 3))
    assert read_single_tensor(_rewritten(good)) is not None  # the rewrite itself keeps it readable
    for cut in (10, len(good) // 2, len(good) - 30):
        assert read_single_tensor(good[:cut]) is None
    assert read_single_tensor(_rewritten(good, zipfile.ZIP_DEFLATED)) is None
    assert read_single_tensor(_rewritten(good, replace={"byteorder": b"big"})) is None
    assert read_single_tensor(_rewritten(good, replace={"data/0": b"\0" * 12})) is None  # size != numel
    assert read_single_tensor(b"not a zip at all") is None


def test_intermimic_loader_uses_it_and_falls_back(tmp_path):
    """load_tensor: the fast path and torch.load give the same array; a non-plain archive still loads via torch."""
    from interprior.datasets.intermimic import load_tensor

    t = torch.randn(5, 591)
    p = tmp_path / "seq_box_000.pt"
    p.write_bytes(_saved(t))
    np.testing.assert_array_equal(load_tensor(p, p.read_bytes()), t.numpy())
    comp = tmp_path / "deflated.pt"
    comp.write_bytes(_rewritten(_saved(t), zipfile.ZIP_DEFLATED))
    assert read_single_tensor(comp.read_bytes()) is None
    np.testing.assert_array_equal(load_tensor(comp, comp.read_bytes()), t.numpy())
