"""OMOMO converter against synthetic raw files written exactly as formats.md §1.2/§1.6 (quirks included)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from interprior.datasets import omomo
from interprior.datasets.common import ConvertOptions, posed_vertices
from interprior.datasets.fixtures.omomo import write_omomo

from interprior.errors import InputError
from interprior.geometry import rotations as R


@pytest.fixture(scope="module")
def omomo_tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("omomo")
    truth = write_omomo(root, num_train=2, num_test=1, num_frames=45)
    return root, truth


def _convert_all(root, **opts):
    o = ConvertOptions(**opts)
    return [omomo.convert(it, o) for it in omomo.discover(Path(root), o)]


def test_files_have_the_documented_quirks(omomo_tree):
    from interprior.safe_load import load_pickle

    root, _ = omomo_tree
    data = load_pickle(root / "train_diffusion_manip_seq_joints24.p")  # the generated file is plain data
    seq = data[0]
    assert set(data) == {0, 1} and seq["obj_trans"].shape[1:] == (3, 1) and seq["betas"].shape == (1, 16)
    assert seq["obj_scale"].shape == (seq["trans"].shape[0],) and seq["obj_scale"][0] != 1.0
    v = np.loadtxt([ln[2:] for ln in (root / "captured_objects/largebox_cleaned_simplified.obj").read_text()
                    .splitlines() if ln.startswith("v ")])  # fmt: skip
    assert np.linalg.norm(v.mean(axis=0)) > 0.1  # neither centred ...
    assert abs(np.ptp(v[:, 0]) - 0.40) > 0.05  # ... nor metric


def test_recovers_ground_truth(omomo_tree):
    root, truth = omomo_tree
    results = _convert_all(root)
    assert len(results) == 4
    for conv in results:
        seq = conv.sequences[0]
        gt = truth[seq.meta.extra["seq_name"]]
        mesh = conv.objects[seq.meta.object_id]
        world = posed_vertices(mesh, seq.object.pos.astype(np.float64), seq.object.quat.astype(np.float64))
        assert np.abs(world - gt.world_vertices()).max() < 1e-5  # object vertices identical, before and after
        assert np.abs(mesh.vertices.mean(axis=0)).max() < 1e-6  # centred at the vertex centroid
        body_pos, body_quat = gt.bodies()
        assert np.abs(seq.human.body_pos - body_pos).max() < 1e-5
        assert np.max(R.quat_angle_between(seq.human.body_quat.astype(np.float64), body_quat)) < 1e-5
        np.testing.assert_allclose(seq.human.smpl_trans, gt.trans, atol=1e-5)
        np.testing.assert_allclose(seq.human.smpl_pose[:, :22], gt.pose[:, :22], atol=1e-5)
        assert abs(seq.meta.extra["floor_shift_m"]) < 1e-6 and seq.fps == 30.0
        assert seq.meta.extra["skeleton_kind"] == "omomo_rest_offsets"
        assert seq.meta.split == ("test" if seq.meta.subject in ("sub16", "sub17") else "train")
        assert seq.meta.embodiment == "smplx_humanoid" and seq.human.body_pos.shape[1] == 52
        if "mop" in seq.sequence_id:
            assert seq.meta.text is None and any("merged" in n for n in conv.notes)
        else:
            assert seq.meta.text == "The person lifts the largebox."


def test_heading_canonicalisation_keeps_the_interaction(omomo_tree):
    root, _ = omomo_tree
    plain = _convert_all(root, split="train")[0].sequences[0]
    canon = _convert_all(root, split="train", canonicalize_heading=True)[0].sequences[0]
    assert abs(float(R.heading_angle(canon.human.body_quat[0, 0].astype(np.float64)))) < 1e-5
    np.testing.assert_allclose(canon.human.body_pos[0, 0, :2], 0.0, atol=1e-5)
    # relative geometry (object in the pelvis frame) is unchanged
    def rel(s):
        return R.quat_rotate_inverse(s.human.body_quat[:, 0].astype(np.float64),
                                     (s.object.pos - s.human.body_pos[:, 0]).astype(np.float64))
    np.testing.assert_allclose(rel(canon), rel(plain), atol=1e-5)


def _tamper(root: Path, tmp_path: Path, fn) -> Path:
    import joblib

    from interprior.safe_load import load_pickle

    data = load_pickle(root / "train_diffusion_manip_seq_joints24.p")
    fn(data[0])
    out = tmp_path / "bad"
    (out / "captured_objects").mkdir(parents=True, exist_ok=True)
    for f in (root / "captured_objects").iterdir():
        (out / "captured_objects" / f.name).write_bytes(f.read_bytes())
    joblib.dump({0: data[0]}, out / "train_diffusion_manip_seq_joints24.p")
    return out


@pytest.mark.parametrize("case,field", [
    ("missing", "trans"), ("shape", "obj_trans"), ("nan", "pose_body"), ("object", "seq_name"),
    ("scale", "obj_scale"), ("gender", "gender"),
])  # fmt: skip
def test_bad_input_names_file_and_field(omomo_tree, tmp_path, case, field):
    root, _ = omomo_tree

    def edit(s):
        if case == "missing":
            del s["trans"]
        elif case == "shape":
            s["obj_trans"] = s["obj_trans"][:, :, 0]
        elif case == "nan":
            s["pose_body"][3, 5] = np.nan
        elif case == "object":
            s["seq_name"] = "sub1_spaceship_000"
        elif case == "scale":
            s["obj_scale"] = np.linspace(1.0, 1.5, len(s["obj_scale"]))
        elif case == "gender":
            s["gender"] = "robot"

    bad = _tamper(root, tmp_path, edit)
    with pytest.raises(InputError) as exc:
        _convert_all(bad, split="train")
    assert exc.value.path.endswith("train_diffusion_manip_seq_joints24.p")
    assert exc.value.field.endswith(field)


def test_missing_mesh_and_malicious_pickle(omomo_tree, tmp_path):
    root, _ = omomo_tree
    bad = _tamper(root, tmp_path, lambda s: None)
    (bad / "captured_objects" / "largebox_cleaned_simplified.obj").unlink()
    with pytest.raises(InputError) as exc:
        _convert_all(bad, split="train")
    assert "largebox_cleaned_simplified.obj" in exc.value.path

    pfile = bad / "train_diffusion_manip_seq_joints24.p"  # a truncated joblib file
    pfile.write_bytes(pfile.read_bytes()[: pfile.stat().st_size // 2])
    with pytest.raises(InputError) as exc:
        _convert_all(bad, split="train")
    assert exc.value.path == str(pfile)

    evil = tmp_path / "evil"
    evil.mkdir()
    marker = tmp_path / "pwned"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    (evil / "train_diffusion_manip_seq_joints24.p").write_bytes(pickle.dumps({0: Boom()}))
    with pytest.raises(InputError):
        _convert_all(evil, split="train")
    assert not marker.exists()
