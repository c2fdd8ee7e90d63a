"""``interprior convert ...`` end to end: real InterMimic files, exit codes, report, a missing body model."""

from __future__ import annotations

import json

import numpy as np
from interprior.datasets.fixtures.interact import write_interact
from typer.testing import CliRunner

from interprior.cli import app
from interprior.reference.io import open_reference
from tests.conftest import fixture_path

runner = CliRunner()


def test_convert_intermimic_real_files(tmp_path):
    src = fixture_path("intermimic", "OMOMO_new")
    out = tmp_path / "im.h5"
    res = runner.invoke(app, ["convert", "intermimic", str(src), "--out", str(out), "--canonicalize-heading"])
    assert res.exit_code == 0, res.output
    with open_reference(out) as ref:
        assert sorted(ref.sequence_ids) == ["intermimic:OMOMO_new:sub2_largetable_000",
                                            "intermimic:OMOMO_new:sub2_woodchair_010"]
        assert set(ref.objects) == {"intermimic:largetable", "intermimic:woodchair"}
        seq = ref.read_sequence("intermimic:OMOMO_new:sub2_largetable_000")
        np.testing.assert_allclose(seq.human.root_pos[0, :2], 0, atol=1e-5)
    from interprior.reference.validate import validate_file

    report = validate_file(out)
    assert report.ok, report.errors
    # a rerun skips everything and still exits 0
    res = runner.invoke(app, ["convert", "intermimic", str(src), "--out", str(out), "--canonicalize-heading"])
    assert res.exit_code == 0 and "2 already done" in res.output.replace("\n", " ")


def test_one_bad_sequence_exit_code_and_report(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=3, num_frames=20)
    bad = sorted((tmp_path / "behave" / "sequences").iterdir())[1]
    (bad / "object.npz").write_bytes(b"PK\x03\x04 truncated")
    out = tmp_path / "c.h5"
    res = runner.invoke(app, ["convert", "interact", str(tmp_path / "behave"), "--out", str(out), "--jobs", "1"])
    assert res.exit_code == 1
    rep = json.loads((tmp_path / "c.h5.report.json").read_text())
    assert rep["counts"] == {"done": 2, "skipped": 0, "failed": 1}
    (fail,) = rep["failures"]
    assert fail["file"].endswith("object.npz") and "corrupt" in fail["reason"]
    with open_reference(out) as ref:
        assert len(ref.sequence_ids) == 2  # the good sequences are all there


def test_missing_body_model_is_a_clear_error(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=1, num_frames=10)
    empty = tmp_path / "models"
    (empty / "smplh").mkdir(parents=True)
    (empty / "smplh" / "SMPLH_FEMALE.npz").write_bytes(b"only the other gender is here")
    out = tmp_path / "c.h5"
    res = runner.invoke(app, ["convert", "interact", str(tmp_path / "behave"), "--out", str(out),
                              "--body-models", str(empty)])
    assert res.exit_code == 1
    (fail,) = json.loads((tmp_path / "c.h5.report.json").read_text())["failures"]
    assert "smplh" in (fail["field"] or "") and str(empty) in fail["file"]
    assert not out.exists()


def test_bad_source_folder_exits_2(tmp_path):
    res = runner.invoke(app, ["convert", "behave", str(tmp_path), "--out", str(tmp_path / "x.h5")])
    assert res.exit_code == 2 and "sequences" in res.output


def test_corpora_of_different_sources_merge_and_validate(tmp_path):
    """All sources land on one embodiment with dataset-qualified object ids, so their corpora merge."""
    from interprior.datasets.cli import convert_dataset
    from interprior.datasets.fixtures.omomo import write_omomo

    from interprior.reference.io import merge_references
    from interprior.reference.validate import validate_file

    write_interact(tmp_path / "ia", "omomo", num_sequences=1, num_frames=20)
    write_omomo(tmp_path / "om", num_train=1, num_test=0, num_frames=20, with_mop=False)
    a = convert_dataset("interact", tmp_path / "ia" / "omomo", tmp_path / "a.h5", progress=False)
    b = convert_dataset("omomo", tmp_path / "om", tmp_path / "b.h5", jobs=2, progress=False)
    assert a.ok and b.ok
    merge_references([tmp_path / "a.h5", tmp_path / "b.h5"], tmp_path / "all.h5")
    with open_reference(tmp_path / "all.h5") as ref:
        assert len(ref.sequence_ids) == 2 and list(ref.embodiments) == ["smplx_humanoid"]
        # OMOMO's raw mesh is scaled by obj_scale = 1.25 (the fixture's quirk), hence its scale-qualified id
        assert set(ref.objects) == {"interact_omomo:boxmedium", "omomo:largebox@scale1.25"}
    assert validate_file(tmp_path / "all.h5").ok


def test_demo_stage_round_trips_the_procedural_clip(tmp_path):
    from interprior.datasets.demo import stage_convert
    from rich.console import Console

    from interprior import demo

    assert "interprior.datasets.demo:stage_convert" in demo.STAGES
    ctx = demo.DemoContext(config=demo.DemoConfig(out=str(tmp_path)), out=tmp_path, console=Console(quiet=True))
    msg = stage_convert(ctx)
    assert "frames" in msg and ctx.artifacts["converted_interact"].is_file()
    assert (tmp_path / "interact_source" / "behave" / "sequences" / "Date01_Sub01_demo_lift" / "human.npz").is_file()
    res = ctx.results["convert"]
    assert res["max_body_error_m"] < 1e-4 and res["max_object_error_m"] < 1e-4 and res["frames"] > 100
