"""Retargeting to the G1: ours (batched whole-sequence Gauss-Newton) vs the GMR-style mink baseline, side by side.

Inputs (real fixtures, ../shared/fixtures): the InterMimic .pt clips (table carry x2, chair, plastic box) and the
BEHAVE backpack sequence (1,981 frames), converted with ``interprior.datasets``.  Both methods get the same sequences, the same
object SDF grids (built once per object beforehand, timed separately) and are scored by the same metrics
(``interprior.retarget.metrics``).  Timing: CPU seconds of this process (``time.process_time``, torch single
threaded) for the retarget itself -- targets, solve and MuJoCo FK of the output -- per core; metrics and contact
recomputation are excluded (reported separately).

    python benchmarks/bench_retarget.py [--only-intermimic] [--reps 1]

Prints a rich table and writes ``benchmarks/results/retarget.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch

from interprior.atomic import atomic_write_text
from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES

ROOT = Path(__file__).resolve().parents[1]
FIX = (ROOT / ".." / "shared" / "fixtures").resolve()
CLIPS = ("OMOMO_new/sub2_largetable_000.pt", "OMOMO_new/sub2_woodchair_010.pt", "OMOMO/sub8_plasticbox_005.pt",
         "OMOMO_retarget/sub2_largetable_000.pt")  # fmt: skip
COLUMNS = ("frames", "cpu_s", "frames_per_s", "frames_per_s_median", "contact_error_m", "foot_sliding_frac", "pen_floor_frac",
           "pen_floor_max_m", "pen_object_frac", "pen_object_max_m", "keypoint_error_m", "jerk_rad_s3",
           "max_dof_vel_rad_s", "self_collision_frac", "limit_violation_frac")  # fmt: skip


def load_inputs(only_intermimic: bool):
    from interprior.datasets import behave, intermimic
    from interprior.datasets.common import ConvertOptions, SourceItem

    seqs, objs = [], {}
    root = FIX / "intermimic"
    for rel in CLIPS:
        conv = intermimic.convert(SourceItem(key=rel, path=str(root / rel), info={"root": str(root)}),
                                  ConvertOptions(objects_dir=str(root / "assets" / "objects")))  # fmt: skip
        seqs += conv.sequences
        objs.update(conv.objects)
    if not only_intermimic:
        o = ConvertOptions()
        conv = behave.convert(behave.discover(FIX / "behave", o)[0], o)
        seqs += conv.sequences
        objs.update(conv.objects)
    return seqs, objs


def run_method(method: str, seqs, objs, grids, reps: int) -> tuple[dict, dict]:
    from interprior.retarget.metrics import retarget_metrics, summarize
    from interprior.retarget.pipeline import RetargetConfig, retarget_sequences
    from interprior.retarget.robot import load_robot

    names = [list(INTERMIMIC_BODY_NAMES)] * len(seqs)
    cfg = RetargetConfig(method=method, contacts=False, metrics=False)
    robot = load_robot(cfg.robot)
    res, cpu, walls = None, [], []
    for _ in range(reps):
        t0, w0 = time.process_time(), time.perf_counter()
        res = retarget_sequences(seqs, names, objs, cfg, grids)
        cpu.append(time.process_time() - t0)
        walls.append(time.perf_counter() - w0)
    best, wall = min(cpu), min(walls)
    per = {r.sequence.sequence_id: retarget_metrics(r.sequence, s, names[0], robot, grids.get(s.meta.object_id))
           for r, s in zip(res, seqs, strict=True)}  # fmt: skip
    summ = summarize(per)
    frames = sum(s.num_frames for s in seqs)
    med = statistics.median(cpu)
    summ.update(frames=frames, cpu_s=best, wall_s=wall, frames_per_s=frames / best, cpu_s_reps=cpu,
                cpu_s_median=med, frames_per_s_median=frames / med)  # fmt: skip
    return summ, per


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only-intermimic", action="store_true")
    ap.add_argument("--reps", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from interprior.retarget.robot import load_robot, object_sdf_grid
    from rich.console import Console
    from rich.table import Table

    seqs, objs = load_inputs(args.only_intermimic)
    load_robot("g1")
    t0 = time.process_time()
    grids = {oid: object_sdf_grid(m) for oid, m in objs.items()}
    t_grid = time.process_time() - t0
    rows, per = {}, {}
    for method in ("gmr", "ours"):
        rows[method], per[method] = run_method(method, seqs, objs, grids, args.reps)
    table = Table(title=f"retarget to G1: {len(seqs)} sequences, {rows['ours']['frames']} frames (CPU s, 1 thread)")
    table.add_column("metric")
    table.add_column("GMR-style mink", justify="right")
    table.add_column("ours (batched GN)", justify="right")
    for c in COLUMNS:
        table.add_row(c, *[f"{rows[m][c]:.4g}" if isinstance(rows[m].get(c), float) else str(rows[m].get(c))
                           for m in ("gmr", "ours")])  # fmt: skip
    Console().print(table)
    seq_table = Table(title="ours per sequence (object penetration = any collision sample > 1 cm inside)")
    for c in ("sequence", "frames", "pen_object_frac", "pen_object_max_m", "contact_error_m", "foot_sliding_frac",
              "pen_floor_max_m"):  # fmt: skip
        seq_table.add_column(c, justify="left" if c == "sequence" else "right")
    for sid, m in per["ours"].items():
        seq_table.add_row(sid, str(m["frames"]), *[f"{m[c]:.4g}" for c in ("pen_object_frac", "pen_object_max_m",
                          "contact_error_m", "foot_sliding_frac", "pen_floor_max_m")])  # fmt: skip
    Console().print(seq_table)
    Console().print(f"object SDF grids (once per object, shared by both): {t_grid:.2f} CPU s for {len(grids)} objects")
    out = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "torch": torch.__version__, "sdf_grid_cpu_s": t_grid, "rows": rows, "per_sequence": per,
           "note": "cpu_s = time.process_time() of retarget_sequences (targets + solve + MuJoCo FK), best of reps "
                   "(cpu_s_reps: every rep, the first includes loading the numba kernels from their on-disk cache)"}
    path = ROOT / "benchmarks" / "results" / "retarget.json"
    atomic_write_text(path, json.dumps(out, indent=1, default=float))
    print(f"wrote {path}")
    ours, gmr = rows["ours"], rows["gmr"]
    verdict = {
        "contact_error": ours["contact_error_m"] < gmr["contact_error_m"],
        "foot_sliding": ours["foot_sliding_frac"] <= gmr["foot_sliding_frac"],
        "penetration": ours["pen_object_frac"] <= gmr["pen_object_frac"] and ours["pen_floor_frac"] <= gmr["pen_floor_frac"],
        "speed": ours["frames_per_s"] >= gmr["frames_per_s"],
        "speed_1000fps": ours["frames_per_s_median"] >= 1000,
        "no_object_penetration_beyond_1cm": ours["pen_object_frac"] == 0.0,
    }
    print("ours better/at least as good:", json.dumps(verdict))



if __name__ == "__main__":
    main()
