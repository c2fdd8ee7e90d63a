"""Body models: FK kernel, mean-shape fallback, synthetic official-format files vs smplx, world transform."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

from interprior.body_models import (
    BodyModel,
    MeanShapeWarning,
    apply_world_transform,
    forward_kinematics,
    is_synthetic,
    write_synthetic_model,
)
from interprior.body_models import skeleton as sk
from interprior.errors import InputError
from interprior.geometry.rotations import axis_angle_to_matrix, quat_angle_between, quat_to_matrix

torch = pytest.importorskip("torch")
smplx = pytest.importorskip("smplx")


# ----------------------------------------------------------------------------------------------- FK kernel
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_fk_hand_computed_chain(backend):
    # root rotated +90 deg about z at (1, 2, 3) + trans; child 1 m along x; grandchild rotated +90 about x
    rest = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 3.0], [2.0, 3.0, 3.0]])
    parents = [-1, 0, 1]
    aa = np.array([[[0, 0, np.pi / 2], [0, 0, 0], [np.pi / 2, 0, 0]]])
    joints, quat = forward_kinematics(aa, rest, parents, np.array([[0.5, 0, 0]]), backend=backend)
    np.testing.assert_allclose(joints[0, 0], [1.5, 2, 3], atol=1e-12)
    np.testing.assert_allclose(joints[0, 1], [1.5, 3, 3], atol=1e-12)  # x-offset rotated onto +y
    np.testing.assert_allclose(joints[0, 2], [0.5, 3, 3], atol=1e-12)  # y-offset rotated onto -x
    R2 = quat_to_matrix(quat[0, 2])
    np.testing.assert_allclose(R2, axis_angle_to_matrix(np.array([0, 0, np.pi / 2])) @ axis_angle_to_matrix(
        np.array([np.pi / 2, 0, 0])), atol=1e-12)


def test_fk_backends_agree_and_validate():
    rng = np.random.default_rng(0)
    rest = sk.MEAN_SHAPE_REST_JOINTS["smplx"]
    aa = rng.normal(0, 1.0, (50, 55, 3))
    aa[0] = 0.0
    aa[1, 3] = [1e-9, 0, 0]  # tiny angles
    aa[2, :, 0] = np.linspace(0, 4 * np.pi, 55)  # beyond 2 pi the kernel leaves its series branch
    tr = rng.normal(size=(50, 3))
    a = forward_kinematics(aa, rest, sk.SMPLX_PARENTS, tr, backend="numpy")
    b = forward_kinematics(aa, rest, sk.SMPLX_PARENTS, tr, backend="numba")
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    np.testing.assert_allclose(a[0][0], rest + tr[0], atol=1e-12)  # zero pose = rest skeleton + trans
    # bone lengths are preserved by any pose
    par = sk.SMPLX_PARENTS
    np.testing.assert_allclose(np.linalg.norm(a[0][:, 1:] - a[0][:, par[1:]], axis=-1),
                               np.broadcast_to(np.linalg.norm(rest[1:] - rest[par[1:]], axis=-1), (50, 54)),
                               atol=1e-12)
    f32 = forward_kinematics(aa.astype(np.float32), rest, par, tr, dtype=np.float32)
    assert f32[0].dtype == np.float32 and np.abs(f32[0] - a[0]).max() < 1e-5
    with pytest.raises(ValueError):
        forward_kinematics(aa[:, :54], rest, par)
    with pytest.raises(ValueError):
        forward_kinematics(aa[:, :3], rest[:3], [-1, 2, 0])  # parent after child


# ----------------------------------------------------------------------------------------------- mean shape
def test_mean_shape_fallback(monkeypatch):
    monkeypatch.delenv("INTERPRIOR_BODY_MODELS", raising=False)
    with pytest.warns(MeanShapeWarning):
        bm = BodyModel.load("smplh", "male")
    assert bm.skeleton_kind == "mean_shape" and bm.describe()["skeleton"] == "mean_shape"
    np.testing.assert_array_equal(bm.rest_joints(), sk.MEAN_SHAPE_REST_JOINTS["smplh"])
    T = 3
    j, q = bm.forward(np.zeros((T, 52, 3)), np.ones((T, 3)), None)
    np.testing.assert_allclose(j, np.broadcast_to(sk.MEAN_SHAPE_REST_JOINTS["smplh"] + 1.0, j.shape))
    np.testing.assert_allclose(q[..., 0], 1.0)
    with pytest.raises(InputError, match="model files"):
        bm.vertices(np.zeros((T, 52, 3)))
    with pytest.raises(InputError, match="expected"):
        bm.forward(np.zeros((T, 55, 3)))


def test_missing_gender_names_the_folder(synth_dir, tmp_path):
    with pytest.raises(InputError, match="no model file") as e:
        BodyModel.load("smplx", "male", synth_dir)  # only the female SMPL-X file exists
    assert str(synth_dir) in str(e.value)
    with pytest.raises(InputError, match="mean-shape"):  # an explicit folder without the type is an error too
        BodyModel.load("smplx", "male", tmp_path)


def test_amass_layout_without_hand_keys(synth_dir, tmp_path):
    """human_body_prior / AMASS ``smplh/<gender>/model.npz`` files carry no hand PCA or mean: hands are flat."""
    from interprior.body_models.model_files import read_model_arrays

    raw = read_model_arrays(synth_dir / "smplh" / "SMPLH_MALE.pkl")
    keep = {k: v for k, v in raw.items() if not k.startswith("hands_")}
    out = tmp_path / "smplh" / "male" / "model.npz"
    out.parent.mkdir(parents=True)
    np.savez(out, **keep)
    with pytest.warns(UserWarning, match="hands are flat"):
        bm = BodyModel.load("smplh", "male", tmp_path)
    ref = BodyModel.load("smplh", "male", synth_dir, flat_hand_mean=True)
    pose = np.random.default_rng(7).normal(0, 0.4, (3, 52, 3))
    np.testing.assert_allclose(bm.forward(pose)[0], ref.forward(pose)[0], atol=1e-12)
    with pytest.raises(InputError, match="PCA"):
        BodyModel.load("smplh", "male", tmp_path, use_pca=True)


# ----------------------------------------------------------------------------------------------- synthetic files
@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("body_models")
    write_synthetic_model(root, "smpl", "neutral", "pkl")
    write_synthetic_model(root, "smplh", "male", "pkl", num_shape_dirs=10)
    write_synthetic_model(root, "smplx", "female", "npz", num_shape_dirs=20)
    return root


OFFICIAL = {  # key: (shape, dtype kind) per model type, from the official releases
    "smpl": {"v_template": (6890, 3), "f": (13776, 3), "posedirs": (6890, 3, 207), "weights": (6890, 24),
             "kintree_table": (2, 24), "J_regressor": (24, 6890)},
    "smplh": {"v_template": (6890, 3), "f": (13776, 3), "posedirs": (6890, 3, 459), "weights": (6890, 52),
              "kintree_table": (2, 52), "hands_componentsl": (45, 45), "hands_meanr": (45,),
              "hands_coeffsl": (1554, 45)},
    "smplx": {"v_template": (10475, 3), "f": (20908, 3), "posedirs": (10475, 3, 486), "weights": (10475, 55),
              "kintree_table": (2, 55), "J_regressor": (55, 10475), "hands_componentsr": (45, 45),
              "lmk_faces_idx": (51,), "lmk_bary_coords": (51, 3), "dynamic_lmk_faces_idx": (79, 17)},
}


def _smplx_joints(model, pose, betas, trans, model_type):
    T = pose.shape[0]

    def t(x):
        return torch.tensor(np.asarray(x).reshape(T, -1), dtype=torch.float32)

    kw = dict(global_orient=t(pose[:, 0]), betas=t(np.broadcast_to(betas, (T, betas.size))), transl=t(trans))
    if model_type == "smpl":
        kw["body_pose"] = t(pose[:, 1:24])
    else:
        kw["body_pose"] = t(pose[:, 1:22])
        h = 22 if model_type == "smplh" else 25
        kw.update(left_hand_pose=t(pose[:, h:h + 15]), right_hand_pose=t(pose[:, h + 15:h + 30]))
    if model_type == "smplx":
        kw.update(jaw_pose=t(pose[:, 22]), leye_pose=t(pose[:, 23]), reye_pose=t(pose[:, 24]),
                  expression=torch.zeros(T, 10))
    with torch.no_grad():
        out = model(**kw)
    return out.joints.numpy(), out.vertices.numpy()


@pytest.mark.parametrize("model_type,gender,ext", [("smpl", "neutral", "pkl"), ("smplh", "male", "pkl"),
                                                   ("smplx", "female", "npz")])
def test_synthetic_file_loads_in_smplx_and_fk_matches(synth_dir, model_type, gender, ext):
    path = synth_dir / model_type / f"{model_type.upper()}_{gender.upper()}.{ext}"
    assert is_synthetic(path)
    from interprior.body_models.model_files import read_model_arrays

    raw = read_model_arrays(path)
    for key, shape in OFFICIAL[model_type].items():
        assert raw[key].shape == shape, key
    assert raw["kintree_table"][0, 0] == 4294967295 and raw["v_template"].dtype == np.float64
    nj = len(sk.JOINT_NAMES[model_type])
    np.testing.assert_allclose(raw["J_regressor"] @ raw["v_template"], sk.MEAN_SHAPE_REST_JOINTS[model_type],
                               atol=1e-9)  # built around the mean-shape skeleton
    np.testing.assert_allclose(raw["weights"].sum(1), 1.0, atol=1e-12)

    model = smplx.create(str(synth_dir), model_type=model_type, gender=gender, ext=ext, num_betas=10,
                         use_pca=False, flat_hand_mean=False)
    bm = BodyModel.load(model_type, gender, synth_dir, num_betas=10)
    assert bm.skeleton_kind == "model" and bm.source == path
    rng = np.random.default_rng(1)
    T = 6
    pose = rng.normal(0, 0.5, (T, nj, 3))
    betas = rng.normal(0, 1.5, 10)
    trans = rng.normal(0, 1, (T, 3))
    ref_j, ref_v = _smplx_joints(model, pose, betas, trans, model_type)
    joints, quats = bm.forward(pose, trans, betas)
    assert np.abs(joints - ref_j[:, :nj]).max() < 1e-5  # smplx adds the mean hand; so does BodyModel
    for backend in ("cpu", "torch"):  # the exact float32 corrective path (bf16: tests/test_body_models_lbs.py)
        verts, vj = bm.vertices(pose, trans, betas, backend=backend, chunk=4, corrective_precision="fp32")
        assert np.abs(verts - ref_v).max() < 1e-5 and np.abs(vj - ref_j[:, :nj]).max() < 1e-5, backend
    if model_type != "smpl":  # zero hands (as in OMOMO): the identity joints drop out of the corrective GEMM
        pz = pose.copy()
        pz[:, 22 if model_type == "smplh" else 25:] = 0.0
        ref_jz, ref_vz = _smplx_joints(model, pz, betas, trans, model_type)
        vz, _ = bm.vertices(pz, trans, betas, corrective_precision="fp32")
        assert np.abs(vz - ref_vz).max() < 1e-5
    nocorr, _ = bm.vertices(pose, trans, betas, pose_correctives=False)
    assert 1e-4 < np.abs(nocorr - ref_v).max() < 0.05  # correctives are small but present
    # betas really move the skeleton (so the comparison is not trivially at beta = 0)
    assert np.abs(bm.rest_joints(betas) - bm.rest_joints(None)).max() > 0.01


def test_hand_pca_and_flat_mean_match_smplx(synth_dir):
    model = smplx.create(str(synth_dir), model_type="smplh", gender="male", ext="pkl", num_betas=10, use_pca=True,
                         num_pca_comps=12, flat_hand_mean=True)
    bm = BodyModel.load("smplh", "male", synth_dir, num_betas=10, use_pca=True, num_pca_comps=12,
                        flat_hand_mean=True)
    rng = np.random.default_rng(2)
    T = 4
    go, body = rng.normal(0, 0.3, (T, 3)), rng.normal(0, 0.3, (T, 63))
    lh, rh = rng.normal(0, 1, (T, 12)), rng.normal(0, 1, (T, 12))
    tt = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        ref = model(global_orient=tt(go), body_pose=tt(body), left_hand_pose=tt(lh), right_hand_pose=tt(rh),
                    betas=torch.zeros(T, 10)).joints.numpy()[:, :52]
    pose = bm.full_pose(go, body, lh, rh)
    assert pose.shape == (T, 52, 3)
    joints, _ = bm.forward(pose)
    assert np.abs(joints - ref).max() < 1e-5
    # a zero right hand (flat mean): its 15 joints are identity and drop out of the corrective GEMM, exactly
    with torch.no_grad():
        ref_v = model(global_orient=tt(go), body_pose=tt(body), left_hand_pose=tt(lh),
                      right_hand_pose=torch.zeros(T, 12), betas=torch.zeros(T, 10)).vertices.numpy()
    pz = bm.full_pose(go, body, lh, np.zeros((T, 12)))
    bm.vertices(pz[:1])  # builds the skinning cache
    _, basis = bm._skin.active(np.ones((1, 51 * 9), np.float32), 51)
    assert basis.shape[0] == 51 * 9  # all joints active -> the full basis
    verts, _ = bm.vertices(pz, corrective_precision="fp32")
    assert bm._skin._active["fp32"][1].shape[0] == (51 - 15) * 9
    assert np.abs(verts - ref_v).max() < 1e-5


def test_chumpy_pickle_loads_without_chumpy(tmp_path):
    import sys

    assert "chumpy" not in sys.modules
    path = write_synthetic_model(tmp_path, "smpl", "male", "pkl", chumpy_style=True)
    assert b"chumpy.ch" in path.read_bytes()[:20000] or b"chumpy" in path.read_bytes()
    with pytest.raises(ModuleNotFoundError):  # plain smplx cannot read it without chumpy
        smplx.create(str(tmp_path), model_type="smpl", gender="male")
    bm = BodyModel.load("smpl", "male", tmp_path)
    assert bm.arrays.shapedirs.shape == (6890, 3, 10) and "chumpy" not in sys.modules
    clean = write_synthetic_model(tmp_path / "clean", "smpl", "male", "pkl")
    bm2 = BodyModel.load("smpl", "male", clean.parent.parent)
    b = np.linspace(-1, 1, 10)
    np.testing.assert_allclose(bm.rest_joints(b), bm2.rest_joints(b), atol=1e-12)


def test_malicious_pickle_is_refused(tmp_path):
    import os

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    p = tmp_path / "smpl" / "SMPL_NEUTRAL.pkl"
    p.parent.mkdir()
    p.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(InputError):
        BodyModel.load("smpl", "neutral", tmp_path)


def test_env_var_folder(synth_dir, monkeypatch):
    monkeypatch.setenv("INTERPRIOR_BODY_MODELS", str(synth_dir))
    assert BodyModel.load("smpl", "neutral").skeleton_kind == "model"


# ----------------------------------------------------------------------------------------------- world transform
def test_apply_world_transform_matches_transformed_fk(synth_dir):
    bm = BodyModel.load("smplx", "female", synth_dir, num_betas=10)
    rng = np.random.default_rng(3)
    T = 20
    pose = rng.normal(0, 0.6, (T, 55, 3))
    betas = rng.normal(0, 1.0, 10)
    trans = rng.normal(0, 1, (T, 3))
    G = axis_angle_to_matrix(rng.normal(size=3))
    d = rng.normal(size=3)
    p2, t2 = apply_world_transform(pose, trans, betas, G, d, body_model=bm)
    j1, q1 = bm.forward(pose, trans, betas)
    j2, q2 = bm.forward(p2, t2, betas)
    np.testing.assert_allclose(j2, j1 @ G.T + d, atol=1e-6)
    np.testing.assert_allclose(quat_to_matrix(q2), G @ quat_to_matrix(q1), atol=1e-6)
    np.testing.assert_array_equal(p2[:, 1:], pose[:, 1:])  # local rotations unchanged
    # rotating trans alone (ignoring J0) is wrong by (G - I) J0
    wrong = bm.forward(p2, trans @ G.T + d, betas)[0]
    assert np.abs(wrong - (j1 @ G.T + d)).max() > 0.05
    # BEHAVE y-down camera -> z-up: Rx(-90) (formats.md §7.1) on the mean shape
    Rx = axis_angle_to_matrix(np.array([-np.pi / 2, 0, 0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p3, t3 = apply_world_transform(pose[:, :52], trans, None, Rx, np.zeros(3), model_type="smplh")
    ms = sk.MEAN_SHAPE_REST_JOINTS["smplh"]
    a = forward_kinematics(pose[:, :52], ms, sk.SMPLH_PARENTS, trans)[0]
    b = forward_kinematics(p3, ms, sk.SMPLH_PARENTS, t3)[0]
    np.testing.assert_allclose(b, a @ Rx.T, atol=1e-6)
    with pytest.raises(ValueError):
        apply_world_transform(pose, trans, betas, -np.eye(3), d, body_model=bm)


def test_quat_outputs_are_unit(synth_dir):
    bm = BodyModel.load("smplx", "female", synth_dir, num_betas=10)
    _, q = bm.forward(np.random.default_rng(4).normal(0, 2, (10, 55, 3)))
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert quat_angle_between(q[:, 0], q[:, 0]).max() < 1e-6


@pytest.mark.parametrize("model_type,gender", [("smplh", "male"),
                                               pytest.param("smplx", "female", marks=pytest.mark.slow)])
def test_smplx_module_from_sanitised_arrays(synth_dir, tmp_path, model_type, gender):
    """``smplx_module()`` builds smplx from the safely-read arrays (no unpickling of user files by smplx)."""
    bm = BodyModel.load(model_type, gender, synth_dir, num_betas=10)
    model = bm.smplx_module(cache_dir=tmp_path)
    pose = np.random.default_rng(8).normal(0, 0.4, (2, bm.num_joints, 3))
    betas = np.linspace(-1, 1, 10)
    ref, _ = _smplx_joints(model, pose, betas, np.zeros((2, 3)), model_type)
    assert np.abs(bm.forward(pose, None, betas)[0] - ref[:, : bm.num_joints]).max() < 1e-5


def test_humanoid_bodies_from_model_files_equal_reordered_joints(synth_dir):
    from interprior.body_models import smpl_to_humanoid_bodies
    from interprior.geometry.rotations import quat_conjugate, quat_mul

    bm = BodyModel.load("smplx", "female", synth_dir, num_betas=10)
    rng = np.random.default_rng(9)
    pose, trans, betas = rng.normal(0, 1.5, (50, 55, 3)), rng.normal(size=(50, 3)), rng.normal(size=10)
    bp, bq = smpl_to_humanoid_bodies(pose, trans, betas, body_model=bm)
    j, q = bm.forward(pose, trans, betas)
    idx = sk.SMPLX_TO_INTERMIMIC
    np.testing.assert_allclose(bp, j[:, idx], atol=1e-12)
    u_inv = np.broadcast_to(quat_conjugate(sk.UPRIGHT_QUAT_WXYZ), (50, 52, 4))  # large angles: same sign too
    np.testing.assert_allclose(bq, quat_mul(q[:, idx], u_inv), atol=1e-12)


def test_vertex_path_without_numba_matches(synth_dir, monkeypatch):
    """The scipy/einsum skinning fallback (no numba) gives the same vertices as the fused kernel."""
    import interprior.body_models.lbs as lbs

    bm = BodyModel.load("smpl", "neutral", synth_dir)
    pose = np.random.default_rng(10).normal(0, 0.5, (4, 24, 3))
    pose[:, 10:] = 0.0  # identity joints: the reduced corrective basis on both paths
    fast = {p: bm.vertices(pose, chunk=3, corrective_precision=p)[0] for p in ("fp32", "bf16")}
    nocorr = bm.vertices(pose, chunk=3, pose_correctives=False)[0]
    monkeypatch.setattr(lbs, "_skin_kernel", lambda: None)
    for p in ("fp32", "bf16"):  # same GEMM output on both paths: the block-planar layout is undone correctly
        np.testing.assert_allclose(fast[p], bm.vertices(pose, chunk=3, corrective_precision=p)[0], atol=1e-6)
    np.testing.assert_allclose(nocorr, bm.vertices(pose, chunk=3, pose_correctives=False)[0], atol=1e-6)


def test_smplh_npz_16_betas(tmp_path):
    """AMASS-style SMPL-H npz with 16 shape components: all 16 betas are used (smplx would truncate to 10)."""
    from interprior.body_models.model_files import read_model_arrays

    path = write_synthetic_model(tmp_path, "smplh", "female", "npz")
    raw = read_model_arrays(path)
    assert raw["shapedirs"].shape == (6890, 3, 16)
    bm = BodyModel.load("smplh", "female", tmp_path, num_betas=16)
    betas = np.zeros(16)
    betas[12] = 3.0  # a component beyond the first 10
    expect = raw["J_regressor"] @ (raw["v_template"] + raw["shapedirs"] @ betas)
    np.testing.assert_allclose(bm.rest_joints(betas), expect, atol=1e-12)
    assert np.abs(expect - raw["J_regressor"] @ raw["v_template"]).max() > 1e-3
