"""The cached object-asset pipeline: load -> repair -> decompose -> SDF + surface points -> MJCF/URDF/USD.

Cache: the key is sha256(mesh file bytes) + the resolved config (+ variant parameters).  A folder whose
``manifest.json`` holds the same key is returned without any work.  Each folder is written through
``interprior.atomic.atomic_dir``: a failure (bad input, Ctrl-C, a library error) leaves the old folder or none,
never a half-written one.  Batches (:func:`build_assets`) keep going when one mesh fails and report it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import re
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from interprior.assets_pipeline.asset import ObjectAsset, mass_properties
from interprior.assets_pipeline.augment import (
    AugmentConfig,
    apply_variant,
    sample_variants,
    scale_hulls,
)
from interprior.assets_pipeline.decompose import DecomposeConfig, decompose, hull_quality
from interprior.assets_pipeline.repair import RepairConfig, collision_mesh, load_mesh, repair_mesh
from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid, sample_surface_points

from interprior._version import __version__
from interprior.atomic import atomic_dir
from interprior.errors import InputError, InterpriorError

log = logging.getLogger(__name__)

PIPELINE_VERSION = 1


@dataclass
class AssetConfig:
    """Resolved configuration of one asset build (saved in ``manifest.json``)."""

    repair: RepairConfig = field(default_factory=RepairConfig)
    decompose: DecomposeConfig = field(default_factory=DecomposeConfig)
    sdf: SdfConfig = field(default_factory=SdfConfig)
    density: float = 200.0  # kg/m³
    friction: float = 0.9
    exports: tuple = ("mjcf", "urdf", "usd")

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self), default=list))

    @classmethod
    def from_dict(cls, d: dict) -> AssetConfig:
        def sub(kind, vals):
            names = {f.name for f in dataclasses.fields(kind)}
            return kind(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in vals.items() if k in names})

        return cls(sub(RepairConfig, d.get("repair", {})), sub(DecomposeConfig, d.get("decompose", {})),
                   sub(SdfConfig, d.get("sdf", {})), d.get("density", 200.0), d.get("friction", 0.9),
                   tuple(d.get("exports", ("mjcf", "urdf", "usd"))))


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def mesh_sha256(vertices: np.ndarray, faces: np.ndarray) -> str:
    h = hashlib.sha256(np.ascontiguousarray(vertices, np.float32).tobytes())
    h.update(np.ascontiguousarray(faces, np.int32).tobytes())
    return h.hexdigest()


def cache_key(sha: str, cfg: AssetConfig, variant: dict | None = None) -> str:
    blob = json.dumps({"sha": sha, "cfg": cfg.to_dict(), "variant": variant, "v": PIPELINE_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def object_id_from_path(path: str | Path) -> str:
    stem = Path(path).stem
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem) or "object"


def _cached(folder: Path, key: str) -> ObjectAsset | None:
    try:
        asset = ObjectAsset.open(folder)
    except (InputError, KeyError):
        return None
    return asset if asset.manifest.get("cache_key") == key else None


def _write_obj(path: Path, mesh) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(str(path), file_type="obj", include_normals=False, include_texture=False)


def _assemble(tmp: Path, object_id: str, mesh, rep, hulls, hq, cfg: AssetConfig, key: str, source: str, sha: str,
              transform, col, variant: dict | None, grid=None, sdf_info=None) -> ObjectAsset:
    """Write every file of the asset into ``tmp`` and return its handle (pointing at ``tmp``)."""
    t0 = time.perf_counter()
    if grid is None:
        grid, info = build_sdf_grid(mesh, cfg.sdf, watertight=rep["watertight"])
        sdf_info = info.to_dict()
    np.savez(tmp / "sdf.npz", origin=np.asarray(grid.origin), spacing=np.asarray(grid.spacing),
             values=np.asarray(grid.values, np.float16))
    pts, nrm = sample_surface_points(mesh, cfg.sdf.surface_points, cfg.sdf.seed)
    np.savez(tmp / "surface_points.npz", points=pts, normals=nrm)
    _write_obj(tmp / "visual.obj", mesh)
    _write_obj(tmp / "collision.obj", col)
    hull_files = []
    for i, h in enumerate(hulls):
        rel = f"hulls/hull_{i:03d}.obj"
        _write_obj(tmp / rel, h)
        hull_files.append(rel)
    mp = mass_properties(mesh, hulls, rep["watertight"])
    manifest = {
        "object_id": object_id, "cache_key": key, "source": source, "mesh_sha256": sha,
        "interprior_version": __version__, "pipeline_version": PIPELINE_VERSION,
        "frame": "object frame: metres, z-up, origin " + cfg.repair.center,
        "source_to_object": np.asarray(transform).tolist(), "config": cfg.to_dict(), "variant": variant,
        "repair": rep, "hulls_quality": hq, "sdf_info": sdf_info, "mass_properties": asdict(mp),
        "mass_kg": mp.volume_m3 * cfg.density,
        "files": {"hulls": hull_files, "sdf": "sdf.npz", "surface_points": "surface_points.npz",
                  "visual": "visual.obj", "collision": "collision.obj"},
    }
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
    asset = ObjectAsset(object_id, tmp, manifest)
    if "mjcf" in cfg.exports:
        from interprior.assets_pipeline.export_mjcf import write_mjcf

        write_mjcf(asset, asset.mjcf_path, cfg.density, cfg.friction)
    if "urdf" in cfg.exports:
        from interprior.assets_pipeline.export_urdf import write_urdf

        write_urdf(asset, asset.urdf_path, cfg.density, cfg.friction)
    if "usd" in cfg.exports:
        from interprior.assets_pipeline.export_usd import write_usd

        write_usd(asset, asset.usd_path, cfg.density, cfg.friction)
    manifest["seconds_outputs"] = time.perf_counter() - t0
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return asset


def decompose_with_fallback(col, dcfg: DecomposeConfig, watertight: bool, notes: list):
    """CoACD, and V-HACD when CoACD fails (a native abort included); the fallback is noted in ``notes``."""
    try:
        return decompose(col, dcfg, watertight=watertight)
    except Exception as exc:
        if isinstance(exc, InterpriorError) or dcfg.method != "coacd":
            raise
        notes.append(f"CoACD failed ({type(exc).__name__}: {exc}); fell back to V-HACD")
        return decompose(col, dataclasses.replace(dcfg, method="vhacd"), watertight=watertight)


def build_object_asset(mesh_path: str | Path, out_dir: str | Path, cfg: AssetConfig | None = None,
                       object_id: str | None = None, force: bool = False, mesh=None,
                       source_sha: str | None = None) -> ObjectAsset:
    """Build (or reuse) ``<out_dir>/<object_id>/`` from ``mesh_path``; returns the :class:`ObjectAsset`.

    ``mesh`` (a trimesh) replaces reading ``mesh_path`` (e.g. a corpus object); then ``source_sha`` names it.
    Raises :class:`InputError` for bad input; the asset folder is then untouched.
    """
    cfg = cfg or AssetConfig()
    mesh_path = Path(mesh_path)
    object_id = object_id or object_id_from_path(mesh_path)
    if mesh is None:
        if not mesh_path.is_file():
            raise InputError(mesh_path, None, "mesh file not found")
        sha = file_sha256(mesh_path)
    else:
        sha = source_sha or mesh_sha256(mesh.vertices, mesh.faces)
    key = cache_key(sha, cfg)
    folder = Path(out_dir) / object_id
    if not force and (hit := _cached(folder, key)) is not None:
        log.info("%s: cached (%s)", object_id, folder)
        return hit
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        raw = mesh if mesh is not None else load_mesh(mesh_path, cfg.repair)
        fixed, rep, T = repair_mesh(raw, cfg.repair, source=mesh_path)
        col = collision_mesh(fixed, cfg.repair.collision_max_faces)
        rep.collision_faces = len(col.faces)
        hulls, hq = decompose_with_fallback(col, cfg.decompose, rep.watertight, rep.warnings)
        with atomic_dir(folder) as tmp:
            _assemble(tmp, object_id, fixed, rep.to_dict(), hulls, hq.to_dict(), cfg, key, str(mesh_path), sha, T,
                      col, None)
    for w in caught:  # re-emit once, after the asset is safely written (they are also in manifest.json)
        warnings.warn(w.message, w.category, stacklevel=2)
    return ObjectAsset.open(folder)


def build_variants(base: ObjectAsset, out_dir: str | Path, aug: AugmentConfig, cfg: AssetConfig | None = None,
                   force: bool = False) -> list[ObjectAsset]:
    """Seeded shape variants of a built asset, each its own asset folder ``<id>_aug<k>`` with hulls and SDF."""
    cfg = cfg or AssetConfig.from_dict(base.manifest["config"])
    mesh = base.load_visual()
    base_hulls = base.load_hulls()
    out = []
    for p in sample_variants(aug):
        vid = f"{base.object_id}_aug{p.index:03d}"
        key = cache_key(base.manifest["mesh_sha256"], cfg, p.to_dict())
        folder = Path(out_dir) / vid
        if not force and (hit := _cached(folder, key)) is not None:
            out.append(hit)
            continue
        vm = apply_variant(mesh, p)
        rep = json.loads(json.dumps(base.manifest["repair"]))
        rep["watertight"] = bool(vm.is_watertight) if p.offset_applied else rep["watertight"]
        grid = sdf_info = None
        if p.offset_applied:  # new surface: new hulls
            notes = rep.setdefault("warnings", [])
            hulls, hq = decompose_with_fallback(collision_mesh(vm, cfg.repair.collision_max_faces), cfg.decompose,
                                                rep["watertight"], notes)
            hq = hq.to_dict()
        else:
            hulls = scale_hulls(base_hulls, p.scale)
            hq = hull_quality(vm, hulls, cfg.decompose.quality_samples, cfg.decompose.seed, rep["watertight"]).to_dict()
            hq["method"] = "scaled:" + base.manifest["hulls_quality"]["method"]
            if p.kind == "uniform":
                grid = base.load_sdf().scaled(p.scale[0])
                sdf_info = dict(base.manifest["sdf_info"], scaled_from=base.object_id, scale=p.scale[0])
        col = vm if len(vm.faces) <= cfg.repair.collision_max_faces else collision_mesh(vm, cfg.repair.collision_max_faces)
        T = np.diag(list(p.scale) + [1.0]) @ np.asarray(base.manifest["source_to_object"])
        with atomic_dir(folder) as tmp:
            _assemble(tmp, vid, vm, rep, hulls, hq, cfg, key, base.manifest["source"], base.manifest["mesh_sha256"],
                      T, col, p.to_dict(), grid, sdf_info)
        out.append(ObjectAsset.open(folder))
    return out


def build_assets(mesh_paths, out_dir: str | Path, cfg: AssetConfig | None = None, augment: int = 0, seed: int = 0,
                 force: bool = False, progress: bool = True):
    """Build many meshes; one failure does not stop the batch.  Returns ``(assets, failures)`` where
    ``failures`` is a list of ``{"file", "field", "reason"}`` dicts."""
    from rich.progress import Progress

    cfg = cfg or AssetConfig()
    assets, failures = [], []
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("assets", total=len(mesh_paths))
        for p in mesh_paths:
            bar.update(task, description=f"asset {Path(p).name}")
            try:
                a = build_object_asset(p, out_dir, cfg, force=force)
                assets.append(a)
                if augment:
                    assets += build_variants(a, out_dir, AugmentConfig(count=augment, seed=seed), cfg, force)
            except InputError as exc:
                failures.append(exc.as_dict())
            except Exception as exc:  # a library crash on one mesh must not kill the batch
                log.exception("asset build failed for %s", p)
                failures.append({"file": str(p), "field": None, "reason": f"{type(exc).__name__}: {exc}"})
            bar.advance(task)
    return assets, failures
