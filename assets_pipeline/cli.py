"""``interprior assets build MESHES... --out assets/ [--hulls 64] [--sdf-res 128] [--augment N] [--seed S]
[--corpus corpus.h5]``."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    assets = typer.Typer(help="Physics-ready object assets: repair, convex hulls, SDF, MJCF/URDF/USD.",
                         no_args_is_help=True)

    @assets.command("build")
    def build(
        meshes: list[Path] = typer.Argument(None, help="Mesh files (obj, ply, stl, glb); optional with --corpus."),
        out: Path = typer.Option(Path("assets"), "--out", help="Output folder (one sub-folder per object)."),
        hulls: int = typer.Option(64, "--hulls", min=1, help="Maximum convex hulls per object."),
        sdf_res: int = typer.Option(128, "--sdf-res", min=8, help="SDF samples along the longest axis (at least)."),
        thin_rule: bool = typer.Option(True, "--thin/--no-thin",
                                       help="Refine the SDF voxel to 1/4 of the thinnest part."),
        max_voxels: int = typer.Option(1 << 24, "--max-voxels", help="Cap on SDF samples per object."),
        method: str = typer.Option("coacd", "--method", help="coacd | vhacd"),
        augment: int = typer.Option(0, "--augment", min=0, help="Seeded shape variants per object."),
        seed: int = typer.Option(0, "--seed", help="Seed for surface samples and variants."),
        unit_scale: float = typer.Option(1.0, "--unit-scale", help="Source units -> metres (0.001 for mm)."),
        up_axis: str = typer.Option("z", "--up", help="Source up axis: z or y."),
        corpus: Path = typer.Option(None, "--corpus", help="Fill /objects/<id> of this reference file."),
        force: bool = typer.Option(False, "--force", help="Rebuild even when cached."),
    ) -> None:
        """Build object assets (cached by mesh sha256 + parameters: a rerun does no work)."""
        from interprior.assets_pipeline.build import AssetConfig, build_assets
        from interprior.assets_pipeline.decompose import DecomposeConfig
        from interprior.assets_pipeline.repair import RepairConfig
        from interprior.assets_pipeline.sdf_grid import SdfConfig
        from rich.console import Console
        from rich.table import Table

        console = Console()
        cfg = AssetConfig(
            repair=RepairConfig(unit_scale=unit_scale, up_axis=up_axis),
            decompose=DecomposeConfig(method=method, max_hulls=hulls, seed=seed),
            sdf=SdfConfig(resolution=sdf_res, thin_fraction=0.25 if thin_rule else 0.0, max_voxels=max_voxels,
                          seed=seed),
        )
        meshes = list(meshes or [])
        if corpus is None and not meshes:
            console.print("[red]give mesh files or --corpus[/red]")
            raise typer.Exit(2)
        if corpus is not None:
            from interprior.assets_pipeline.corpus import fill_corpus_objects

            built, failures = fill_corpus_objects(corpus, out, cfg, meshes, force)
        else:
            built, failures = build_assets(meshes, out, cfg, augment=augment, seed=seed, force=force)
        t = Table(title=f"object assets in {out}")
        for c in ("object", "faces", "watertight", "hulls", "Hausdorff mm", "vol ratio", "SDF dims", "voxel mm",
                  "mass kg"):
            t.add_column(c, justify="left" if c == "object" else "right")
        for a in built:
            m = a.manifest
            q, s = m["hulls_quality"], m["sdf_info"]
            t.add_row(a.object_id, f"{m['repair']['faces_out']:,}", str(m["repair"]["watertight"]),
                      str(q["hull_count"]), f"{q['hausdorff_m'] * 1e3:.1f}", f"{q['volume_ratio']:.3f}",
                      "x".join(map(str, s["dims"])), f"{s['voxel_m'] * 1e3:.2f}", f"{m['mass_kg']:.3f}")
        console.print(t)
        if failures:
            console.print_json(json.dumps({"failures": failures}))
            raise typer.Exit(1)

    app.add_typer(assets, name="assets")
