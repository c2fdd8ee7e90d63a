"""In-memory corpus (contiguous arrays + start/length index), window sampling, torch Dataset, show."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from interprior.cli import app
from interprior.errors import InputError
from interprior.procedural import demo_corpus
from interprior.reference import io
from interprior.reference.dataset import InMemoryCorpus, WindowDataset


@pytest.fixture(scope="module")
def corpus_file(tmp_path_factory) -> Path:
    return io.write_corpus(tmp_path_factory.mktemp("ds") / "c.h5", demo_corpus(3, seed=1))


def test_in_memory_corpus_matches_file(corpus_file: Path):
    mem = InMemoryCorpus.from_file(corpus_file)
    with io.open_reference(corpus_file) as ref:
        ids = ref.sequence_ids
        lengths = [ref.num_frames(i) for i in ids]
        assert mem.sequence_ids == ids
        np.testing.assert_array_equal(mem.lengths, lengths)
        np.testing.assert_array_equal(mem.starts, np.concatenate([[0], np.cumsum(lengths)[:-1]]))
        assert mem.fields["human/body_pos"].shape == (sum(lengths), 52, 3)
        assert mem.fields["human/body_pos"].flags.c_contiguous
        for k, sid in enumerate(ids):
            seq = ref.read_sequence(sid)
            np.testing.assert_array_equal(mem.to_sequence(k).human.body_quat, seq.human.body_quat)
            w = mem.window(k, 17, 32)
            np.testing.assert_array_equal(w["object/pos"], seq.object.pos[17:49])
            assert np.shares_memory(w["human/body_pos"], mem.fields["human/body_pos"])  # zero-copy view
    assert mem.embodiment.name == "smplx_humanoid" and mem.fps == 30.0
    assert mem.nbytes == sum(a.nbytes for a in mem.fields.values())
    with pytest.raises(IndexError):
        mem.window(0, int(mem.lengths[0]) - 10, 32)
    only = InMemoryCorpus.from_file(corpus_file, sequence_ids=ids[1:], fields=("human/root_pos",))
    assert list(only.fields) == ["human/root_pos"] and len(only) == 2


def test_window_index_by_hand():
    mem = InMemoryCorpus(["a", "b", "c"], np.array([0, 10, 15]), np.array([10, 5, 3]),
                         {"x": np.arange(18.0)[:, None]}, [None] * 3)
    seq, start = mem.window_index(4, stride=2)
    # a: (10-4)//2+1 = 4 windows at 0,2,4,6; b: 1 window at 0; c (3 frames): none
    np.testing.assert_array_equal(seq, [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(start, [0, 2, 4, 6, 0])
    batch = mem.gather(seq, start, 4)
    np.testing.assert_array_equal(batch["x"][4, :, 0], [10, 11, 12, 13])
    np.testing.assert_array_equal(batch["x"][3, :, 0], [6, 7, 8, 9])
    sample = mem.sample_windows(1000, 4, np.random.default_rng(0))
    assert set(np.unique(sample["sequence_index"])) == {0, 1}  # c is too short
    rows = sample["x"][..., 0]
    assert np.all(np.diff(rows, axis=1) == 1)  # every window is consecutive frames of one sequence
    ends = mem.starts[sample["sequence_index"]] + mem.lengths[sample["sequence_index"]]
    assert np.all(rows[:, -1] < ends)
    # uniform over the 7 + 2 valid positions: sequence a drawn ~7/9 of the time
    assert abs(np.mean(sample["sequence_index"] == 0) - 7 / 9) < 0.05


def test_torch_window_dataset(corpus_file: Path):
    mem = InMemoryCorpus.from_file(corpus_file)
    ds = WindowDataset(mem, length=32, stride=8)
    assert isinstance(ds, torch.utils.data.Dataset)
    assert len(ds) == int(sum((n - 32) // 8 + 1 for n in mem.lengths))
    item = ds[5]
    assert item["human/body_quat"].shape == (32, 52, 4) and item["human/body_quat"].dtype == torch.float32
    k, t = int(item["sequence_index"]), int(item["start"])
    np.testing.assert_array_equal(item["object/quat"].numpy(), mem.window(k, t, 32)["object/quat"])
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)))
    assert batch["human/body_pos"].shape == (4, 32, 52, 3)


def test_mixed_embodiments_need_a_choice(tmp_path: Path):
    c = demo_corpus(2)
    second = list(c.sequences.values())[1]
    emb2 = c.embodiments["smplx_humanoid"]
    import dataclasses

    c.embodiments["other"] = dataclasses.replace(emb2, name="other")
    second.meta.embodiment = "other"
    path = io.write_corpus(tmp_path / "mixed.h5", c)
    with pytest.raises(InputError, match="several embodiments"):
        InMemoryCorpus.from_file(path)
    assert len(InMemoryCorpus.from_file(path, embodiment="other")) == 1


def test_show_writes_png(corpus_file: Path, tmp_path: Path):
    out = tmp_path / "seq.png"
    r = CliRunner().invoke(app, ["show", str(corpus_file), "procedural_walk_lift_001", "--out", str(out),
                                 "--panels", "3"])
    assert r.exit_code == 0, r.output
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 600 and height > 200
    import matplotlib.image

    img = matplotlib.image.imread(out)
    assert img[..., :3].std() > 0.05  # not a blank canvas
    bad = CliRunner().invoke(app, ["show", str(corpus_file), "nope", "--out", str(tmp_path / "x.png")])
    assert bad.exit_code == 2 and "no such sequence" in bad.output
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        mp4 = CliRunner().invoke(app, ["show", str(corpus_file), "procedural_walk_lift_001", "--out",
                                       str(tmp_path / "x.mp4")])
        assert mp4.exit_code == 2 and "imageio-ffmpeg" in mp4.output
