"""Body-model speed: joints-only FK frames/s (52 joints), humanoid-body mapping, and vertex LBS frames/s (SMPL-X).

* joints-only: ``BodyModel.forward`` = rest joints from betas once + batched rigid FK
  (``interprior.body_models.kinematics``; backends numba f64/f32 and the numpy fallback). Target >= 1M frames/s.
* vertices: ``BodyModel.vertices`` (smplx LBS) on a synthetic SMPL-X file in the official layout (10,475
  vertices, 55 joints), pose correctives in exact float32 and in bfloat16 (``corrective_precision``, see
  ``interprior/body_models/lbs.py``), and without correctives. Target >= 5k frames/s on one core.

One thread (``OMP_NUM_THREADS=1``, ``torch.set_num_threads(1)``), best of ``--repeats``. Prints a rich table and
writes ``benchmarks/results/body_models.json``.

    python benchmarks/bench_body_models.py [--frames 200000] [--vframes 2000] [--repeats 3] [--device cpu|cuda]
        [--body-models DIR]   (real licensed files instead of the synthetic SMPL-X)
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from interprior.atomic import atomic_write_text  # noqa: E402
from interprior.body_models import BodyModel, smpl_to_humanoid_bodies, write_synthetic_model  # noqa: E402
from interprior.body_models import skeleton as sk  # noqa: E402
from interprior.body_models.kinematics import forward_kinematics  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "body_models.json"


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best wall time and best process CPU time (s) over ``repeats`` runs after a warm-up.

    The CPU time is what one dedicated core would take; on a shared machine it is the fairer single-core figure.
    """
    fn()  # warm-up (numba compile, caches)
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        best, best_cpu = min(best, time.perf_counter() - t), min(best_cpu, time.process_time() - c)
    return best, best_cpu


def bench_joints(frames: int, repeats: int, seq_len: int = 10_000) -> list[dict]:
    """``frames`` in calls of ``seq_len`` frames (a long sequence): what a converter sees, and cache-friendly."""
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.5, (seq_len, 52, 3))
    trans = rng.normal(size=(seq_len, 3))
    rest = sk.MEAN_SHAPE_REST_JOINTS["smplh"]
    p32, t32 = pose.astype(np.float32), trans.astype(np.float32)
    calls = max(1, frames // seq_len)

    def rep(fn, n=calls):
        def run():
            for _ in range(n):
                fn()
        return run

    rows = []
    for label, fn, n in (
        ("FK 52 joints, numba float64", lambda: forward_kinematics(pose, rest, sk.SMPLH_PARENTS, trans,
                                                                   backend="numba"), calls),
        ("FK 52 joints, numba float32", lambda: forward_kinematics(p32, rest, sk.SMPLH_PARENTS, t32,
                                                                   dtype=np.float32, backend="numba"), calls),
        ("FK 52 joints, numpy float64 (fallback)",
         lambda: forward_kinematics(pose, rest, sk.SMPLH_PARENTS, trans, backend="numpy"), max(1, calls // 4)),
        ("smpl_to_humanoid_bodies (52 bodies, f64)",
         lambda: smpl_to_humanoid_bodies(pose, trans, rest_joints=rest, model_type="smplh"), calls),
    ):
        dt, cpu = _best(rep(fn, n), repeats)
        total = n * seq_len
        rows.append({"name": f"{label}, {seq_len}-frame calls", "frames": total, "seconds": dt,
                     "frames_per_s": total / dt, "cpu_seconds": cpu, "frames_per_cpu_s": total / cpu,
                     "target": 1e6})
    return rows


def bench_vertices(bm: BodyModel, frames: int, repeats: int, device: str) -> list[dict]:
    """Vertex LBS rows: both pose-corrective precisions (``corrective_precision`` "fp32" exact, "bf16" fast), full
    pose and OMOMO-style body-only pose, and correctives off. bf16 rows also record their max vertex deviation
    from the fp32 path on the same poses (m). Every call returns a fresh (frames, V, 3) array (250 MB for 2,000
    frames) whose first-touch page faults the OS charges to the call (17-200 µs per frame here, depending on
    whether huge pages need compaction); the "reused out=" row writes into one preallocated array instead."""
    rng = np.random.default_rng(1)
    pose = rng.normal(0, 0.4, (frames, bm.num_joints, 3))
    trans = rng.normal(size=(frames, 3))
    betas = rng.normal(size=bm.num_betas)
    body_only = pose.copy()
    body_only[:, 22:] = 0.0  # OMOMO-style: hands, jaw and eyes at zero
    rows = []
    exact = {}
    buf = np.empty((frames, bm.arrays.v_template.shape[0], 3), np.float32)
    for label, p, corr, prec, reuse in (
            ("full pose, correctives on, fp32", pose, True, "fp32", False),
            ("full pose, correctives on, bf16", pose, True, "bf16", False),
            ("full pose, correctives on, bf16, reused out=", pose, True, "bf16", True),
            ("body-only pose (hands/face 0), correctives on, fp32", body_only, True, "fp32", False),
            ("body-only pose (hands/face 0), correctives on, bf16", body_only, True, "bf16", False),
            ("full pose, correctives off", pose, False, "fp32", False)):
        def run(p=p, c=corr, prec=prec, reuse=reuse):
            return bm.vertices(p, trans, betas, pose_correctives=c, device=device, corrective_precision=prec,
                               out=buf if reuse else None)

        dt, cpu = _best(run, repeats)
        row = {"name": f"vertices {bm.model_type} V={bm.arrays.v_template.shape[0]}, {label}, {device}",
               "frames": frames, "seconds": dt, "frames_per_s": frames / dt, "cpu_seconds": cpu,
               "frames_per_cpu_s": frames / cpu, "target": 5e3, "corrective_precision": prec if corr else None}
        if corr and device == "cpu" and not reuse:
            v = run()[0]
            if prec == "fp32":
                exact[id(p)] = v
            else:
                row["max_abs_err_vs_fp32_m"] = float(np.abs(v - exact[id(p)]).max())
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--vframes", type=int, default=2_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--body-models", default=None)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = bench_joints(args.frames, args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.body_models
        if root is None:
            write_synthetic_model(tmp, "smplx", "neutral", "npz", num_shape_dirs=20)
            root = tmp
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            bm = BodyModel.load("smplx", "neutral", root, num_betas=10, flat_hand_mean=True)
        rows += bench_vertices(bm, args.vframes, args.repeats, args.device)
    from rich.console import Console
    from rich.table import Table

    table = Table(title="body models (1 thread)")
    for c in ("benchmark", "frames", "wall s", "frames/s", "frames/cpu-s", "target", "ok (cpu)", "max err vs fp32"):
        table.add_column(c)
    for r in rows:
        err = r.get("max_abs_err_vs_fp32_m")
        table.add_row(r["name"], str(r["frames"]), f"{r['seconds']:.3f}", f"{r['frames_per_s']:,.0f}",
                      f"{r['frames_per_cpu_s']:,.0f}", f"{r['target']:,.0f}",
                      "yes" if r["frames_per_cpu_s"] >= r["target"] else "no",
                      "" if err is None else f"{err * 1e6:.1f} µm")
    Console().print(table)
    out = {"load_average": os.getloadavg(), "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "cpu_count": os.cpu_count(), "torch": torch.__version__,
                       "device": args.device if args.device == "cpu" else torch.cuda.get_device_name()},
           "synthetic_model": args.body_models is None, "results": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
