"""Demo stage: the demo reference's object goes through repair, decomposition, SDF and MJCF/URDF/USD export."""

from __future__ import annotations


def stage_assets(ctx) -> str:
    """Build ``demo_out/assets/<object_id>/`` for every object of the demo reference (its own frame kept) and
    drop the first one on a floor in MuJoCo."""
    import dataclasses

    import mujoco
    import numpy as np
    import trimesh
    from interprior.assets_pipeline.build import AssetConfig, build_object_asset, mesh_sha256
    from interprior.assets_pipeline.decompose import DecomposeConfig
    from interprior.assets_pipeline.export_mjcf import add_object_body, hull_vertex_heights
    from interprior.assets_pipeline.repair import RepairConfig
    from interprior.assets_pipeline.sdf_grid import SdfConfig

    from interprior.reference.io import open_reference

    cfg = AssetConfig(repair=RepairConfig(center="none"), sdf=SdfConfig(resolution=64, thin_fraction=0.0),
                      decompose=DecomposeConfig(quality_samples=5000))
    with open_reference(ctx.artifacts["reference"]) as ref:
        objects = ref.objects
    if not objects:
        return "no objects in the reference"
    lines = []
    for oid, om in objects.items():
        mesh = trimesh.Trimesh(np.asarray(om.vertices, np.float64), np.asarray(om.faces, np.int64), process=False)
        a = build_object_asset(ctx.artifacts["reference"], ctx.out / "assets", dataclasses.replace(cfg),
                               object_id=oid, mesh=mesh, source_sha=om.mesh_sha256 or mesh_sha256(om.vertices, om.faces))
        ctx.artifacts[f"asset_{oid}"] = a.mjcf_path
        q, s = a.manifest["hulls_quality"], a.manifest["sdf_info"]
        spec = mujoco.MjSpec()
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
        add_object_body(spec, a, oid, pos=(0, 0, 0.3 - float(mesh.bounds[0, 2])))
        m = spec.compile()
        d = mujoco.MjData(m)
        for _ in range(1000):
            mujoco.mj_step(m, d)
        rest = float(hull_vertex_heights(m, d, oid).min())
        ctx.results[f"asset_{oid}"] = {"hulls": q["hull_count"], "hausdorff_m": q["hausdorff_m"],
                                       "sdf_dims": s["dims"], "mass_kg": a.manifest["mass_kg"], "rest_z_m": rest}
        lines.append(f"{oid}: {q['hull_count']} hull(s), SDF {'x'.join(map(str, s['dims']))}, "
                     f"{a.manifest['mass_kg']:.2f} kg, dropped -> rests at z {rest * 1e3:+.1f} mm; {a.folder}")
    return "; ".join(lines)
