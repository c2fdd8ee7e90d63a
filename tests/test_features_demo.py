"""The demo's features stage: contact/* filled in place, picture written with contacts coloured."""

from __future__ import annotations

from pathlib import Path

from interprior import demo


def test_stage_features(tmp_path: Path):
    cfg = demo.DemoConfig(out=str(tmp_path / "out"),
                          stages=["interprior.demo:stage_reference", "interprior.features.demo:stage_features"])
    ctx = demo.run_demo(cfg)
    png = ctx.artifacts["features_png"]
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    r = ctx.results["features"]
    # the clip walks 3 s, grasps at frame 126 and lifts at 138 (interprior.procedural): the box is held only
    # after the grasp, and in most frames after the lift
    assert 120 <= r["first_held_frame"] <= 145
    assert r["object_held_frames"] >= 0.8 * (r["frames"] - 145)
    assert r["hand_contact_frames"] >= r["object_held_frames"] * 0.8
    assert r["ground_contact_frames"] > 0.5 * r["frames"]
    assert "features.demo:stage_features" in demo.STAGES[-1] or any("stage_features" in s for s in demo.STAGES)
