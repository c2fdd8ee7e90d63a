"""InterAct converter against synthetic unified files written as formats.md §4.2/§4.8 specifies."""

from __future__ import annotations

import numpy as np
import pytest
from interprior.datasets import interact
from interprior.datasets.assemble import hinge_to_local_quats, local_quats
from interprior.datasets.common import ConvertOptions, posed_vertices
from interprior.datasets.fixtures.interact import write_interact

from interprior.errors import InputError
from interprior.geometry import rotations as R


@pytest.mark.parametrize("dataset,joints", [("behave", 52), ("omomo", 55), ("neuraldome", 52)])
def test_recovers_ground_truth(tmp_path, dataset, joints):
    truth = write_interact(tmp_path, dataset, num_sequences=2, num_frames=40,
                           test_ids=("Date01_Sub01_boxmedium_000", "sub2_boxmedium_001"))  # fmt: skip
    h = np.load(next((tmp_path / dataset / "sequences").glob("*/human.npz")))
    assert h["poses"].shape == (40, 156) and h["gender"].shape == () and h["betas"].ndim == 1
    o = ConvertOptions()
    items = interact.discover(tmp_path / dataset, o)
    assert len(items) == 2
    for item in items:
        conv = interact.convert(item, o)
        (seq,) = conv.sequences
        sid = seq.sequence_id.split(":")[-1]
        gt = truth[sid]
        body_pos, body_quat = gt.bodies()
        assert np.abs(seq.human.body_pos - body_pos).max() < 1e-5  # y-up -> z-up, floor kept at 0
        assert np.max(R.quat_angle_between(seq.human.body_quat.astype(np.float64), body_quat)) < 1e-5
        # hinge angles (taken from the SMPL pose) = intrinsic XYZ Euler of the bodies' local rotations
        loc = hinge_to_local_quats(seq.human.dof_pos)
        assert np.max(R.quat_angle_between(loc, local_quats(body_quat))) < 1e-5
        world = posed_vertices(conv.objects[f"interact_{dataset}:boxmedium"], seq.object.pos.astype(np.float64),
                               seq.object.quat.astype(np.float64))  # fmt: skip
        assert np.abs(world - gt.world_vertices()).max() < 1e-5
        assert seq.human.smpl_pose.shape == (40, joints, 3)
        np.testing.assert_allclose(seq.human.smpl_pose, gt.pose, atol=1e-5)
        np.testing.assert_allclose(seq.human.smpl_trans, gt.trans, atol=1e-5)
        assert seq.meta.split == ("test" if sid in ("Date01_Sub01_boxmedium_000", "sub2_boxmedium_001") else "train")
        assert seq.meta.text.startswith("a person carries") and seq.meta.action.startswith("A person")
        assert seq.meta.extra["floor_rule"] == "source"


def test_split_filter_and_heading(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=3, num_frames=30, test_ids=("Date01_Sub02_boxmedium_001",))
    assert [i.key.split("/")[-1] for i in interact.discover(tmp_path / "behave", ConvertOptions(split="test"))] \
        == ["Date01_Sub02_boxmedium_001"]
    o = ConvertOptions(canonicalize_heading=True)
    seq = interact.convert(interact.discover(tmp_path / "behave", o)[0], o).sequences[0]
    assert abs(float(R.heading_angle(seq.human.body_quat[0, 0].astype(np.float64)))) < 1e-5
    np.testing.assert_allclose(seq.human.body_pos[0, 0, :2], 0, atol=1e-5)


@pytest.mark.parametrize("case,field", [("object", "name"), ("betas", "betas"), ("inf", "trans"),
                                        ("gender", "gender"), ("missing", "angles")])
def test_bad_inputs(tmp_path, case, field):
    write_interact(tmp_path, "behave", num_sequences=1, num_frames=20)
    seq = next((tmp_path / "behave" / "sequences").iterdir())
    h, o = dict(np.load(seq / "human.npz")), dict(np.load(seq / "object.npz"))
    if case == "object":
        o["name"] = np.array("unicorn")
    elif case == "betas":
        h["betas"] = np.zeros(16, np.float32)  # BEHAVE is SMPL-H with 10 betas
    elif case == "inf":
        o["trans"][3, 1] = np.inf
    elif case == "gender":
        h["gender"] = np.array("")
    elif case == "missing":
        del o["angles"]
    np.savez(seq / "human.npz", **h)
    np.savez(seq / "object.npz", **o)
    opts = ConvertOptions()
    with pytest.raises(InputError) as exc:
        interact.convert(interact.discover(tmp_path / "behave", opts)[0], opts)
    assert exc.value.field == field and exc.value.path.endswith(".npz")


def test_unknown_dataset_folder_refused(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=1, num_frames=10)
    (tmp_path / "behave").rename(tmp_path / "grab")
    with pytest.raises(InputError) as exc:
        interact.discover(tmp_path / "grab", ConvertOptions())
    assert "vtemp" in exc.value.reason


def test_split_without_an_official_list_is_refused(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=1, num_frames=10)  # no test_seq.txt
    with pytest.raises(InputError) as exc:
        interact.discover(tmp_path / "behave", ConvertOptions(split="test"))
    assert exc.value.field == "split"
    assert len(interact.discover(tmp_path / "behave", ConvertOptions())) == 1


def test_intercap_pca_hands_without_model_files_are_noted_and_left_at_rest(tmp_path):
    write_interact(tmp_path, "behave", num_sequences=1, num_frames=10)  # SMPL-X/10 layout is what InterCap uses
    (tmp_path / "behave").rename(tmp_path / "intercap")
    o = ConvertOptions()
    conv = interact.convert(interact.discover(tmp_path / "intercap", o)[0], o)
    (seq,) = conv.sequences
    assert seq.human.smpl_pose.shape == (10, 55, 3) and not np.any(seq.human.smpl_pose[:, 22:])
    assert any("PCA" in n for n in conv.notes) and seq.meta.extra["smpl_model"] == "smplx"
