"""The procedural walk-and-lift clip is physically plausible, and ``interprior demo`` runs its stages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from interprior import demo, procedural
from interprior.cli import app
from interprior.geometry import rotations as R


@pytest.fixture(scope="module")
def clip():
    return procedural.walk_and_lift()


def test_skeleton_is_the_intermimic_humanoid():
    emb = procedural.embodiment()
    assert emb.num_bodies == 52 and emb.body_names[0] == "Pelvis" and emb.body_names[17] == "L_Wrist"
    assert emb.parents[emb.body_names.index("L_Knee")] == emb.body_names.index("L_Hip")
    off = emb.rest_offsets
    # β = 0 SMPL body table (embodiments.md §2.2, y-up) turned z-up: (x, y, z)_zup = (z, x, y)_yup
    np.testing.assert_allclose(off[emb.body_names.index("L_Knee")], [-0.0045, 0.0343, -0.3752], atol=1e-4)
    np.testing.assert_allclose(off[emb.body_names.index("L_Ankle")], [-0.0437, -0.0136, -0.3980], atol=1e-4)
    assert off[emb.body_names.index("L_Hip"), 1] > 0.05  # left is +y


def test_walk_then_lift(clip):
    seq, mesh, ev = clip
    idx = procedural.BODY_NAMES.index
    pos = seq.human.body_pos.astype(np.float64)
    T = seq.num_frames
    g = ev["grasp_frame"]
    # walks forward (+x) about 2-4 m, then stays
    assert 1.5 < pos[g, 0, 0] - pos[0, 0, 0] < 4.5
    # squats for the grasp: pelvis clearly lower than standing, head upright at the start and the end
    assert pos[g, 0, 2] < pos[0, 0, 2] - 0.2
    assert pos[0, idx("Head"), 2] > 1.4 and pos[-1, idx("Head"), 2] > 1.4
    # the box rests on the floor (lowest vertex at z = 0) and does not move before the grasp
    verts = R.quat_rotate(seq.object.quat[:g, None].astype(np.float64), mesh.vertices[None].astype(np.float64))
    low = (verts + seq.object.pos[:g, None])[..., 2].min(axis=1)
    np.testing.assert_allclose(low, 0.0, atol=1e-5)
    assert np.ptp(seq.object.pos[:g], axis=0).max() < 1e-6
    # after the grasp the box moves rigidly with the wrists: constant offset from their midpoint
    mid = (pos[:, idx("L_Wrist")] + pos[:, idx("R_Wrist")]) / 2
    rel = seq.object.pos[g:].astype(np.float64) - mid[g:]
    assert np.ptp(rel, axis=0).max() < 1e-5
    assert seq.object.pos[-1, 2] > 0.5  # lifted
    # the wrists are on the box's sides at the grasp: distance between them = box width + palms
    width = float(mesh.attrs["size"][1])
    assert np.linalg.norm((pos[g, idx("L_Wrist")] - pos[g, idx("R_Wrist")])[:2]) == pytest.approx(width + 0.07, abs=1e-3)
    assert T == pytest.approx(30 * (3.0 + 1.2 + 0.4 + 1.4 + 0.4), abs=1)


def test_stance_foot_does_not_slide(clip):
    """While walking, at every frame one ankle is planted: its horizontal speed is ~0."""
    seq, _, ev = clip
    idx = procedural.BODY_NAMES.index
    ankles = seq.human.body_pos[:, [idx("L_Ankle"), idx("R_Ankle")], :2].astype(np.float64)
    speed = np.linalg.norm(np.diff(ankles, axis=0), axis=-1) * 30.0  # (T-1, 2) m/s
    walking = slice(15, 80)
    assert np.all(speed[walking].min(axis=1) < 1e-4)
    assert np.median(speed[walking].max(axis=1)) > 1.0  # the other (swing) foot moves
    root_speed = np.linalg.norm(np.diff(seq.human.root_pos[walking, :2], axis=0), axis=-1) * 30
    assert 0.8 < np.median(root_speed) < 1.8  # a walking pace


def test_demo_runs_every_stage_and_is_extensible(tmp_path: Path):
    calls = []

    def stage_extra(ctx):
        calls.append(sorted(ctx.artifacts))
        return "extra ok"

    demo.stage_extra_for_test = stage_extra
    try:
        own = [s for s in demo.STAGES if s.startswith("interprior.demo:")]  # other areas test their stages
        cfg = demo.DemoConfig(out=str(tmp_path / "out"), stages=own + ["interprior.demo:stage_extra_for_test"])
        ctx = demo.run_demo(cfg)
    finally:
        del demo.stage_extra_for_test
    out = tmp_path / "out"
    assert (out / "reference.h5").stat().st_size > 10_000
    png = (out / "reference.png").read_bytes()
    assert png[:4] == b"\x89PNG" and len(png) > 20_000
    assert ctx.results["validate"] == {"ok": True, "errors": 0, "warnings": 0}
    assert calls == [["reference", "reference_png"]]  # later stages see earlier artifacts
    saved = json.loads((out / "demo_config.json").read_text())
    assert saved["stages"][-1] == "interprior.demo:stage_extra_for_test"
    assert json.loads((out / "demo_artifacts.json").read_text())["reference"].endswith("reference.h5")


def test_demo_cli(tmp_path: Path):
    r = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "d"), "--only", "stage_reference",
                                 "--only", "stage_validate", "--only", "stage_info"], env={"COLUMNS": "160"})
    assert r.exit_code == 0, r.output
    assert "valid" in r.output and "procedural" in r.output and (tmp_path / "d" / "reference.h5").exists()
    listing = CliRunner().invoke(app, ["demo", "--list"])
    assert listing.exit_code == 0 and "stage_show" in listing.output
