"""Geometry resolution: SDF grids from the reference or an assets folder (checked against the mesh), exact-mesh
fallback, embodiment surfaces from the registry."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from interprior.features import corpus as FC
from interprior.features.geometry import object_geometry, surface_for_embodiment
from interprior.geometry.sdf import SdfGrid
from interprior.procedural import BODY_NAMES, EMBODIMENT_NAME, demo_corpus
from interprior.reference.io import open_reference, write_corpus
from interprior.reference.schema import ObjectMesh


def box_grid(half: np.ndarray, spacing: float = 0.01, pad: float = 0.15, shift=(0.0, 0.0, 0.0)) -> SdfGrid:
    """Analytic SDF of an origin-centred box with half extents ``half`` (m), sampled on a grid."""
    axes = [np.arange(-h - pad, h + pad + 1e-9, spacing) for h in half]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1) - np.asarray(shift)
    q = np.abs(p) - half
    sd = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    return SdfGrid(origin=np.array([a[0] for a in axes]), spacing=np.full(3, spacing), values=sd.astype(np.float16))


def _box_mesh(half):
    import trimesh

    m = trimesh.creation.box(extents=2 * np.asarray(half))
    return ObjectMesh("box", m.vertices.astype(np.float32), m.faces.astype(np.int32))


def test_grid_from_reference_extra_and_mismatch_fallback():
    half = np.array([0.2, 0.15, 0.1])
    mesh = _box_mesh(half)
    g = box_grid(half)
    mesh.extra = {"sdf/origin": g.origin, "sdf/spacing": g.spacing, "sdf/values": g.values}
    assert object_geometry(mesh).kind == "sdf_grid"
    assert object_geometry(mesh, backend="mesh").kind == "mesh"
    bad = box_grid(half, shift=(0.03, 0.0, 0.0))  # a grid of the same box 3 cm off: another frame
    mesh.extra = {"sdf/origin": bad.origin, "sdf/spacing": bad.spacing, "sdf/values": bad.values}
    with pytest.warns(UserWarning, match="does not fit its mesh"):
        assert object_geometry(mesh).kind == "mesh"
    with pytest.raises(ValueError, match="does not fit"):
        object_geometry(mesh, backend="grid")
    mesh.extra = {}
    with pytest.raises(FileNotFoundError, match="no SDF grid"):
        object_geometry(mesh, backend="grid")


def test_corpus_with_assets_folder_matches_exact_mesh(tmp_path):
    c = demo_corpus(1)
    path = tmp_path / "c.h5"
    write_corpus(path, c)
    assets = tmp_path / "assets"
    for oid, mesh in c.objects.items():
        half = (mesh.vertices.max(0) - mesh.vertices.min(0)) / 2
        g = box_grid(half.astype(np.float64), spacing=0.005)
        (assets / oid).mkdir(parents=True)
        np.savez(assets / oid / "sdf.npz", origin=g.origin, spacing=g.spacing, values=g.values)
    surf = {EMBODIMENT_NAME: surface_for_embodiment(EMBODIMENT_NAME, list(BODY_NAMES))}
    rep = FC.compute_corpus_features(path, assets_dir=assets, surfaces=surf, progress=False)
    assert rep.ok and set(rep.backends.values()) == {"sdf_grid"}
    sid = next(iter(c.sequences))
    with open_reference(path) as rf:
        grid_sd = rf.read_sequence(sid).contact.signed_distance
    exact = FC.compute_corpus_features(path, surfaces=surf, progress=False, force=True,
                                       cfg=FC.FeaturesConfig(backend="mesh"))
    assert set(exact.backends.values()) == {"mesh"}
    with open_reference(path) as rf:
        mesh_sd = rf.read_sequence(sid).contact.signed_distance
    near = np.abs(mesh_sd) < 0.1
    # the grid stops 15 cm outside the box: compare where both are meaningful
    assert np.abs(grid_sd - mesh_sd)[near].max() < 3e-3


def test_registry_surfaces_cover_every_body():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("smplx_humanoid", "g1", "g1_39"):
            try:
                s = surface_for_embodiment(name)
            except ImportError as exc:  # an embodiment whose optional dependency is missing
                pytest.skip(str(exc))
            assert s.num_bodies == len(s.body_names) and np.all(s.counts >= 1)
            assert np.all(np.isfinite(s.points)) and np.all(s.radius >= 0)
    hum = surface_for_embodiment("smplx_humanoid", list(BODY_NAMES))
    wrist = BODY_NAMES.index("L_Wrist")
    # the wrist (palm) samples lie within a hand length of its body origin; the chest is bigger than a finger
    assert np.linalg.norm(hum.points[hum.offsets[wrist]:hum.offsets[wrist + 1]], axis=1).max() < 0.15
    assert hum.radius[hum.body_index == BODY_NAMES.index("Chest")].max() > \
        hum.radius[hum.body_index == BODY_NAMES.index("L_Index3")].max()
