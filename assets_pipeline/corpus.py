"""``--corpus`` mode: store hulls/, sdf/ and surface_points under ``/objects/<id>`` of a reference file.

All HDF5 access goes through ``interprior.reference.io`` (the format's one home).  Objects already in the corpus
keep their frame and mesh (sequences' object poses refer to it): their asset is built from the stored vertices
with ``center="none"``.  New meshes from files are canonicalised (vertex centroid) and added.  The file is
rewritten atomically (``write_corpus``), so a failure leaves it untouched.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from interprior.assets_pipeline.asset import ObjectAsset
from interprior.assets_pipeline.build import AssetConfig, build_object_asset, mesh_sha256, object_id_from_path

from interprior.errors import InputError


def object_extras(asset: ObjectAsset) -> tuple[dict[str, np.ndarray], dict]:
    """``ObjectMesh.extra`` arrays and ``attrs`` for an asset (keys relative to ``/objects/<id>``)."""
    extra: dict[str, np.ndarray] = {}
    for i, h in enumerate(asset.load_hulls()):
        extra[f"hulls/{i:03d}/vertices"] = np.asarray(h.vertices, np.float32)
        extra[f"hulls/{i:03d}/faces"] = np.asarray(h.faces, np.int32)
    g = asset.load_sdf()
    extra["sdf/values"] = np.asarray(g.values, np.float16)
    extra["sdf/origin"] = np.asarray(g.origin, np.float64)
    extra["sdf/spacing"] = np.asarray(g.spacing, np.float64)
    pts, nrm = asset.load_surface_points()
    extra["surface_points"] = pts
    extra["surface_normals"] = nrm
    mp = asset.mass
    hq = asset.manifest["hulls_quality"]
    attrs = {
        "hulls/count": int(hq["hull_count"]), "hulls/method": str(hq["method"]),
        "hulls/hausdorff_m": float(hq["hausdorff_m"]), "hulls/volume_ratio": float(hq["volume_ratio"]),
        "sdf/units": "m, negative inside, object frame", "sdf/voxel_m": float(asset.manifest["sdf_info"]["voxel_m"]),
        "volume_m3": float(mp.volume_m3), "com": np.asarray(mp.com, np.float64),
        "inertia_unit_density": np.asarray(mp.inertia_unit_density, np.float64),
        "asset_cache_key": asset.manifest["cache_key"],
    }
    return extra, attrs


def fill_corpus_objects(corpus_path: str | Path, out_dir: str | Path, cfg: AssetConfig | None = None,
                        mesh_paths=(), force: bool = False):
    """Build assets for every object in the corpus (and for ``mesh_paths``), then write them into the corpus.

    Returns ``(assets, failures)``; one failing object does not stop the others.
    """
    import trimesh

    from interprior.reference.io import load_corpus, write_corpus
    from interprior.reference.schema import ObjectMesh

    cfg = cfg or AssetConfig()
    corpus_path = Path(corpus_path)
    if not corpus_path.is_file():
        raise InputError(corpus_path, None, "corpus file not found")
    corpus = load_corpus(corpus_path)
    keep_frame = AssetConfig(**{**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)},
                                "repair": dataclasses.replace(cfg.repair, center="none", unit_scale=1.0, up_axis="z")})
    assets, failures = [], []
    jobs = [(oid, None) for oid in corpus.objects]
    jobs += [(object_id_from_path(p), Path(p)) for p in mesh_paths if object_id_from_path(p) not in corpus.objects]
    for oid, path in jobs:
        try:
            if path is None:
                om = corpus.objects[oid]
                mesh = trimesh.Trimesh(np.asarray(om.vertices, np.float64), np.asarray(om.faces, np.int64),
                                       process=False)
                sha = om.mesh_sha256 or mesh_sha256(om.vertices, om.faces)
                a = build_object_asset(corpus_path, out_dir, keep_frame, object_id=oid, force=force, mesh=mesh,
                                       source_sha=sha)
                extra, attrs = object_extras(a)
                om.extra.update(extra)
                om.attrs.update(attrs)
            else:
                a = build_object_asset(path, out_dir, cfg, object_id=oid, force=force)
                vis = a.load_visual()
                extra, attrs = object_extras(a)
                corpus.objects[oid] = ObjectMesh(oid, np.asarray(vis.vertices, np.float32),
                                                 np.asarray(vis.faces, np.int32), source=str(path),
                                                 centering=cfg.repair.center, mesh_sha256=a.manifest["mesh_sha256"],
                                                 extra=extra, attrs=attrs)
            assets.append(a)
        except InputError as exc:
            failures.append(exc.as_dict())
        except Exception as exc:  # one bad object must not stop the batch
            failures.append({"file": str(path or corpus_path), "field": f"objects/{oid}",
                             "reason": f"{type(exc).__name__}: {exc}"})
    if assets:
        write_corpus(corpus_path, corpus)
    return assets, failures
