"""Converter throughput: frames/s on one core per converter, joints-only and with body vertices.

Inputs: synthetic source trees written by ``interprior.datasets.fixtures`` (exact source layouts) plus the real
fixtures when ``../shared/fixtures`` exists (BEHAVE Date01_Sub01_backpack_back, the InterMimic .pt files).
"joints" = no body-model files (mean-shape skeleton, FK only); "vertices" = synthetic official-layout model
files (``interprior.body_models.write_synthetic_models``) so the subject skeleton and LBS vertices (for the
floor) are computed. Discovery, file reading and source hashing are timed too (they are part of a conversion);
the corpus write is timed separately as one job. Target (issue 4): >= 100k frames/s/core joints-only.

Prints a rich table and writes ``benchmarks/results/datasets.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: BLAS and torch single-threaded
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared" / "fixtures").resolve()
TARGET = 100_000.0


def _time_convert(name: str, src: Path, options, repeats: int) -> tuple[float, float, int]:
    """Best and median of ``repeats`` whole conversions (discover + convert every item) after one untimed warm-up
    conversion of the first item; conversions under 50 ms are repeated until 0.5 s have passed (one 4-file
    InterMimic repeat is ~5 ms, and this VM's speed moves between seconds). Each repeat hashes its source files
    again (the per-process SHA-256 memo is cleared: a real run hashes every file once); memoised object meshes stay
    (a corpus has far more sequences than objects, so a real run parses each mesh once per worker)."""
    import statistics

    from interprior.datasets import common

    conv = common.get_converter(name)
    times: list[float] = []
    frames = 0
    conv.convert(conv.discover(src, options)[0], options)  # untimed: compiled-kernel cache loads, mesh parsing
    start = time.perf_counter()
    while len(times) < repeats or (times[0] < 0.05 and time.perf_counter() - start < 0.5):
        common._sha256_cached.cache_clear()
        t0 = time.perf_counter()
        items = conv.discover(src, options)
        frames = sum(s.num_frames for it in items for s in conv.convert(it, options).sequences)
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), frames


def _breakdown(T: int) -> list[dict]:
    """Where a SMPL-H conversion spends its time, stage by stage, on T frames (frames/s of each stage alone)."""
    import numpy as np
    from interprior.datasets import assemble, body
    from interprior.datasets.common import RX_PLUS_90
    from interprior.datasets.fixtures.motion import procedural

    from interprior.body_models import skeleton as SK
    from interprior.geometry import rotations as R
    from interprior.reference.schema import _continuous, unit_continuous

    gt = procedural(T, "smplh", 10, seed=1)
    rest = SK.mean_shape_rest_joints("smplh")
    bm = body.load_model("smplh", "male", None, 10, True)
    pw, tw = body.transform_params(gt.pose, gt.trans, rest[0], RX_PLUS_90, np.zeros(3))
    hb = body.humanoid_bodies("smplh", pw, tw, rest, body_model=bm)
    q32 = hb.body_quat.astype(np.float32)
    fast = R._numba_kernels()
    stages = {
        "params: axis change about J0 (body_models)": lambda: body.transform_params(gt.pose, gt.trans, rest[0],
                                                                                    RX_PLUS_90, np.zeros(3)),
        "FK + 52-body map (body_models)": lambda: body.humanoid_bodies("smplh", pw, tw, rest, body_model=bm),
        "quat normalize + sign continuity (compiled)": lambda: unit_continuous(q32),
        "quat normalize + sign continuity (numpy)": lambda: _continuous(R.quat_normalize(q32)),
        "quat normalize + sign continuity from float64 (make_sequence)": lambda: fast.normalize_continuous_f32(
            hb.body_quat),
        "angular velocity (rotations)": lambda: R.angular_velocity(q32, 30.0),
        "angular velocity, atan2 as one numpy call (make_sequence)": lambda: fast.angular_velocity_split(q32, 30.0),
        "153 hinge angles from SMPL axis-angles (compiled)": lambda: assemble.hinge_angles_from_smpl(pw, "smplh"),
        "153 hinge angles from body rotations (.pt path)": lambda: assemble.hinge_angles(hb.body_quat),
    }
    out = []
    for name, fn in stages.items():
        fn()
        best = min(_timed(fn) for _ in range(3))
        out.append({"converter": f"stage: {name}", "mode": "joints", "frames": T, "seconds": round(best, 4),
                    "frames_per_s_per_core": round(T / best, 1)})
    return out


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=3000, help="frames per synthetic sequence")
    ap.add_argument("--sequences", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "datasets.json"))
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from interprior.datasets.cli import convert_dataset
    from interprior.datasets.common import ConvertOptions
    from interprior.datasets.fixtures.behave import write_behave
    from interprior.datasets.fixtures.hodome import write_hodome_ground, write_hodome_legacy
    from interprior.datasets.fixtures.interact import write_interact
    from interprior.datasets.fixtures.omomo import write_omomo
    from rich.console import Console
    from rich.table import Table

    from interprior.atomic import atomic_write_text
    from interprior.body_models import write_synthetic_models

    F, N = args.frames, args.sequences
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        models = tmp / "models"
        write_synthetic_models(models, model_types=("smplh", "smplx"))
        write_omomo(tmp / "omomo", num_train=N, num_test=0, num_frames=F, with_mop=False)
        for k in range(N):
            write_behave(tmp / "behave", name=f"Date01_Sub0{k + 1}_boxsmall_hand", num_frames=F, gap=None)
        write_interact(tmp / "interact", "behave", num_sequences=N, num_frames=F)
        write_hodome_ground(tmp / "hodome", num_frames=2 * F)  # 60 fps source
        write_hodome_legacy(tmp / "hodome_legacy", num_frames=min(2 * F, 1200))  # per-frame JSON (slow by design)
        cases = [("omomo", tmp / "omomo"), ("behave", tmp / "behave"), ("interact", tmp / "interact" / "behave"),
                 ("hodome", tmp / "hodome"), ("hodome", tmp / "hodome_legacy")]  # fmt: skip
        if (SHARED / "behave").is_dir():
            cases.append(("behave", SHARED / "behave"))
        if (SHARED / "intermimic").is_dir():
            cases.append(("intermimic", SHARED / "intermimic"))
        # every joints-only row first: the vertex rows build (T, 10475, 3) arrays of hundreds of MB, after which the
        # process's heap slows the small InterMimic conversions (median 120k -> 65-85k frames/s, best unchanged)
        for mode in ("joints", "vertices"):
            for name, src in cases:
                label = f"{name} ({'real' if str(src).startswith(str(SHARED)) else src.name})"
                if name == "intermimic" and mode == "vertices":
                    continue  # the .pt files carry body positions; no body model is involved
                opts = ConvertOptions(body_models_dir=str(models) if mode == "vertices" else None)
                sec, med, frames = _time_convert(name, src, opts, args.repeats)
                rows.append({"converter": label, "mode": mode, "frames": frames, "seconds": round(sec, 4),
                             "frames_per_s_per_core": round(frames / sec, 1),
                             "median_frames_per_s_per_core": round(frames / med, 1)})
        # one whole job (convert + shard write + merge) on the largest synthetic set, joints-only
        t0 = time.perf_counter()
        rep = convert_dataset("interact", tmp / "interact" / "behave", tmp / "job.h5", jobs=1, progress=False)
        job_s = time.perf_counter() - t0
        rows.append({"converter": "interact job (convert+write+merge)", "mode": "joints", "frames": rep.frames,
                     "seconds": round(job_s, 4), "frames_per_s_per_core": round(rep.frames / job_s, 1)})

    rows += _breakdown(F * N)
    table = Table(title=f"converter throughput, 1 core ({platform.processor() or platform.machine()}, load average "
                        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    for col in ("converter", "mode", "frames", "seconds", "frames/s/core", "median", "target"):
        table.add_column(col, justify="right" if col not in ("converter", "mode") else "left")
    for r in rows:
        ok = "" if r["mode"] != "joints" or r["converter"].startswith("stage") else (
            "met" if r["frames_per_s_per_core"] >= TARGET else "below")
        table.add_row(r["converter"], r["mode"], str(r["frames"]), f"{r['seconds']:.3f}",
                      f"{r['frames_per_s_per_core']:,.0f}",
                      f"{r['median_frames_per_s_per_core']:,.0f}" if "median_frames_per_s_per_core" in r else "", ok)
    Console().print(table)
    result = {"benchmark": "datasets", "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(), "target_joints_frames_per_s_per_core": TARGET, "frames_per_sequence": F,
              "sequences": N, "python": platform.python_version(), "machine": platform.machine(), "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
