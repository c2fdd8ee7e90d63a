"""`interprior assets build` and the --corpus mode (objects filled through interprior.reference.io)."""

from __future__ import annotations

import json

import numpy as np
import trimesh
from typer.testing import CliRunner

from interprior.cli import app

FAST = ["--sdf-res", "24", "--max-voxels", "40000", "--no-thin"]


def test_cli_build_rerun_and_bad_file(tmp_path):
    mesh = tmp_path / "crate.obj"
    trimesh.creation.box((0.3, 0.2, 0.1)).export(mesh)
    bad = tmp_path / "broken.obj"
    bad.write_text("not a mesh")
    out = tmp_path / "assets"
    r = CliRunner().invoke(app, ["assets", "build", str(mesh), "--out", str(out), *FAST])
    assert r.exit_code == 0, r.output
    man = json.loads((out / "crate" / "manifest.json").read_text())
    assert abs(man["mass_kg"] - 200 * 0.3 * 0.2 * 0.1) < 1e-6  # 200 kg/m³ x 6 litres
    assert man["hulls_quality"]["hull_count"] == 1  # a box is one convex piece
    stamp = (out / "crate" / "manifest.json").stat().st_mtime_ns
    r = CliRunner().invoke(app, ["assets", "build", str(mesh), str(bad), "--out", str(out), *FAST])
    assert r.exit_code == 1  # one failure -> exit 1, the other mesh still done (cached: untouched)
    assert "broken.obj" in r.output
    assert (out / "crate" / "manifest.json").stat().st_mtime_ns == stamp
    assert not (out / "broken").exists()


def test_corpus_mode_fills_objects(tmp_path):
    from interprior.reference.io import ReferenceWriter, open_reference
    from interprior.reference.schema import ObjectMesh

    box = trimesh.creation.box((0.3, 0.2, 0.1))
    box.apply_translation((0.0, 0.0, 0.05))  # the corpus frame: origin at the bottom face, kept as is
    corpus = tmp_path / "corpus.h5"
    with ReferenceWriter(corpus) as w:
        w.add_object(ObjectMesh("crate", box.vertices.astype(np.float32), box.faces.astype(np.int32),
                                source="procedural", centering="bottom"))
    r = CliRunner().invoke(app, ["assets", "build", "--corpus", str(corpus), "--out", str(tmp_path / "a"), *FAST])
    assert r.exit_code == 0, r.output
    with open_reference(corpus) as ref:
        om = ref.objects["crate"]
    assert np.allclose(om.vertices, box.vertices, atol=1e-6) and om.centering == "bottom"
    assert om.extra["hulls/000/vertices"].shape[1] == 3
    assert om.extra["sdf/values"].dtype == np.float16 and om.extra["sdf/origin"].shape == (3,)
    assert om.extra["surface_points"].shape[1] == 3
    # the SDF is in the corpus frame: the centre of the box (0, 0, 0.05) is 5 cm deep
    from interprior.geometry.sdf import SdfGrid, query_sdf

    g = SdfGrid(om.extra["sdf/origin"], om.extra["sdf/spacing"], om.extra["sdf/values"])
    d = query_sdf(g, np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.2]]), return_vector=False)
    assert abs(float(d[0]) + 0.05) < 0.004 and abs(float(d[1]) - 0.1) < 0.004
    assert om.attrs["hulls/count"] == 1
