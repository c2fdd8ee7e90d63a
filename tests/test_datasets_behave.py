"""BEHAVE converter: the real 30 fps sequence (../shared/fixtures/behave) and a synthetic one with a gap."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from interprior.datasets import behave
from interprior.datasets.common import ConvertOptions, load_mesh, posed_vertices
from interprior.datasets.fixtures.behave import CAMERA_FROM_WORLD, CAMERA_OFFSET, write_behave

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES as NAMES
from interprior.errors import InputError
from interprior.geometry import rotations as R
from tests.conftest import fixture_path

FEET = [NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]
HEAD = NAMES.index("Head")


@pytest.fixture(scope="module")
def real():
    root = fixture_path("behave")
    fixture_path("behave", "sequences", "Date01_Sub01_backpack_back", "smpl_fit_all.npz")
    o = ConvertOptions()
    items = behave.discover(root, o)
    assert [i.key for i in items] == ["Date01_Sub01_backpack_back"]
    return root, behave.convert(items[0], o)


def test_real_sequence_is_upright_on_the_floor_and_complete(real):
    _, conv = real
    (seq,) = conv.sequences
    assert seq.num_frames == 1408 and seq.fps == 30.0  # every row kept, no gap in this capture
    bp = seq.human.body_pos.astype(np.float64)
    up = bp[:, HEAD] - bp[:, 0]
    tilt = np.degrees(np.arccos(up[:, 2] / np.linalg.norm(up, axis=1)))
    obj_z = seq.object.pos[:, 2]
    # The subject picks the backpack up from the floor three times; while standing (backpack above 0.5 m) the
    # pelvis->head axis is within 20° of +z on >= 95 % of frames, and on 85 % of all frames including the bends.
    assert (tilt[obj_z > 0.5] < 20).mean() >= 0.95
    assert (tilt < 20).mean() >= 0.85
    pelvis_up = R.quat_rotate(seq.human.body_quat[:, 0].astype(np.float64), np.array([0.0, 0.0, 1.0]))
    assert (np.degrees(np.arccos(pelvis_up[:, 2])) < 20).mean() >= 0.94
    lowest = bp[:, FEET, 2].min(axis=1)
    assert (np.abs(lowest) < 0.05).mean() > 0.75  # lowest foot within 5 cm of z = 0 on most frames
    assert np.linalg.norm(seq.object.pos - bp[:, 0], axis=1).max() < 1.5  # backpack stays with the person
    assert seq.meta.gender == "male" and seq.meta.object_id == "behave:backpack" and seq.meta.action == "back"
    assert seq.meta.extra["skeleton_kind"] == "mean_shape" and seq.meta.split == "train"
    np.testing.assert_allclose(seq.human.smpl_pose.shape, (1408, 52, 3))
    np.testing.assert_allclose(seq.human.betas[:3], [0.4681, 0.5981, 0.1501], atol=1e-4)


def test_real_object_vertices_identical_before_and_after(real):
    root, conv = real
    (seq,) = conv.sequences
    v, _ = load_mesh(root / "objects" / "backpack" / "backpack_f1000.ply")
    assert v.shape == (548, 3)
    np.testing.assert_allclose(v.mean(axis=0), [0.5598, 1.0290, 0.1500], atol=1e-4)
    o = np.load(root / "sequences" / "Date01_Sub01_backpack_back" / "object_fit_all.npz")
    np.testing.assert_allclose(o["angles"][0], [-1.9833, 0.1686, 0.0410], atol=1e-4)
    rot = R.axis_angle_to_matrix(o["angles"])
    cam = np.einsum("tij,vj->tvi", rot, v - v.mean(axis=0)) + o["trans"][:, None]  # BEHAVE's own formula
    G = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # y-down camera -> z-up
    before = cam @ G.T + np.array([0.0, 0.0, seq.meta.extra["floor_shift_m"]])
    after = posed_vertices(conv.objects["behave:backpack"], seq.object.pos.astype(np.float64),
                           seq.object.quat.astype(np.float64))  # fmt: skip
    assert np.abs(before - after).max() < 1e-5


def test_synthetic_gap_splits_and_ground_truth_recovered(tmp_path):
    gt = write_behave(tmp_path, gap=(25, 31))
    o = ConvertOptions()
    conv = behave.convert(behave.discover(tmp_path, o)[0], o)
    assert [s.num_frames for s in conv.sequences] == [25, 29]  # never resampled across the gap
    body_pos, body_quat = gt.bodies()
    world = gt.world_vertices()
    horizontal = (CAMERA_FROM_WORLD.T @ CAMERA_OFFSET)[:2]  # the camera origin is not the world origin
    for seq, (a, b) in zip(conv.sequences, [(0, 25), (31, 60)], strict=True):
        lowest = body_pos[a:b][:, FEET, 2].min(axis=1)
        shift = np.array([*horizontal, -(np.percentile(lowest, 5) - 0.02)])  # the documented joint floor rule
        assert np.abs(seq.human.body_pos - (body_pos[a:b] + shift)).max() < 1e-5
        assert np.max(R.quat_angle_between(seq.human.body_quat.astype(np.float64), body_quat[a:b])) < 1e-5
        after = posed_vertices(conv.objects[seq.meta.object_id], seq.object.pos.astype(np.float64),
                               seq.object.quat.astype(np.float64))  # fmt: skip
        assert np.abs(after - (world[a:b] + shift)).max() < 1e-5
        np.testing.assert_allclose(seq.human.smpl_pose[:, 1:], gt.pose[a:b, 1:], atol=1e-6)  # hands kept as is
        assert seq.meta.gender == "female" and seq.meta.extra["start_time_s"] == pytest.approx(3.0 + a / 30, abs=1e-3)


def _copy_seq(tmp_path, edit):
    write_behave(tmp_path / "src", gap=None)
    seq = tmp_path / "src" / "sequences" / "Date02_Sub06_boxsmall_hand"
    edit(seq)
    return tmp_path / "src"


@pytest.mark.parametrize("case", ["truncated", "missing_key", "times", "mismatch", "nan", "mesh", "dtype"])
def test_bad_inputs(tmp_path, case):
    def edit(seq: Path):
        h = dict(np.load(seq / "smpl_fit_all.npz"))
        if case == "truncated":
            data = (seq / "object_fit_all.npz").read_bytes()
            (seq / "object_fit_all.npz").write_bytes(data[: len(data) // 2])
            return
        if case == "mesh":
            shutil.rmtree(seq.parents[1] / "objects")
            return
        if case == "missing_key":
            del h["trans"]
        elif case == "times":
            h["frame_times"] = h["frame_times"][::-1].copy()
        elif case == "mismatch":
            o = dict(np.load(seq / "object_fit_all.npz"))
            o["frame_times"] = np.roll(o["frame_times"], 1)
            np.savez(seq / "object_fit_all.npz", **o)
        elif case == "nan":
            h["poses"][4, 70] = np.inf
        elif case == "dtype":
            h["poses"] = h["poses"].astype(str)
        np.savez(seq / "smpl_fit_all.npz", **h)

    src = _copy_seq(tmp_path, edit)
    o = ConvertOptions()
    with pytest.raises(InputError) as exc:
        behave.convert(behave.discover(src, o)[0], o)
    e = exc.value
    assert e.path and ("fit_all.npz" in e.path or "objects" in e.path or "Date02" in e.path)
    assert e.field or case == "truncated"


def test_split_json_and_filter(tmp_path):
    write_behave(tmp_path, gap=None)
    (tmp_path / "split.json").write_text(json.dumps({"train": [], "test": ["Date02_Sub06_boxsmall_hand"]}))
    assert behave.discover(tmp_path, ConvertOptions(split="train")) == []
    (item,) = behave.discover(tmp_path, ConvertOptions(split="test"))
    assert item.info["split"] == "test" and item.info["split_rule"] == "split.json"


@pytest.mark.slow  # ~85 MB synthetic model file + LBS: 5-20 s
def test_with_body_model_files_uses_subject_skeleton_and_vertex_floor(tmp_path):
    """Synthetic official-layout SMPL-H files: the subject skeleton J(β) is used and the floor is the lowest body
    vertex or object point over all frames (checked on vertices recomputed from the converted parameters)."""
    from interprior.body_models import BodyModel, smpl_to_humanoid_bodies, write_synthetic_model

    models = tmp_path / "models"
    write_synthetic_model(models, "smplh", "female")
    write_behave(tmp_path / "src", gap=None, num_frames=30)
    o = ConvertOptions(body_models_dir=str(models))
    conv = behave.convert(behave.discover(tmp_path / "src", o)[0], o)
    (seq,) = conv.sequences
    assert seq.meta.extra["skeleton_kind"] == "model"
    assert seq.meta.extra["floor_rule"] == "vertices_min_all_frames+object"
    bm = BodyModel.load("smplh", "female", models, num_betas=10, flat_hand_mean=True)
    pose, trans = seq.human.smpl_pose.astype(np.float64), seq.human.smpl_trans.astype(np.float64)
    verts, _ = bm.vertices(pose, trans, seq.human.betas, pose_correctives=False)
    obj = posed_vertices(conv.objects[seq.meta.object_id], seq.object.pos.astype(np.float64),
                         seq.object.quat.astype(np.float64))  # fmt: skip
    assert abs(min(verts[..., 2].min(), obj[..., 2].min())) < 1e-4  # floor exactly at the lowest point
    body_pos, _ = smpl_to_humanoid_bodies(pose, trans, seq.human.betas, body_model=bm)
    assert np.abs(body_pos - seq.human.body_pos).max() < 1e-4  # bodies = the model's joints of the kept params


def test_full_scan_shipped_and_posed_with_the_simplified_centre(tmp_path):
    gt = write_behave(tmp_path, gap=None, num_frames=20, full_mesh=True)
    o = ConvertOptions()
    conv = behave.convert(behave.discover(tmp_path, o)[0], o)
    (seq,) = conv.sequences
    mesh = conv.objects[seq.meta.object_id]
    assert mesh.source.endswith("boxsmall.obj") and len(mesh.vertices) == len(gt.mesh_vertices)
    assert np.abs(mesh.vertices.mean(axis=0)).max() < 1e-6
    body_pos, _ = gt.bodies()
    lowest = body_pos[:, FEET, 2].min(axis=1)
    shift = np.array([*(CAMERA_FROM_WORLD.T @ CAMERA_OFFSET)[:2], -(np.percentile(lowest, 5) - 0.02)])
    after = posed_vertices(mesh, seq.object.pos.astype(np.float64), seq.object.quat.astype(np.float64))
    assert np.abs(after - (gt.world_vertices() + shift)).max() < 1e-5


def test_frame_times_parse_and_malformed_rows_are_named(tmp_path):
    from interprior.datasets.behave import frame_seconds

    src = tmp_path / "Date01_Sub01_x" / "object_fit_all.npz"
    ok = np.array(["t0003.033", "t0003.067", "t0010.000"])
    np.testing.assert_allclose(frame_seconds(ok, src), [3.033, 3.067, 10.0])
    for bad, row in ((["t0003.033", "3.067", "t0004.000"], 1), (["t0001.0\nt0002.0", "t0003.0"], 0),
                     (["t0001.000", "t0002.000x"], 1)):
        with pytest.raises(InputError, match=f"frame_times.*row {row}: malformed"):
            frame_seconds(np.array(bad), src)
    with pytest.raises(InputError, match="not increasing at row 2"):
        frame_seconds(np.array(["t0001.000", "t0002.000", "t0002.000"]), src)


def test_fixed_width_frame_times_equal_float_of_the_digits():
    """The character-code parser of one-width rows gives exactly ``float()`` of the digits (and the regex path's
    result); rows of mixed width or with other characters fall back to the regex path."""
    from interprior.datasets.behave import _fixed_width_seconds, _regex_seconds

    g = np.random.default_rng(2)
    ms = np.sort(g.choice(10**7, size=5000, replace=False))
    rows = np.array([f"t{m // 1000:04d}.{m % 1000:03d}" for m in ms])
    fast = _fixed_width_seconds(rows)
    np.testing.assert_array_equal(fast, [float(r[1:]) for r in rows])
    np.testing.assert_array_equal(fast, _regex_seconds(rows, Path("x.npz"), "frame_times"))
    assert fast[0] == float(rows[0][1:]) and fast.dtype == np.float64
    for other in (["t1.5", "t10.25"], ["t0001.000", "x0002.000"], ["t0001.000", "t00020.00"], ["t0001.0a0"]):
        assert _fixed_width_seconds(np.array(other)) is None
    np.testing.assert_array_equal(behave.frame_seconds(np.array(["t1.5", "t10.25"]), Path("x.npz")), [1.5, 10.25])
