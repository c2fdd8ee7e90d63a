"""Object asset pipeline: repair -> convex decomposition -> shape variants -> SDF grid -> MJCF/URDF/USD.

Public API (imported lazily so ``interprior --help`` stays fast)::

    from interprior.assets_pipeline import build_object_asset, add_object_body, ObjectAsset, AssetConfig
    asset = build_object_asset("chair.obj", "assets/", AssetConfig())
    add_object_body(spec, asset, "chair", density=200.0, friction=0.9, free=True)
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "AssetConfig": "build", "build_object_asset": "build", "build_assets": "build", "build_variants": "build",
    "ObjectAsset": "asset", "MassProperties": "asset",
    "add_object_body": "export_mjcf", "build_object_spec": "export_mjcf",
    "load_urdf_spec": "export_urdf",
    "fill_corpus_objects": "corpus",
    "RepairConfig": "repair", "DecomposeConfig": "decompose", "SdfConfig": "sdf_grid", "AugmentConfig": "augment",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(name)
