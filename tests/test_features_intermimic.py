"""Contact features on the real InterMimic fixtures: agreement with the upstream SMPL-X labels, and the SDF-grid
path against the exact-mesh oracle on a real scanned object."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from interprior.features.body_surface import surface_from_mjmodel
from interprior.features.compare import label_agreement
from interprior.features.compute import compute_contacts, grid_geometry, mesh_geometry

FILES = {  # file -> minimum agreement on frames where InterMimic is +-1 (measured in bench_features.py)
    "OMOMO_retarget/sub2_largetable_000.pt": 0.98,  # simulated with omomo.xml itself: geometry matches
    "OMOMO_new/sub2_largetable_000.pt": 0.85,  # subject's own joints, omomo.xml shapes
    "OMOMO_new/sub2_woodchair_010.pt": 0.82,
}


def _load(fixtures, rel):
    from interprior.datasets.common import ConvertOptions
    from interprior.datasets.intermimic import convert_tensor, load_tensor

    p = fixtures / "intermimic" / rel
    obj = p.stem.split("_")[-2]
    conv = convert_tensor(load_tensor(p), p, ConvertOptions(),
                          fixtures / "intermimic" / "assets" / "objects" / obj / f"{obj}.obj", sequence_id=rel)
    return conv.sequences[0], conv.objects[conv.sequences[0].meta.object_id]


@pytest.fixture(scope="module")
def humanoid_surface(shared_fixtures):
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(shared_fixtures / "intermimic" / "assets" / "smplx" / "omomo.xml"))
    return surface_from_mjmodel(m, [m.body(i).name for i in range(1, m.nbody)])


@pytest.mark.parametrize("rel", list(FILES))
def test_agreement_with_intermimic_labels(shared_fixtures, humanoid_surface, rel):
    seq, mesh = _load(shared_fixtures, rel)
    ct = compute_contacts(seq, humanoid_surface, mesh_geometry(mesh.vertices, mesh.faces))
    a = label_agreement(ct.body, seq.contact.body)
    assert a["agreement"] >= FILES[rel], a
    assert a["agreement_neg"] >= 0.99, a  # "surely no contact" is decisive on both sides
    # upstream 1-labels are only on hands (formats.md §8.2); ours too, apart from feet/legs touching the object
    hands = [i for i, n in enumerate(humanoid_surface.body_names) if n[2:] in ("Wrist",) or n[2:-1] in
             ("Index", "Middle", "Pinky", "Ring", "Thumb")]  # fmt: skip
    ours_pos = ct.body == 1
    assert ours_pos[:, hands].sum() >= 0.9 * ours_pos.sum()
    # the object is carried in the middle of these clips: our "held" flag overlaps InterMimic's
    both = (ct.object == 1) & (seq.contact.object == 1)
    assert both.sum() >= 0.6 * max(seq.contact.object.sum(), 1)


def test_grid_matches_exact_mesh_on_real_object(shared_fixtures, humanoid_surface):
    sdf = pytest.importorskip("interprior.assets_pipeline.sdf_grid")
    import trimesh

    seq, mesh = _load(shared_fixtures, "OMOMO_new/sub2_largetable_000.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # resolution warnings: a coarse grid on purpose, for speed
        grid, _ = sdf.build_sdf_grid(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False),
                                     sdf.SdfConfig(resolution=96, thin_fraction=0.0))
    cg = compute_contacts(seq, humanoid_surface, grid_geometry(grid, mesh.vertices))
    cm = compute_contacts(seq, humanoid_surface, mesh_geometry(mesh.vertices, mesh.faces))
    near = np.abs(cm.signed_distance) < 0.1
    err = np.abs(cg.signed_distance - cm.signed_distance)[near]
    voxel = float(np.max(grid.spacing))
    assert np.median(err) < 0.1 * voxel and np.quantile(err, 0.99) < 1.5 * voxel, (np.median(err), voxel)
    assert (cg.body == cm.body).mean() > 0.98

