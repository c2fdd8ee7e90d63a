"""HODome converter against synthetic legacy JSON and ground npz files (formats.md §3.2, §3.3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from interprior.datasets import hodome
from interprior.datasets.common import ConvertOptions, posed_vertices
from interprior.datasets.fixtures.hodome import write_hodome_ground, write_hodome_legacy
from scipy.spatial.transform import Rotation, Slerp

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES as NAMES
from interprior.errors import InputError
from interprior.geometry import rotations as R

FEET = [NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]


def _one(root, layout):
    o = ConvertOptions()
    (item,) = [i for i in hodome.discover(root, o) if i.key.startswith(layout)]
    return hodome.convert(item, o)


def _world(conv, seq):
    return posed_vertices(conv.objects[seq.meta.object_id], seq.object.pos.astype(np.float64),
                          seq.object.quat.astype(np.float64))


def test_legacy_json_recovers_ground_truth_at_30fps(tmp_path):
    gt = write_hodome_legacy(tmp_path, num_frames=60)
    frame = json.loads(next((tmp_path / "mocap/subject01_baseball/smplh").glob("*.json")).read_text())
    assert len(frame["annots"][0]["poses"][0]) == 66 and len(frame["annots"][0]["handl"][0]) == 12
    conv = _one(tmp_path, "legacy")
    (seq,) = conv.sequences
    assert seq.num_frames == 30 and seq.fps == 30.0 and seq.meta.extra["source_fps"] == 60.0
    body_pos, body_quat = gt.bodies()
    lowest = body_pos[::2][:, FEET, 2].min(axis=1)
    shift = np.array([0.0, 0.0, -(np.percentile(lowest, 5) - 0.02)])  # the documented joint floor rule
    assert np.abs(seq.human.body_pos - (body_pos[::2] + shift)).max() < 1e-5  # Rh/Th about the origin handled
    assert np.max(R.quat_angle_between(seq.human.body_quat.astype(np.float64), body_quat[::2])) < 1e-5
    assert np.abs(_world(conv, seq) - (gt.world_vertices()[::2] + shift)).max() < 1e-5  # transposed 6D
    assert any("PCA" in n for n in conv.notes)


def test_missing_frame_is_slerped_longer_gap_splits(tmp_path):
    gt = write_hodome_legacy(tmp_path, num_frames=60, drop=(10,))
    (seq,) = _one(tmp_path, "legacy").sequences
    assert seq.num_frames == 30
    # target frame 5 (t = 10/60 s) lies halfway between source frames 9 and 11: an independent scipy slerp
    q = R.matrix_to_quat(np.stack([R.axis_angle_to_matrix(gt.pose[9, 0]), R.axis_angle_to_matrix(gt.pose[11, 0])]))
    mid = Slerp([0, 1], Rotation.from_quat(R.wxyz_to_xyzw(q)))(0.5).as_quat()
    got = R.axis_angle_to_quat(seq.human.smpl_pose[5, 0].astype(np.float64))
    assert float(R.quat_angle_between(got, R.xyzw_to_wxyz(mid))) < 1e-5
    np.testing.assert_allclose(seq.human.smpl_trans[5, :2], 0.5 * (gt.trans[9, :2] + gt.trans[11, :2]), atol=1e-5)

    write_hodome_legacy(tmp_path / "b", num_frames=60, drop=(20, 21, 22))
    conv = _one(tmp_path / "b", "legacy")
    assert len(conv.sequences) == 2 and any("segments" in n for n in conv.notes)


def test_ground_npz_recovers_ground_truth(tmp_path):
    gt = write_hodome_ground(tmp_path, num_frames=60)
    conv = _one(tmp_path, "ground")
    (seq,) = conv.sequences
    body_pos, body_quat = gt.bodies()
    assert np.abs(seq.human.body_pos - body_pos[::2]).max() < 1e-5
    assert np.max(R.quat_angle_between(seq.human.body_quat.astype(np.float64), body_quat[::2])) < 1e-5
    assert np.abs(_world(conv, seq) - gt.world_vertices()[::2]).max() < 1e-5
    np.testing.assert_allclose(seq.human.smpl_pose[:, 25:], gt.pose[::2, 25:], atol=1e-5)  # hands kept


def test_sixd_round_trip():
    m = R.axis_angle_to_matrix(np.random.default_rng(0).normal(size=(20, 3)))
    np.testing.assert_allclose(hodome.sixd_easymocap_to_matrix(hodome.matrix_to_sixd_easymocap(m)), m, atol=1e-12)


@pytest.mark.parametrize("case", ["corrupt", "missing", "length", "mesh"])
def test_bad_inputs(tmp_path, case):
    write_hodome_legacy(tmp_path, num_frames=12)
    hdir = tmp_path / "mocap/subject01_baseball/smplh"
    first = sorted(hdir.glob("*.json"))[3]
    if case == "corrupt":
        first.write_text(first.read_text()[:40])
    elif case == "missing":
        d = json.loads(first.read_text())
        del d["annots"][0]["Th"]
        first.write_text(json.dumps(d))
    elif case == "length":
        d = json.loads(first.read_text())
        d["annots"][0]["poses"] = [[0.0] * 72]
        first.write_text(json.dumps(d))
    elif case == "mesh":
        (tmp_path / "scaned_object/baseball/baseball_face1000.obj").unlink()
    with pytest.raises(InputError) as exc:
        _one(tmp_path, "legacy")
    assert exc.value.path
    if case in ("corrupt", "missing"):
        assert exc.value.path == str(first)
    if case == "missing":
        assert exc.value.field == "annots[0].Th"


@pytest.mark.slow  # an 85 MB synthetic SMPL-H file + LBS
def test_legacy_pca_hands_decoded_with_model_files(tmp_path):
    from interprior.body_models import BodyModel, write_synthetic_model

    write_synthetic_model(tmp_path / "models", "smplh", "neutral")
    write_hodome_legacy(tmp_path, num_frames=12)
    for f in (tmp_path / "mocap/subject01_baseball/smplh").glob("*.json"):
        d = json.loads(f.read_text())
        d["annots"][0]["handl"] = [[0.5] + [0.0] * 11]  # first PCA component of the left hand only
        f.write_text(json.dumps(d))
    o = ConvertOptions(body_models_dir=str(tmp_path / "models"))
    conv = hodome.convert(hodome.discover(tmp_path, o)[0], o)
    (seq,) = conv.sequences
    bm = BodyModel.load("smplh", "neutral", tmp_path / "models", num_betas=16)
    comp = bm.arrays.hands_components[0][0]  # (45,)
    np.testing.assert_allclose(seq.human.smpl_pose[:, 22:37].reshape(-1, 45), np.tile(0.5 * comp, (6, 1)), atol=1e-5)
    np.testing.assert_allclose(seq.human.smpl_pose[:, 37:], 0.0, atol=1e-7)
    assert any("PCA coefficients" in n for n in conv.notes) and seq.meta.extra["skeleton_kind"] == "model"


@pytest.mark.parametrize("case,field", [("missing", "transl"), ("rotation", "object_R"), ("betas", "betas")])
def test_ground_npz_bad_inputs(tmp_path, case, field):
    write_hodome_ground(tmp_path, num_frames=10)
    hp, op = tmp_path / "smplx" / "subject02_box.npz", tmp_path / "object" / "subject02_box.npz"
    h, o = dict(np.load(hp)), dict(np.load(op))
    if case == "missing":
        del h["transl"]
    elif case == "rotation":
        o["object_R"] = o["object_R"] * 2.0
    elif case == "betas":
        h["betas"] = np.zeros((1, 16), np.float32)
    np.savez(hp, **h)
    np.savez(op, **o)
    with pytest.raises(InputError) as exc:
        _one(tmp_path, "ground")
    assert exc.value.field == field


def test_regular_60fps_resampling_is_a_gather_equal_to_slerp():
    """On a regular 60 fps clock every 30 fps sample is a source frame: the shortcut returns those frames, and they
    are the rotations the slerp path gives (axis-angles may differ by 2 pi, the rotation does not)."""
    from interprior.datasets.common import lerp_at, resample_indices, slerp_at
    from interprior.datasets.hodome import _resample

    g = np.random.default_rng(3)
    T = 61
    secs = np.arange(T) / 60.0
    pose = g.normal(scale=1.5, size=(T, 52, 3))
    trans, otrans = g.normal(size=(T, 3)), g.normal(size=(T, 3))
    orot = R.quat_to_matrix(R.quat_normalize(g.normal(size=(T, 4))))
    p30, t30, r30, o30 = _resample(secs, pose, trans, orot, otrans)
    assert p30.shape == (31, 52, 3)
    np.testing.assert_array_equal(p30, pose[::2])
    _, left, w = resample_indices(secs, 30.0)
    q = slerp_at(R.axis_angle_to_quat(pose), left, w)
    assert np.max(R.quat_angle_between(R.axis_angle_to_quat(p30), q)) < 1e-9
    np.testing.assert_allclose(t30, lerp_at(trans, left, w), atol=1e-12)
    np.testing.assert_allclose(r30, orot[::2], atol=1e-12)
