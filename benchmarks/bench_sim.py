"""Simulator benchmark: env steps/s per core (physics + observation + goals + reward) vs raw ``mj_step`` of the
same compiled model, for the SMPL-X humanoid + box and the 39-body G1 + box, N = 1, 64, 1024 envs.

One env-step = one 1/30 s control step = 2 physics steps of 1/60 s.  "Per core" = env-steps per CPU-second
(``process_time``) with one simulator thread and ``torch.set_num_threads(1)``.  References: the procedural
walk-and-lift clip (humanoid, kinematic reference) and a recorded G1 stand-and-hold clip; actions = the reference's
next-frame joint targets.  Raw physics steps the same model with the same targets, resetting every 90 steps, with
no observation/reward work, twice: from the reference states (``raw``, the issue's comparison) and from RSI states
with the env's reset noise (``raw RSI``: the noisy starts take about twice the solver iterations, and the env's own
physics runs at that cost).  ``env physics`` is the CPU time inside ``backend.step`` during the env steps, ``env
other`` the rest of the env step (kernels, masks, resets, Python).

Targets (issue 8): env >= 80 % of raw physics throughput; observation + reward <= 5 us per env-step at N = 1024.

The kernel parts (best of ``KERNEL_REPEATS`` blocks; the env and raw rows best of ``REPEATS``) are timed twice in
the same process, with the env's default fused numba kernels (:mod:`interprior.sim._fused_numba`,
:mod:`interprior.sim._fused_reward`) and with the torch reference kernels, so their ratio holds even on a loaded
machine: state read (backend arrays -> HoiState + SDF lookup; fused: :mod:`interprior.sim._fused_state`), x_t,
goals (goal frame indices + task masks + residual + masked and full tokens, i.e. ``env._observe`` minus x_t; task
"random", and "full" as in Stage I), reward + terminations (fused: tracking, contact, termination and hand terms).
The env runs with bfloat16 goal tokens (``EnvConfig.goal_dtype = "bfloat16"``, an option: the default is float32);
"goals f32" / "all f32" time the same fused kernels writing float32 tokens (the default), the torch reference
kernels write float32 tokens.

Usage: ``python benchmarks/bench_sim.py [--quick] [--sizes 1024]``; prints a rich table and writes
``benchmarks/results/sim.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import inspect
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from interprior.procedural import walk_and_lift
from interprior.sim.backend import MujocoCBackend
from interprior.sim.control import action_map_for
from interprior.sim.env import EnvConfig, HoiVecEnv, observation_and_goals
from interprior.sim.observations import observation_vector
from interprior.sim.playback import record_rollout
from interprior.sim.reset import MotionLibrary, noisy_reset_state
from interprior.sim.scene import BoxObject, build_embodiment_scene

RESULTS = Path(__file__).resolve().parent / "results" / "sim.json"


def humanoid_case():
    seq, mesh, _ = walk_and_lift()
    half = tuple(float(x) for x in (mesh.vertices.max(0) - mesh.vertices.min(0)) / 2)
    scene = build_embodiment_scene("smplx_humanoid", BoxObject(half))
    return scene, MotionLibrary.from_sequences([seq], scene, "body_quat")


def g1_case():
    from interprior.embodiments import g1_constants as C

    scene = build_embodiment_scene("g1_39", BoxObject((0.2, 0.2, 0.2)))
    q = scene.model.qpos0.copy()
    q[scene.root_qpos_adr + 2] = C.STAND_ROOT_HEIGHT
    q[scene.actuator_qpos_adr] = [C.STAND_JOINT_POS.get(j, 0.0) for j in C.JOINT_NAMES]
    q[scene.object_qpos_adr:scene.object_qpos_adr + 3] = [0.45, 0.0, 0.2]
    seq = record_rollout(scene, q, q[scene.actuator_qpos_adr], 120, "g1_hold", "g1_39")
    return scene, MotionLibrary.from_sequences([seq], scene, "hinge")


REPEATS = 3
#: blocks for the kernel parts (cheap next to physics; the best of more blocks is steadier on a shared machine)
KERNEL_REPEATS = 12


@contextlib.contextmanager
def torch_reward_kernels():
    """Within: the env's reward + terminations run their torch reference code (``rewards.tracking_reward`` and
    ``terminations.compute_terminations`` with ``fused=False``) instead of the fused numba kernels."""
    import interprior.sim.env as env_mod
    from interprior.sim import rewards as RW

    # (a tracking_reward without ``fused``, before the fused contact errors: its tracking_errors has the switch)
    name = "tracking_reward" if "fused" in inspect.signature(RW.tracking_reward).parameters else "tracking_errors"
    tr, ct = getattr(RW, name), env_mod.compute_terminations
    setattr(RW, name, functools.partial(tr, fused=False))
    env_mod.compute_terminations = functools.partial(ct, fused=False)
    try:
        yield
    finally:
        setattr(RW, name, tr)
        env_mod.compute_terminations = ct


def timed(fn, steps: int, repeats: int = REPEATS) -> tuple[float, float]:
    """Best of ``repeats`` blocks of ``steps`` calls: (wall s, CPU s) of the block with the least CPU time (the machine
    this runs on is shared; the best block is the least disturbed one)."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            fn()
        w, c = time.perf_counter() - w0, time.process_time() - c0
        if c < best[1]:
            best = (w, c)
    return best


def bench_case(name: str, scene, lib: MotionLibrary, n: int, steps: int) -> dict:
    env = HoiVecEnv(scene, lib, EnvConfig(num_envs=n, nthread=1, seed=0, goal_dtype="bfloat16"), action_map_for(scene, "joint"))
    env.reset()
    act = scene.actuator_qpos_adr

    def env_step():
        idx = lib.global_index(env.seq, env.t + 1).numpy()
        env.step(torch.as_tensor(lib.qpos[idx][:, act], dtype=torch.float32))

    env_step()  # warm-up
    # the env's own physics: CPU time inside backend.step during the timed env steps (the rest is the env's overhead)
    phys = {"cpu": 0.0}
    backend_step = env.backend.step

    def physics_step(ctrl):
        c0 = time.process_time()
        backend_step(ctrl)
        phys["cpu"] += time.process_time() - c0

    env.backend.step = physics_step
    blocks = []
    for _ in range(REPEATS):  # as timed(), keeping the physics share of the chosen block
        phys["cpu"] = 0.0
        blocks.append((*timed(env_step, steps, repeats=1), phys["cpu"]))
    env.backend.step = backend_step
    env_wall, env_cpu, env_phys_cpu = min(blocks, key=lambda b: b[1])
    # observation + goals + reward alone, on the current state (no physics)
    state = env.read_state()
    f = env.backend.fields()
    tq = torch.as_tensor(f["qfrc_actuator"][:, env._act_dof], dtype=torch.float32)
    qv = torch.as_tensor(f["qvel"][:, env._act_dof], dtype=torch.float32)

    def kernels(fused: bool = True):
        s = env.read_state(fused)
        env._observe(s)
        env._rewards(s, tq, qv)

    # the parts: state read (+ SDF), x_t, goals (reference indices + residual + tokens), reward + terminations;
    # fused numba kernels (the env's default) and the torch reference kernels, same state, same process
    fused_kernel = env._kernel
    torch_kernel = functools.partial(observation_and_goals, fused=False)
    parts = {}
    for tag, kern, fused in (("", fused_kernel, True), ("_torch", torch_kernel, False)):
        env._kernel = kern
        with contextlib.nullcontext() if fused else torch_reward_kernels():
            _, parts["kern" + tag] = timed(lambda f=fused: kernels(f), steps, KERNEL_REPEATS)
        _, parts["obs" + tag] = timed(lambda f=fused: observation_vector(state, f), steps, KERNEL_REPEATS)
        _, parts["goal" + tag] = timed(lambda: env._observe(state), steps, KERNEL_REPEATS)
        parts["goal" + tag] -= parts["obs" + tag]
    # the same fused kernels with float32 goal tokens (EnvConfig.goal_dtype "float32", the default)
    env._kernel = functools.partial(observation_and_goals, fused=True, goal_dtype=torch.float32)
    _, parts["kern_f32"] = timed(kernels, steps, KERNEL_REPEATS)
    _, parts["goal_f32"] = timed(lambda: env._observe(state), steps, KERNEL_REPEATS)
    parts["goal_f32"] -= parts["obs"]
    env._kernel = fused_kernel
    task, env.cfg.task = env.cfg.task, "full"  # Stage I's goals: all revealed (masked tokens = full tokens)
    _, parts["goal_full"] = timed(lambda: env._observe(state), steps, KERNEL_REPEATS)
    parts["goal_full"] -= parts["obs"]
    env.cfg.task = task
    _, read_cpu = timed(env.read_state, steps, KERNEL_REPEATS)  # fused numba (the default) and the torch reference, same state
    _, read_cpu_torch = timed(lambda: env.read_state(fused=False), steps, KERNEL_REPEATS)
    _, rew_cpu = timed(lambda: env._rewards(state, tq, qv), steps, KERNEL_REPEATS)
    with torch_reward_kernels():
        _, rew_cpu_torch = timed(lambda: env._rewards(state, tq, qv), steps, KERNEL_REPEATS)
    # raw physics: the same model and targets, from the reference states (noise-free) and, as the env starts its
    # episodes, from RSI states with the env's reset noise (its solver works harder there: more iterations)
    starts = lib.global_index(*lib.sample_starts(n, torch.Generator().manual_seed(0))).numpy()
    noisy = noisy_reset_state(lib, scene, torch.as_tensor(starts), env.cfg.reset_noise, torch.Generator().manual_seed(0))

    def raw_case(qpos, qvel):
        raw = MujocoCBackend(scene, n, nthread=1)
        raw.set_state(np.arange(n), qpos, qvel)
        t = {"k": 0}

        def raw_step():
            t["k"] += 1
            idx = np.minimum(starts + t["k"], lib.num_frames - 1)
            raw.step(lib.qpos[idx][:, act])
            if t["k"] % 90 == 0:
                raw.set_state(np.arange(n), qpos, qvel)

        raw_step()
        return timed(raw_step, steps)

    raw_wall, raw_cpu = raw_case(lib.qpos[starts], lib.qvel[starts])
    _, raw_rsi_cpu = raw_case(*noisy)
    es = n * steps
    return {
        "case": name, "num_envs": n, "steps": steps,
        "raw_env_steps_per_s_per_core": es / raw_cpu, "env_env_steps_per_s_per_core": es / env_cpu,
        "env_fraction_of_raw": raw_cpu / env_cpu,
        "raw_us_per_env_step": 1e6 * raw_cpu / es, "env_us_per_env_step": 1e6 * env_cpu / es,
        "raw_rsi_us_per_env_step": 1e6 * raw_rsi_cpu / es, "env_fraction_of_raw_rsi": raw_rsi_cpu / env_cpu,
        "env_physics_us_per_env_step": 1e6 * env_phys_cpu / es,
        "env_overhead_us_per_env_step": 1e6 * (env_cpu - env_phys_cpu) / es,
        "obs_reward_us_per_env_step": 1e6 * parts["kern"] / es,
        "read_state_us": 1e6 * read_cpu / es, "torch_read_state_us": 1e6 * read_cpu_torch / es,
        "obs_xt_us": 1e6 * parts["obs"] / es, "goals_us": 1e6 * parts["goal"] / es,
        "reward_us": 1e6 * rew_cpu / es, "torch_reward_us": 1e6 * rew_cpu_torch / es,
        "torch_obs_reward_us_per_env_step": 1e6 * parts["kern_torch"] / es,
        "torch_obs_xt_us": 1e6 * parts["obs_torch"] / es, "torch_goals_us": 1e6 * parts["goal_torch"] / es,
        "goals_task_full_us": 1e6 * parts["goal_full"] / es, "task": env.cfg.task, "goal_dtype": env.cfg.goal_dtype,
        "goals_f32_us": 1e6 * parts["goal_f32"] / es, "obs_reward_f32_us_per_env_step": 1e6 * parts["kern_f32"] / es,
        "env_wall_s": env_wall, "raw_wall_s": raw_wall,
        "obs_dim": int(env.get_observations()["obs"].shape[-1]),
        "goal_shape": list(env.get_observations()["goal"].shape[1:]),
    }


def _numba_version() -> str | None:
    try:
        import numba

        return numba.__version__
    except ImportError:
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024], help="numbers of envs N")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from rich.console import Console
    from rich.progress import track
    from rich.table import Table

    steps = {1: 10, 64: 2, 1024: 1} if args.quick else {1: 100, 64: 10, 1024: 2}
    plan = {n: steps.get(n, max(1, 2048 // n)) for n in args.sizes}
    rows = []
    cases = [("humanoid+box", humanoid_case), ("g1_39+box", g1_case)]
    jobs = [(c, n) for c in cases for n in plan]
    built = {}
    for (name, make), n in track(jobs, description="bench_sim"):
        if name not in built:
            built[name] = make()
        rows.append(bench_case(name, *built[name], n, plan[n]))
    table = Table(title="interprior sim: env-steps/s per core and µs per env-step (1 sim thread, torch 1 thread; "
                        "kernels fused numba, 'torch' = the torch reference kernels)")
    for col in ("case", "N", "raw mj_step /s", "env /s", "env/raw", "raw µs", "env/raw RSI", "raw RSI µs",
                "env physics µs", "env other µs", "read µs", "x_t µs", "goals µs",
                "reward µs", "all kernels µs", "goals µs (full)", "goals f32 µs", "all f32 µs", "torch read µs", "torch x_t µs", "torch goals µs",
                "torch reward µs", "torch all µs"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["case"], str(r["num_envs"]), f"{r['raw_env_steps_per_s_per_core']:,.0f}",
                      f"{r['env_env_steps_per_s_per_core']:,.0f}", f"{100 * r['env_fraction_of_raw']:.0f} %",
                      f"{r['raw_us_per_env_step']:.0f}", f"{100 * r['env_fraction_of_raw_rsi']:.0f} %",
                      f"{r['raw_rsi_us_per_env_step']:.0f}", f"{r['env_physics_us_per_env_step']:.0f}",
                      f"{r['env_overhead_us_per_env_step']:.1f}", f"{r['read_state_us']:.1f}", f"{r['obs_xt_us']:.1f}",
                      f"{r['goals_us']:.1f}", f"{r['reward_us']:.1f}", f"{r['obs_reward_us_per_env_step']:.1f}",
                      f"{r['goals_task_full_us']:.1f}", f"{r['goals_f32_us']:.1f}",
                      f"{r['obs_reward_f32_us_per_env_step']:.1f}", f"{r['torch_read_state_us']:.1f}",
                      f"{r['torch_obs_xt_us']:.1f}", f"{r['torch_goals_us']:.1f}", f"{r['torch_reward_us']:.1f}",
                      f"{r['torch_obs_reward_us_per_env_step']:.1f}")
    Console(width=200).print(table)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    out = {"benchmark": "sim", "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "torch": torch.__version__, "numba": _numba_version(), "quick": args.quick, "repeats": REPEATS,
           "load_average_1min": os.getloadavg()[0], "rows": rows, "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    from interprior.atomic import atomic_write_text

    atomic_write_text(RESULTS, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
