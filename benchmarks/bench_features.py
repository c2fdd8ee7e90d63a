"""Interaction-feature speed and accuracy on the real InterMimic fixtures, one core.

* **throughput**: frames/s of the per-body signed distance (52 bodies, the humanoid's collision primitives
  sampled at 3 cm, ~1.9k samples) with SDF-grid lookups, and of the whole ``compute_contacts`` (distances +
  labels); real trajectories (``OMOMO_new/sub2_largetable_000.pt`` tiled to ``--frames``), ``torch`` single
  thread.  Target >= 5,000 frames/s.
* **exact-mesh path**: frames/s of the same with libigl exact distances (the fallback and test oracle).
* **grid accuracy**: |grid - exact| of the per-body signed distance on the real trajectories, and label
  agreement between the two paths.
* **agreement with InterMimic** ``contact_human`` on every fixture file, on the frames x bodies where theirs is
  +-1 (target >= 85 %), for two body geometries: the registry's ``smplx_humanoid`` primitives and the
  fixture's ``omomo.xml`` (InterMimic's own simulated humanoid); plus the disagreement breakdown and a
  threshold sensitivity (2/3/4 cm) — see ``interprior.features.compare`` for why the labels differ.

Grids are built with ``interprior.assets_pipeline.sdf_grid.build_sdf_grid`` (``--sdf-resolution`` samples along
the longest axis).  Needs ``../shared/fixtures``.  Prints a rich table, writes ``benchmarks/results/features.json``.

    python benchmarks/bench_features.py [--frames 4096] [--sdf-resolution 128] [--repeats 3]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, numpy included
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from interprior.atomic import atomic_write_text  # noqa: E402
from interprior.features.body_surface import surface_from_mjmodel  # noqa: E402
from interprior.features.compare import disagreement_summary, label_agreement  # noqa: E402
from interprior.features.compute import compute_contacts, grid_geometry, mesh_geometry  # noqa: E402
from interprior.features.distances import body_object_distances  # noqa: E402
from interprior.features.geometry import surface_for_embodiment  # noqa: E402
from interprior.features.labels import ContactConfig, body_contact_labels  # noqa: E402
from interprior.reference import schema as S  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIX = (ROOT / ".." / "shared" / "fixtures" / "intermimic").resolve()
RESULTS = ROOT / "benchmarks" / "results" / "features.json"
FILES = ("OMOMO_new/sub2_largetable_000.pt", "OMOMO_new/sub2_woodchair_010.pt", "OMOMO/sub8_plasticbox_005.pt",
         "OMOMO_retarget/sub2_largetable_000.pt")


def load_fixture(rel: str):
    from interprior.datasets.common import ConvertOptions
    from interprior.datasets.intermimic import convert_tensor, load_tensor

    p = FIX / rel
    obj = p.stem.split("_")[-2]
    conv = convert_tensor(load_tensor(p), p, ConvertOptions(), FIX / "assets" / "objects" / obj / f"{obj}.obj",
                          sequence_id=rel)
    return conv.sequences[0], conv.objects[conv.sequences[0].meta.object_id]


def tile(seq: S.Sequence, frames: int) -> S.Sequence:
    """The sequence repeated to ``frames`` frames (velocities recomputed), for steady-state timing."""
    reps = -(-frames // seq.num_frames)
    idx = np.concatenate([np.arange(seq.num_frames)[:: (1 if k % 2 == 0 else -1)] for k in range(reps)])[:frames]
    h = S.human_from_poses(seq.human.body_pos[idx], seq.human.body_quat[idx], seq.fps)
    o = S.object_from_poses(seq.object.pos[idx], seq.object.quat[idx], seq.fps)
    return S.Sequence(seq.sequence_id, seq.meta, h, o)


def best_of(fn, repeats: int) -> tuple[float, float]:
    """Best (CPU seconds of this process, wall seconds) over ``repeats`` calls.  CPU time is the per-core
    figure on a shared machine (other processes do not inflate it); wall time is shown beside it."""
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def time_case(surf, long: S.Sequence, short: S.Sequence, grid_geo, mesh_geo, cfg, repeats: int) -> dict:
    h, o = long.human, long.object
    hs, os_ = short.human, short.object
    c_dist, w_dist = best_of(lambda: body_object_distances(surf, h.body_pos, h.body_quat, o.pos, o.quat,
                                                           grid_geo.backend), repeats)
    c_all, w_all = best_of(lambda: compute_contacts(long, surf, grid_geo, cfg), repeats)
    c_mesh, _ = best_of(lambda: body_object_distances(surf, hs.body_pos, hs.body_quat, os_.pos, os_.quat,
                                                      mesh_geo.backend), 1)
    n, m = long.num_frames, short.num_frames
    return {
        "bodies": surf.num_bodies, "samples": int(len(surf.points)),
        "grid_distance_fps_per_core": round(n / c_dist), "grid_distance_fps_wall": round(n / w_dist),
        "grid_features_fps_per_core": round(n / c_all), "grid_features_fps_wall": round(n / w_all),
        "mesh_distance_fps_per_core": round(m / c_mesh, 1),
        "mesh_over_grid_cost": round((c_mesh / m) / (c_dist / n), 1), "target_fps": 5000,
    }  # fmt: skip


def build_grid(mesh, resolution: int):
    import trimesh
    from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        grid, info = build_sdf_grid(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False),
                                    SdfConfig(resolution=resolution, thin_fraction=0.0))
    return grid, {"dims": list(info.dims), "voxel_mm": round(info.voxel_m * 1e3, 2),
                  "build_s": round(time.perf_counter() - t0, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4096)
    ap.add_argument("--mesh-frames", type=int, default=256)
    ap.add_argument("--sdf-resolution", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    import mujoco
    from rich.console import Console
    from rich.table import Table

    if not FIX.is_dir():
        raise SystemExit(f"fixtures not found at {FIX}")
    seqs = {f: load_fixture(f) for f in FILES}
    model = mujoco.MjModel.from_xml_path(str(FIX / "assets" / "smplx" / "omomo.xml"))
    body_names = [model.body(i).name for i in range(1, model.nbody)]
    surfaces = {"smplx_humanoid (registry)": surface_for_embodiment("smplx_humanoid", body_names),
                "omomo.xml (InterMimic)": surface_from_mjmodel(model, body_names)}
    grids, grid_info = {}, {}
    for _, mesh in seqs.values():
        if mesh.object_id not in grids:
            grids[mesh.object_id], grid_info[mesh.object_id] = build_grid(mesh, args.sdf_resolution)
    cfg = ContactConfig()
    out: dict = {"machine": platform.processor() or platform.machine(), "torch_threads": 1,
                 "frames": args.frames, "sdf_grids": grid_info, "throughput": {}, "grid_accuracy": {},
                 "agreement": {}, "sensitivity": {}}  # fmt: skip

    # ---------------------------------------------------------------- throughput (grid and exact mesh)
    seq0, mesh0 = seqs[FILES[0]]
    long, short = tile(seq0, args.frames), tile(seq0, args.mesh_frames)
    g0 = grid_geometry(grids[mesh0.object_id], mesh0.vertices)
    m0 = mesh_geometry(mesh0.vertices, mesh0.faces)
    for sname, surf in surfaces.items():
        out["throughput"][sname] = time_case(surf, long, short, g0, m0, cfg, args.repeats)

    # ---------------------------------------------------------------- accuracy and agreement per file
    for f, (seq, mesh) in seqs.items():
        ref = seq.contact.body
        g = grid_geometry(grids[mesh.object_id], mesh.vertices)
        m = mesh_geometry(mesh.vertices, mesh.faces)
        for sname, surf in surfaces.items():
            cg = compute_contacts(seq, surf, g, cfg)
            cm = compute_contacts(seq, surf, m, cfg)
            err = np.abs(cg.signed_distance - cm.signed_distance)
            near = np.abs(cm.signed_distance) < 0.15
            out["grid_accuracy"].setdefault(sname, {})[f] = {
                "abs_err_near_p50_mm": round(float(np.median(err[near])) * 1e3, 3) if near.any() else None,
                "abs_err_near_p99_mm": round(float(np.quantile(err[near], 0.99)) * 1e3, 2) if near.any() else None,
                "abs_err_near_max_mm": round(float(err[near].max()) * 1e3, 2) if near.any() else None,
                "label_agreement_grid_vs_mesh": round(float((cg.body == cm.body).mean()), 4),
            }
            a = label_agreement(cm.body, ref)
            a["object_agreement"] = float((cm.object == seq.contact.object).mean())
            a["disagreements"] = disagreement_summary(cm.signed_distance, cm.body, ref, surf.body_names)
            out["agreement"].setdefault(sname, {})[f] = a
            out["sensitivity"].setdefault(sname, {})[f] = {
                f"{c * 100:.0f}cm": round(label_agreement(body_contact_labels(cm.signed_distance, c, 0.10), ref)
                                          ["agreement"], 4) for c in (0.02, 0.03, 0.04)}  # fmt: skip
    for sname, per in out["agreement"].items():
        n = sum(v["n"] for v in per.values())
        out["agreement"][sname]["pooled"] = {
            "agreement": sum(v["agreement"] * v["n"] for v in per.values()) / n,
            "agreement_pos": sum(v["agreement_pos"] * v["n_pos"] for v in per.values()) / sum(v["n_pos"] for v in per.values()),
            "agreement_neg": sum(v["agreement_neg"] * v["n_neg"] for v in per.values()) / sum(v["n_neg"] for v in per.values()),
            "n": n, "target": 0.85,
        }  # fmt: skip

    # ---------------------------------------------------------------- report
    con = Console(width=170)
    t = Table(title=f"features throughput (1 thread, {args.frames} frames, 52 bodies)")
    for c in ("body geometry", "samples", "grid distances fps/core (wall)", "all features fps/core (wall)",
              "exact mesh fps/core", "mesh/grid cost"):
        t.add_column(c, justify="right")
    for sname, r in out["throughput"].items():
        t.add_row(sname, str(r["samples"]), f"{r['grid_distance_fps_per_core']:,} ({r['grid_distance_fps_wall']:,})",
                  f"{r['grid_features_fps_per_core']:,} ({r['grid_features_fps_wall']:,})",
                  f"{r['mesh_distance_fps_per_core']:,}", f"{r['mesh_over_grid_cost']}x")
    con.print(t)
    t = Table(title="agreement with InterMimic contact_human where theirs is +-1 (exact mesh path)")
    for c in ("body geometry", "file", "agree", "on +1", "on -1", "n", "object", "2/3/4 cm", "grid err p50/p99/max mm"):
        t.add_column(c, justify="right")
    for sname, per in out["agreement"].items():
        for f, a in per.items():
            if f == "pooled":
                t.add_row(sname, "[b]pooled[/b]", f"[b]{a['agreement']:.3f}[/b]", f"{a['agreement_pos']:.3f}",
                          f"{a['agreement_neg']:.3f}", str(a["n"]), "", "", "")
                continue
            s = out["sensitivity"][sname][f]
            ga = out["grid_accuracy"][sname][f]
            t.add_row(sname, f, f"{a['agreement']:.3f}", f"{a['agreement_pos']:.3f}", f"{a['agreement_neg']:.3f}",
                      str(a["n"]), f"{a['object_agreement']:.3f}", "/".join(f"{v:.2f}" for v in s.values()),
                      f"{ga['abs_err_near_p50_mm']}/{ga['abs_err_near_p99_mm']}/{ga['abs_err_near_max_mm']}")
    con.print(t)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS, json.dumps(out, indent=1))
    con.print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
