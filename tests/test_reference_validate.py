"""The validator catches each seeded defect, and only that one; the CLI exits 1 on errors."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from interprior.cli import app
from interprior.procedural import demo_corpus
from interprior.reference import io
from interprior.reference.validate import ValidationConfig, validate_file

SID = "procedural_walk_lift_000"


@pytest.fixture()
def clean(tmp_path: Path) -> Path:
    return io.write_corpus(tmp_path / "clean.h5", demo_corpus(1))


def _edit(path: Path, fn) -> Path:
    with h5py.File(path, "r+") as h5:
        fn(h5, h5[f"sequences/{SID}"])
    return path


def _set(g, name, fn):
    data = g[name][()]
    g[name][...] = fn(data)


def _failed(path: Path, **kw) -> dict[str, list[str]]:
    rep = validate_file(path, **kw)
    out: dict[str, list[str]] = {}
    for s in rep.sequences:
        for i in s.errors:
            out.setdefault(i.check, []).append(i.field)
    for i in rep.file_issues:
        if i.level == "error":
            out.setdefault("file", []).append(i.field)
    return out


def test_clean_file_passes_every_check(clean: Path):
    rep = validate_file(clean, strict=True)
    assert rep.ok, rep.to_dict()
    s = rep.sequences[0]
    assert set(s.checks.values()) == {"ok"} and len(s.checks) == 10
    assert s.stats["velocity_rel_residual:human/body_lin_vel"] < 1e-3
    assert 0.01 < s.stats["human_min_z"] < 0.05  # the lowest joint (a toe) sits just above the floor
    assert s.stats["object_min_z"] == pytest.approx(0.0, abs=1e-4)  # the box rests on the floor


def test_nan(clean: Path):
    _edit(clean, lambda h5, g: _set(g, "human/body_pos", lambda a: np.where(np.arange(len(a))[:, None, None] == 7,
                                                                               np.nan, a)))
    failed = _failed(clean)
    assert failed["finite"] == ["human/body_pos"]
    msg = [i.message for i in validate_file(clean).sequences[0].errors if i.check == "finite"][0]
    assert "1 frame(s)" in msg and "first at frame 7" in msg


def test_non_unit_quaternion(clean: Path):
    def scale(a):
        a = a.copy()
        a[20:23, 5] *= 1.1
        return a

    _edit(clean, lambda h5, g: _set(g, "human/body_quat", scale))
    failed = _failed(clean)
    assert failed["unit_quat"] == ["human/body_quat"]
    assert validate_file(clean).sequences[0].stats["max_quat_norm_error:human/body_quat"] == pytest.approx(0.1, 1e-4)


def test_wrong_fps(clean: Path):
    """Data at 30 fps labelled 60 fps: fps differs from the file's, and velocities no longer match."""
    _edit(clean, lambda h5, g: g.attrs.__setitem__("fps", 60.0))
    failed = _failed(clean)
    assert failed["fps"] == ["fps"]
    assert set(failed["velocity"]) == {"human/body_lin_vel", "human/body_ang_vel", "object/lin_vel"}
    # finite differences at 60 fps are twice the stored velocities: relative residual |v - 2v| / |2v| = 0.5
    stats = validate_file(clean).sequences[0].stats
    assert stats["velocity_rel_residual:human/body_lin_vel"] == pytest.approx(0.5, abs=0.01)


def test_inconsistent_velocity(clean: Path):
    _edit(clean, lambda h5, g: _set(g, "object/lin_vel", lambda a: a * 3.0))
    failed = _failed(clean)
    assert failed == {"velocity": ["object/lin_vel"]}
    # stored 3v against the backward difference v: residual 2|v| / |v| = 2
    assert validate_file(clean).sequences[0].stats["velocity_rel_residual:object/lin_vel"] == pytest.approx(2.0, 0.01)


def test_truncated_file(clean: Path):
    data = clean.read_bytes()
    clean.write_bytes(data[: len(data) // 2])
    rep = validate_file(clean)
    assert not rep.ok and rep.file_issues[0].level == "error"
    assert "truncated" in rep.file_issues[0].message


def test_teleport_and_floor_penetration(clean: Path):
    def jump(a):
        a = a.copy()
        a[100:, 0] += 1.0  # 1 m in one frame = 30 m/s
        return a

    def sink(a):
        a = a.copy()
        a[..., 2] -= 0.5
        return a

    _edit(clean, lambda h5, g: _set(g, "object/pos", jump))
    failed = _failed(clean)
    assert failed["teleport"] == ["object/pos"] and "velocity" in failed  # stale object/lin_vel too
    msg = [i.message for i in validate_file(clean).sequences[0].errors if i.check == "teleport"][0]
    assert "between frames 99 and 100" in msg
    _edit(clean, lambda h5, g: _set(g, "human/body_pos", sink))
    assert "human/body_pos" in _failed(clean)["floor"]


def test_foot_skating_warning(tmp_path: Path):
    """Slide the whole body forward at 1 m/s extra: planted feet now skate (warning, error only if strict)."""
    c = demo_corpus(1)
    seq = c.sequences[SID]
    T = seq.num_frames
    drift = np.zeros((T, 1, 3), np.float32)
    drift[:, 0, 0] = np.arange(T) / 30.0
    from interprior.reference import schema as S

    seq.human = S.human_from_poses(seq.human.body_pos + drift, seq.human.body_quat, 30.0)
    path = io.write_corpus(tmp_path / "skate.h5", c)
    rep = validate_file(path)
    assert rep.ok  # warnings only
    s = rep.sequences[0]
    assert s.checks["foot_skating"] == "warning" and s.stats["foot_skate_ratio"] > 0.9
    assert not validate_file(path, strict=True).ok
    assert validate_file(path, config=ValidationConfig(foot_skate_speed=2.0)).sequences[0].checks[
        "foot_skating"] == "ok"


def test_shape_schema_and_embodiment_errors(clean: Path):
    _edit(clean, lambda h5, g: g.attrs.__setitem__("num_frames", 100))
    failed = _failed(clean)
    assert "human/body_pos" in failed["shape"] and "object/quat" in failed["shape"]

    def break_more(h5, g):
        g.attrs["num_frames"] = g["human/root_pos"].shape[0]
        del g["object/ang_vel"]
        g.attrs["embodiment"] = "nobody"
        del g["human/body_lin_vel"]
        g["human/body_lin_vel"] = np.zeros((g.attrs["num_frames"], 52, 3), np.int32)

    _edit(clean, break_more)
    rep = validate_file(clean)
    fields = {(i.check, i.field) for i in rep.sequences[0].errors}
    assert ("schema", "object/ang_vel") in fields and ("schema", "embodiment") in fields
    assert ("dtype", "human/body_lin_vel") in fields


def test_not_a_reference_and_newer_version(tmp_path: Path, clean: Path):
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5.attrs["format"] = "something"
    assert _failed(tmp_path / "other.h5") == {"file": ["format"]}
    _edit(clean, lambda h5, g: h5.attrs.__setitem__("format_version", 9))
    assert _failed(clean) == {"file": ["format_version"]}
    assert _failed(tmp_path / "missing.h5") == {"file": [""]}


def test_cli_validate_exit_codes_and_json(clean: Path, tmp_path: Path):
    runner = CliRunner()
    ok = runner.invoke(app, ["validate", str(clean), "--json", str(tmp_path / "r.json")])
    assert ok.exit_code == 0, ok.output
    assert "valid" in ok.output and "velocity" in ok.output and "foot_skating" in ok.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["ok"] and report["sequences"][0]["sequence_id"] == SID
    _edit(clean, lambda h5, g: _set(g, "object/quat", lambda a: a * 2))
    bad = runner.invoke(app, ["validate", str(clean)])
    assert bad.exit_code == 1
    assert "INVALID" in bad.output and "unit_quat" in bad.output


def test_cli_info_table(tmp_path: Path):
    path = io.write_corpus(tmp_path / "c.h5", demo_corpus(3))
    out = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert out.exit_code == 0, out.output
    s = json.loads(out.output)
    frames = sum(sq.num_frames for sq in demo_corpus(3).sequences.values())
    assert s["total"]["sequences"] == 3 and s["total"]["frames"] == frames
    assert s["total"]["hours"] == pytest.approx(frames / 30 / 3600)
    assert s["datasets"]["procedural"]["subjects"] == 1 and s["embodiments"]["smplx_humanoid"]["bodies"] == 52
    table = CliRunner().invoke(app, ["info", str(path)], env={"COLUMNS": "160"})
    assert table.exit_code == 0 and "procedural" in table.output and "total" in table.output
    missing = CliRunner().invoke(app, ["info", str(tmp_path / "nope.h5")])
    assert missing.exit_code == 2


def test_index_disagreeing_with_a_sequence_is_an_error(tmp_path: Path):
    """Readers spot-check the consolidated /index; the validator checks every sequence against it."""
    c = demo_corpus(6)
    path = io.write_corpus(tmp_path / "c.h5", c)
    assert not [i for i in validate_file(path).file_issues if i.check == "index"]
    with io.open_reference(path) as ref:
        ids = ref.sequence_ids
    sid = ids[1]  # not among the spot-checked sequences (first, thirds, last)
    with h5py.File(path, "r+") as h5:  # plain h5py keeps the root's index_key
        g = h5[f"sequences/{sid}/human"]
        data = g["body_pos"][()]
        del g["body_pos"]
        g.create_dataset("filler", data=np.zeros(1000))
        g.create_dataset("body_pos", data=data + 1.0)
    with io.open_reference(path) as ref:
        assert ref.has_index  # the readers' spot check does not see it ...
    issues = [i for i in validate_file(path).file_issues if i.check == "index"]
    assert len(issues) == 1 and issues[0].level == "error" and sid in issues[0].message  # ... the validator does
    io.consolidate_file(path)
    assert not [i for i in validate_file(path).file_issues if i.check == "index"]
    with h5py.File(path, "r+") as h5:
        h5.attrs["index_key"] = "something else"  # stale: not used
    issues = [i for i in validate_file(path).file_issues if i.check == "index"]
    assert len(issues) == 1 and issues[0].level == "warning"
