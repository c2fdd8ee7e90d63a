"""The synthetic body-model generator: plausible closed human surface, exact official sizes, marked synthetic."""

from __future__ import annotations

import numpy as np
import pytest

from interprior.body_models import skeleton as sk
from interprior.body_models.synthetic import OFFICIAL_SIZES, SYNTHETIC_KEY, synthetic_arrays
from interprior.body_models.synthetic_mesh import build_mesh

trimesh = pytest.importorskip("trimesh")


@pytest.mark.parametrize("model_type,components", [("smpl", 1), ("smplh", 1), ("smplx", 3)])
def test_mesh_is_a_plausible_closed_human(model_type, components):
    V, F, _ = OFFICIAL_SIZES[model_type]
    v, f, w, Jr, _ = build_mesh(model_type, V, F)
    assert v.shape == (V, 3) and f.shape == (F, 3)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_winding_consistent
    parts = m.split(only_watertight=False)
    assert len(parts) == components  # SMPL-X: body + two eyeballs
    if model_type != "smplx":
        assert m.is_watertight and m.euler_number == 2 and m.volume > 0  # one closed genus-0 surface
    # human-sized: ~1.6-1.8 m tall incl. head top, arm span ~1.7 m, 0.2-0.4 m deep; joints inside the skin
    ext = v.max(0) - v.min(0)
    assert 1.5 < ext[1] < 1.9 and 1.4 < ext[0] < 1.9 and 0.15 < ext[2] < 0.45
    np.testing.assert_allclose(Jr @ v, sk.MEAN_SHAPE_REST_JOINTS[model_type], atol=1e-12)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    # the skin hugs the skeleton: every vertex within 14 cm of a bone segment (largest radius 12.5 cm), except
    # the skull above the head joint (tip capsule: 13 cm + 9 cm radius)
    J = sk.MEAN_SHAPE_REST_JOINTS[model_type]
    par = sk.PARENTS[model_type]
    a, b = J[par[1:]], J[1:]
    ab = b - a
    t = np.clip(np.einsum("vbk,bk->vb", v[:, None] - a[None], ab) / np.einsum("bk,bk->b", ab, ab), 0, 1)
    dist = np.linalg.norm(v[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(1)
    assert np.quantile(dist, 0.97) < 0.14 and dist.max() < 0.23


def test_arrays_are_marked_and_shape_dirs_move_joints():
    a = synthetic_arrays("smpl")
    assert SYNTHETIC_KEY in a and "SYNTHETIC" in str(a[SYNTHETIC_KEY])
    J0 = a["J_regressor"] @ a["v_template"]
    J1 = a["J_regressor"] @ (a["v_template"] + a["shapedirs"][:, :, 0])  # beta_0 = +1: taller
    assert (J1[15, 1] - J1[10, 1]) > (J0[15, 1] - J0[10, 1]) * 1.03
    Jg = a["J_regressor"] @ (a["v_template"] + a["shapedirs"][:, :, 1])  # beta_1: girth only
    assert np.abs(Jg - J0).max() < 1e-9 and np.abs(a["shapedirs"][:, :, 1]).max() > 0.005


@pytest.mark.slow
def test_full_size_smplx_16_betas_matches_smplx(tmp_path):
    """SMPL-X v1.1 layout (300 shape + 100 expression dirs): 16 betas as OMOMO uses them."""
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    from interprior.body_models import BodyModel, write_synthetic_model

    write_synthetic_model(tmp_path, "smplx", "male", "npz", num_shape_dirs=400)
    model = smplx.create(str(tmp_path), model_type="smplx", gender="male", num_betas=16, use_pca=False)
    bm = BodyModel.load("smplx", "male", tmp_path, num_betas=16)
    assert bm.num_betas == 16
    rng = np.random.default_rng(5)
    pose, betas = rng.normal(0, 0.4, (3, 55, 3)), rng.normal(0, 1, 16)

    def t(x):
        return torch.tensor(np.asarray(x).reshape(3, -1), dtype=torch.float32)

    with torch.no_grad():
        out = model(global_orient=t(pose[:, 0]), body_pose=t(pose[:, 1:22]), jaw_pose=t(pose[:, 22]),
                    leye_pose=t(pose[:, 23]), reye_pose=t(pose[:, 24]), left_hand_pose=t(pose[:, 25:40]),
                    right_hand_pose=t(pose[:, 40:55]), betas=t(np.tile(betas, 3)),
                    expression=torch.zeros(3, 10))
    j, _ = bm.forward(pose, None, betas)
    assert np.abs(j - out.joints.numpy()[:, :55]).max() < 1e-5
