"""Object asset pipeline on the real meshes (../shared/fixtures: 5 InterMimic/OMOMO objects + BEHAVE backpack).

Per mesh: repair time; convex decomposition CoACD (the pipeline default: threshold 0.05 with the thin-part retry,
decimated, <= 64 vertices/hull) vs V-HACD (trimesh/vhacdx, 64 hulls, resolution 4e5) side by side: time, hulls,
sampled Hausdorff, volume ratio; SDF build at 128 samples on the longest axis (thin rule off) and with the
thin-part rule: time, dims, error vs libigl exact within 2 voxels of the surface (max, p99, sign errors); point
query throughput of the grid (212,992 points, half near the surface, 2 threads) vs a direct libigl query.

    python benchmarks/bench_assets.py [--objects largebox,woodchair] [--no-vhacd] [--compile]

Prints a rich table, writes ``benchmarks/results/assets.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from interprior.assets_pipeline.decompose import DecomposeConfig, decompose
from interprior.assets_pipeline.repair import collision_mesh, load_mesh, repair_mesh
from interprior.assets_pipeline.sdf_grid import SdfConfig, _exact, build_sdf_grid

from interprior.atomic import atomic_write_text
from interprior.geometry.sdf import query_sdf

ROOT = Path(__file__).resolve().parents[1]
FIX = (ROOT / ".." / "shared" / "fixtures").resolve()
MESHES = {o: FIX / "intermimic/assets/objects" / o / f"{o}.obj"
          for o in ("largebox", "largetable", "plasticbox", "woodchair", "clothesstand")}
MESHES["backpack"] = FIX / "behave/objects/backpack/backpack_f1000.ply"


def _median_time(fn, reps=7):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def sdf_accuracy(mesh, grid, voxel, watertight, n=40000, seed=0):
    import trimesh

    pts, fid = trimesh.sample.sample_surface(mesh, n, seed=seed)
    off = np.random.default_rng(seed).uniform(-2 * voxel, 2 * voxel, (n, 1))
    p = pts + off * mesh.face_normals[fid]
    exact = _exact(p, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), watertight)
    d = query_sdf(grid, torch.from_numpy(p), return_vector=False).numpy()
    err = np.abs(d - exact) / voxel
    sure = np.abs(exact) > 0.5 * voxel
    return {"max_err_voxel": float(err.max()), "p99_err_voxel": float(np.percentile(err, 99)),
            "sign_errors": float((np.sign(d[sure]) != np.sign(exact[sure])).mean())}


def query_throughput(mesh, grid, watertight, use_compile=False, n=212_992, seed=0):
    import trimesh

    torch.set_num_threads(2)
    rng = np.random.default_rng(seed)
    half = n // 2
    pts, fid = trimesh.sample.sample_surface(mesh, half, seed=seed)
    near = pts + rng.normal(0, 0.01, (half, 1)) * mesh.face_normals[fid]
    box = rng.uniform(mesh.bounds[0] - 0.05, mesh.bounds[1] + 0.05, (n - half, 3))
    p = torch.from_numpy(np.vstack([near, box])).float()
    g = grid.to("cpu")
    fn = query_sdf
    out = {}
    if use_compile:
        torch._dynamo.reset()  # one grid shape per object: avoid the recompile limit
        fn = torch.compile(query_sdf, dynamic=False)
        fn(g, p)
    out["grid_dist_Mpts_s"] = n / _median_time(lambda: fn(g, p, return_vector=False)) / 1e6
    out["grid_dist_vec_Mpts_s"] = n / _median_time(lambda: fn(g, p)) / 1e6
    sub = p[:20000].double().numpy()
    V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    out["direct_libigl_Mpts_s"] = len(sub) / _median_time(lambda: _exact(sub, V, F, watertight), reps=3) / 1e6
    out["speedup"] = out["grid_dist_Mpts_s"] / out["direct_libigl_Mpts_s"]
    return out


def bench_one(name, path, vhacd=True, use_compile=False, coacd=True, sdf=True):
    r = {"object": name}
    t = time.perf_counter()
    raw = load_mesh(path)
    mesh, rep, _ = repair_mesh(raw, source=path)
    r["repair_s"] = time.perf_counter() - t
    r["faces"], r["watertight"] = rep.faces_out, rep.watertight
    t = time.perf_counter()
    col = collision_mesh(mesh, 5000)
    r["simplify_s"] = time.perf_counter() - t
    if coacd:
        _, q = decompose(col, DecomposeConfig(), watertight=rep.watertight)
        r["coacd"] = {k: q.to_dict()[k] for k in ("hull_count", "hausdorff_m", "uncovered_m", "excess_m",
                                                   "volume_ratio", "seconds", "threshold", "attempts")}
    if vhacd:
        _, qv = decompose(col, DecomposeConfig(method="vhacd", vhacd_resolution=400_000, vhacd_depth=10),
                          watertight=rep.watertight)
        r["vhacd"] = {k: qv.to_dict()[k] for k in ("hull_count", "hausdorff_m", "uncovered_m", "excess_m",
                                                    "volume_ratio", "seconds")}
    if not sdf:
        return r
    g, info = build_sdf_grid(mesh, SdfConfig(resolution=128, thin_fraction=0.0), watertight=rep.watertight)
    r["sdf128"] = {"dims": info.dims, "voxel_mm": info.voxel_m * 1e3, "seconds": info.seconds,
                   "exact_fraction": info.exact_fraction, "sign": info.sign_method,
                   **sdf_accuracy(mesh, g, info.voxel_m, rep.watertight)}
    ga, ia = build_sdf_grid(mesh, SdfConfig(), watertight=rep.watertight)
    r["sdf_thin"] = {"dims": ia.dims, "voxel_mm": ia.voxel_m * 1e3, "thinnest_mm": ia.thinnest_m * 1e3,
                     "seconds": ia.seconds, "exact_fraction": ia.exact_fraction,
                     **sdf_accuracy(mesh, ga, ia.voxel_m, rep.watertight)}
    r["query"] = query_throughput(mesh, g, rep.watertight, use_compile)
    return r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default=",".join(MESHES))
    ap.add_argument("--no-vhacd", action="store_true")
    ap.add_argument("--no-coacd", action="store_true")
    ap.add_argument("--no-sdf", action="store_true", help="decomposition only")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile'd query_sdf")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "assets.json"))
    args = ap.parse_args()
    from rich.console import Console
    from rich.table import Table

    warnings.simplefilter("ignore")
    rows = []
    for name in args.objects.split(","):
        if not MESHES[name].is_file():
            print(f"skip {name}: {MESHES[name]} missing")
            continue
        rows.append(bench_one(name, MESHES[name], not args.no_vhacd, args.compile, not args.no_coacd,
                              not args.no_sdf))
        print(json.dumps(rows[-1], default=str), flush=True)
        _write(rows, args.out)  # after every object: a long run interrupted still leaves its figures
    t = Table(title="object assets (2-core CPU; times in s, distances in mm)")
    for c in ("object", "faces", "CoACD hulls / Hd / vol / s", "V-HACD hulls / Hd / vol / s", "SDF128 s / max err vox",
              "thin-rule dims / s / max err vox", "query M pts/s (dist, +vec) / direct / x"):
        t.add_column(c)
    for r in rows:
        c, v, s, a, q = r.get("coacd"), r.get("vhacd"), r.get("sdf128"), r.get("sdf_thin"), r.get("query")
        t.add_row(r["object"], f"{r['faces']:,}",
                  f"{c['hull_count']} / {c['hausdorff_m'] * 1e3:.1f} / {c['volume_ratio']:.2f} / {c['seconds']:.1f}"
                  if c else "-",
                  f"{v['hull_count']} / {v['hausdorff_m'] * 1e3:.1f} / {v['volume_ratio']:.2f} / {v['seconds']:.1f}"
                  if v else "-",
                  f"{s['seconds']:.2f} / {s['max_err_voxel']:.2f}" if s else "-",
                  f"{'x'.join(map(str, a['dims']))} / {a['seconds']:.1f} / {a['max_err_voxel']:.2f}" if a else "-",
                  f"{q['grid_dist_Mpts_s']:.1f}, {q['grid_dist_vec_Mpts_s']:.1f} / {q['direct_libigl_Mpts_s']:.2f} / "
                  f"{q['speedup']:.0f}" if q else "-")
    Console().print(t)
    print(f"wrote {_write(rows, args.out)}")


def _write(rows, out) -> Path:
    out = Path(out)
    atomic_write_text(out, json.dumps({"machine": platform.processor() or platform.machine(),
                                       "torch_threads": torch.get_num_threads(), "rows": rows}, indent=1, default=str))
    return out


if __name__ == "__main__":
    main()
