"""Embodiment speed: forward kinematics frames/s for the G1 (29 and 39 bodies) and the SMPL-X humanoid.

Backends (interprior.embodiments.kinematics.forward_kinematics): ``mujoco`` = one ``mj_kinematics`` per frame,
``array`` = numpy tree walk vectorised over frames, ``torch`` = the same on torch (CPU here; GPU with --device).
Single thread (``torch.set_num_threads(1)``), best of ``--repeats`` runs.  Also: ``mj_step`` steps/s of each model
standing on a floor under PD hold.  Prints a rich table and writes ``benchmarks/results/embodiments.json``.

    python benchmarks/bench_embodiments.py [--frames 20000] [--repeats 3] [--device cpu|cuda]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from interprior.atomic import atomic_write_text
from interprior.embodiments import get_embodiment
from interprior.embodiments.kinematics import forward_kinematics
from interprior.geometry import rotations as R

RESULTS = Path(__file__).resolve().parent / "results" / "embodiments.json"


def _qpos(m, n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    q = np.tile(m.qpos0, (n, 1))
    q[:, :3] = rng.normal(size=(n, 3))
    q[:, 3:7] = R.quat_normalize(rng.normal(size=(n, 4)))
    lo, hi = m.jnt_range[1:].T
    q[:, 7:] = rng.uniform(lo, hi, size=(n, m.nq - 7))
    return q


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_fk(name: str, frames: int, repeats: int, device: str) -> list[dict]:
    m = get_embodiment(name).compile()
    q = _qpos(m, frames)
    qt = torch.tensor(q, device=device)
    rows = []
    for backend, run in (
        ("mujoco (mj_kinematics loop)", lambda: forward_kinematics(m, q, backend="mujoco")),
        ("array numpy (batched)", lambda: forward_kinematics(m, q, backend="array")),
        (f"array torch {device} (batched)", lambda: (forward_kinematics(m, qt), torch.cuda.synchronize()
                                                     if device == "cuda" else None)),
    ):
        run()  # warm-up
        sec = _best(run, repeats)
        rows.append({"embodiment": name, "what": f"FK {backend}", "frames": frames, "bodies": m.nbody - 1,
                     "frames_per_s": frames / sec, "us_per_frame": 1e6 * sec / frames})
    return rows


def bench_step(name: str, seconds: float) -> dict:
    e = get_embodiment(name)
    spec = e.build_spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    m = spec.compile()
    d = mujoco.MjData(m)
    if m.nkey:
        mujoco.mj_resetDataKeyframe(m, d, 0)
    n = round(seconds / m.opt.timestep)
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    sec = time.perf_counter() - t
    return {"embodiment": name, "what": f"mj_step standing, dt={m.opt.timestep:.4g} s", "frames": n,
            "bodies": m.nbody - 1, "frames_per_s": n / sec, "us_per_frame": 1e6 * sec / n,
            "realtime_factor": n * m.opt.timestep / sec}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for name in ("g1", "g1_39", "smplx_humanoid"):
        rows += bench_fk(name, args.frames, args.repeats, args.device)
    for name in ("g1", "smplx_humanoid"):
        rows.append(bench_step(name, 2.0))

    from rich.console import Console
    from rich.table import Table

    table = Table("embodiment", "what", "bodies", "frames", "frames/s", "µs/frame", title="bench_embodiments")
    for r in rows:
        table.add_row(r["embodiment"], r["what"], str(r["bodies"]), str(r["frames"]), f"{r['frames_per_s']:,.0f}",
                      f"{r['us_per_frame']:.2f}")
    Console().print(table)
    meta = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
            "mujoco": mujoco.__version__, "torch": torch.__version__, "threads": 1, "device": args.device,
            "cpu_count": __import__("os").cpu_count()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps({"meta": meta, "results": rows}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
