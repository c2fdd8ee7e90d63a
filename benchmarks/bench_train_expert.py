"""Acceptance benchmark of Stage I (NOT run in CI): train the InterMimic+ expert on ONE converted real sequence.

By default the real InterMimic fixture ``OMOMO_retarget/sub2_largetable_000.pt`` (152 frames, a person carrying a
table; InterMimic's own retarget to its simulation humanoid) is converted with ``interprior.datasets.intermimic``,
given its CoACD asset, retargeted to the G1 with ``interprior.retarget`` (``--embodiment smplx_humanoid`` trains the
humanoid on the conversion itself), then the expert trains for ``--minutes`` (default 55, the acceptance limit is
60) on this machine's cores.  The untrained policy is measured first, the trained one at the end:

* episode length (control steps) and r_track per step of the untrained, the trained and the zero-action policy on
  one 192-step rollout under training conditions (RSI noise, impulses, dynamics randomisation, the same exploration
  noise for all three): the acceptance rows; also r_track per step at equal time since each episode's start
  (its first 20 steps: a policy that survives into the harder frames is not penalised for them) and summed over an
  episode, and the same rows with the deterministic mean action;
* the training log's first iteration vs its last 10 % (biased: the first iteration only sees short episodes);
* full-reference evaluation (no noise, deterministic actions): success rate, tracked frames, E_h, E_o;
* throughput: env-steps/s over the whole iteration, collection-only env-steps/s, PPO update seconds (the load
  average is recorded too: other jobs on the same 2 cores slow both down).

Writes ``benchmarks/results/train_expert.json`` (or ``--results-name``), the learning curves PNG and the rollout
render under the run folder.  Usage: ``python benchmarks/bench_train_expert.py [--minutes 55] [--envs 64] [--out DIR]
[--sequence OMOMO_new/sub2_largetable_000.pt] [--embodiment smplx_humanoid] [--fixed-std] [--set JSON]``;
``--set`` applies further ``ExpertConfig`` overrides (saved in the results).  Settings that differ from Table B /
InterMimic are printed: Table B's lr 2e-5, 6 epochs and fixed std 0.055 are tuned for 4,096 envs x 32 steps = 131 k
samples per iteration; 64 envs on 2 cores make ~2,000x fewer samples per hour than one InterMimic day, so the run
uses residual actions, lr 5e-5, 2 epochs and a learned std starting at 0.3 (docs/training.md has the measurements).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / ".." / "shared" / "fixtures" / "intermimic"


def convert_fixture(out: Path, name: str = "OMOMO_new/sub2_largetable_000.pt", assets: bool = True) -> Path:
    from interprior.datasets.common import ConvertOptions
    from interprior.datasets.intermimic import convert_tensor, load_tensor

    from interprior.embodiments import get_embodiment
    from interprior.reference import schema as S
    from interprior.reference.io import write_corpus

    src = (FIXTURE / name).resolve()
    obj = src.stem.split("_")[-2]
    mesh = (FIXTURE / "assets" / "objects" / obj / f"{obj}.obj").resolve()
    conv = convert_tensor(load_tensor(src), src, ConvertOptions(), mesh, sequence_id=src.stem)
    seq = conv.sequences[0]
    seq.meta.embodiment = "smplx_humanoid"
    corpus = S.Corpus(embodiments={"smplx_humanoid": get_embodiment("smplx_humanoid").to_reference()},
                      objects=conv.objects, sequences={seq.sequence_id: seq}, attrs={"fps": 30.0})
    path = write_corpus(out, corpus)
    if assets:  # CoACD hulls, SDF and mass properties into /objects (cached by mesh sha256 under assets/)
        from interprior.assets_pipeline.corpus import fill_corpus_objects

        _, failures = fill_corpus_objects(path, Path(out).parent / "assets")
        if failures:
            raise RuntimeError(f"asset build failed: {failures}")
    return path


def retarget_fixture(human_corpus: Path, out: Path) -> Path:
    """The human reference retargeted to the G1 (``interprior retarget --to g1``), with its object asset."""
    from interprior.assets_pipeline.corpus import fill_corpus_objects
    from interprior.retarget.pipeline import retarget_file

    retarget_file(human_corpus, out, progress=False)  # RetargetConfig() targets the G1
    _, failures = fill_corpus_objects(out, Path(out).parent / "assets")
    if failures:
        raise RuntimeError(f"asset build failed: {failures}")
    return out


def rollout_stats(cfg, actor, steps: int = 192, seed: int = 123, zero: bool = False, noise: float | None = None,
                  horizon: int = 20) -> dict:
    """Episode length (control steps) and r_track of ``actor`` under training conditions (RSI noise, impulses,
    dynamics randomisation), measured the same way for every policy: ``cfg.num_envs`` fresh envs stepped ``steps``
    times, lengths of the episodes that ended.  ``noise``: the action std added to every policy's mean (default the
    run's initial exploration std ``cfg.ppo.init_std``, so a learned std does not count as progress; 0 = the
    deterministic mean).  ``zero``: the zero-action policy (residual mode: PD on the reference alone).

    ``track_matched`` is r_track per step at equal time since the episode's start: the mean over the first
    ``horizon`` steps of an episode of the per-step mean over the envs still running at that step, so a policy that
    survives into the harder frames is not penalised for them (the plain ``track`` mean over all steps is)."""
    import torch
    from interprior.train.expert import build_expert_env

    std = cfg.ppo.init_std if noise is None else noise
    _, venv, _ = build_expert_env(cfg, cfg.num_envs, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    td = venv.get_observations()
    lengths, track, returns = [], [], []
    run, run_track = torch.zeros(venv.num_envs), torch.zeros(venv.num_envs)
    by_age, age_count = torch.zeros(horizon), torch.zeros(horizon)
    with torch.inference_mode():
        for _ in range(steps):
            mean = torch.zeros(venv.num_envs, venv.num_actions) if zero else actor(td["policy"]).float()
            a = mean if zero or std == 0 else mean + std * torch.randn(mean.shape, generator=gen)
            td, _, dones, extras = venv.step(a)
            r_track = extras["reward_terms"]["track"].float()
            early = run < horizon
            age = run[early].long()
            by_age.index_add_(0, age, r_track[early])
            age_count.index_add_(0, age, torch.ones_like(r_track[early]))
            run += 1
            track.append(float(extras["log"]["/reward/track"]))
            run_track += r_track
            done = dones.bool()
            lengths += run[done].tolist()
            returns += run_track[done].tolist()
            run[done], run_track[done] = 0, 0
    seen = age_count > 0
    return {"episode_length": float(np.mean(lengths)) if lengths else float("nan"), "episodes": len(lengths),
            "track": float(np.nanmean(track)),
            "track_per_episode": float(np.mean(returns)) if returns else float("nan"),
            "track_matched": float((by_age[seen] / age_count[seen]).mean()), "matched_horizon": horizon,
            "track_by_age": (by_age / age_count.clamp(min=1)).tolist(), "envs_by_age": age_count.tolist(),
            "action_std": float(std)}


def reevaluate(run_dir: str, shapes: int, console) -> dict:
    """The same-rollout rows of a finished run, without training: its newest checkpoint, its untrained
    initialisation (rebuilt from the run's seed) and the zero-action policy, with ``shapes`` object variants."""
    from interprior.train.config import ExpertConfig
    from interprior.train.evaluate import load_actor
    from interprior.train.expert import ExpertTrainer, load_checkpoint
    from rich.table import Table

    from interprior.sim.object_variants import ShapeRandomization

    state, path = load_checkpoint(run_dir)
    if state is None:
        raise SystemExit(f"{run_dir}: no loadable checkpoint")
    trained, cfg = load_actor(state)
    cfg = ExpertConfig.from_dict(cfg.to_dict())
    cfg.shapes = ShapeRandomization(count=shapes)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cfg.out = tmp
        tr = ExpertTrainer(cfg, console=console)  # same seed: the run's untrained initialisation
        rc = tr.cfg
        res = {"checkpoint": str(path), "iteration": state.get("iteration"), "shapes": shapes,
               "untrained": rollout_stats(rc, tr.actor.eval()), "trained": rollout_stats(rc, trained),
               "zero_action": rollout_stats(rc, None, zero=True),
               "deterministic": {"untrained": rollout_stats(rc, tr.actor.eval(), noise=0.0),
                                 "trained": rollout_stats(rc, trained, noise=0.0)}}
    table = Table(title=f"{path.name}: same rollout, {shapes} object variants", title_justify="left")
    for c in ("metric", "untrained", "trained", "zero action"):
        table.add_column(c, justify="left" if c == "metric" else "right")
    for key, name in ROLLOUT_ROWS:
        table.add_row(name + f" (std {rc.ppo.init_std:g})",
                      *(f"{res[k][key]:.3f}" for k in ("untrained", "trained", "zero_action")))
    det = res["deterministic"]
    for key, name in ROLLOUT_ROWS:
        table.add_row(name + " (mean action)", f"{det['untrained'][key]:.3f}", f"{det['trained'][key]:.3f}", "")
    console.print(table)
    return res


ROLLOUT_ROWS = (("episode_length", "episode length (steps)"), ("track", "r_track per step"),
                ("track_matched", "r_track per step, first 20 steps of an episode"),
                ("track_per_episode", "r_track summed over an episode"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=55.0)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--lr", type=float, default=5e-5)
    ap.add_argument("--epochs", type=int, default=2, help="PPO epochs per iteration (InterMimic: 6)")
    ap.add_argument("--init-std", type=float, default=0.3, help="initial action std (InterMimic: exp(-2.9) = 0.055)")
    ap.add_argument("--fixed-std", action="store_true", help="keep the std fixed (InterMimic) instead of learning it")
    ap.add_argument("--action-mode", default="residual", choices=["absolute", "residual"],
                    help="PD targets absolute (paper) or reference-relative (fewer samples to a usable policy)")
    ap.add_argument("--residual-scale", type=float, default=0.5, help="rad per unit action in residual mode")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_expert"))
    ap.add_argument("--sequence", default="OMOMO_retarget/sub2_largetable_000.pt")
    ap.add_argument("--embodiment", default="g1", choices=["smplx_humanoid", "g1"],
                    help="g1: the converted sequence is retargeted to the G1 (interprior.retarget) before training")
    ap.add_argument("--results-name", default=None, help="file name under benchmarks/results/")
    ap.add_argument("--set", default="{}", help="more ExpertConfig overrides as JSON, e.g. "
                    "'{\"ppo\": {\"use_clipped_value_loss\": false}}' (printed and saved in the results)")
    ap.add_argument("--eval-run", default=None, help="only re-measure the same-rollout rows of a finished run folder")
    ap.add_argument("--shapes", type=int, default=0, help="with --eval-run: object variants in the rollouts")
    args = ap.parse_args()

    from interprior.train.config import ExpertConfig, apply_overrides
    from interprior.train.evaluate import evaluate_expert
    from interprior.train.expert import ExpertTrainer
    from rich.console import Console
    from rich.table import Table

    from interprior.atomic import atomic_write_text

    console = Console()
    if args.eval_run:
        res = reevaluate(args.eval_run, args.shapes, console)
        dest = REPO / "benchmarks" / "results" / (args.results_name or "train_expert_reeval.json")
        dest.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(dest, json.dumps(res, indent=1))
        console.print(f"wrote {dest}")
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    corpus = convert_fixture(out / "corpus.h5", args.sequence)
    if args.embodiment == "g1":
        corpus = retarget_fixture(corpus, out / "corpus_g1.h5")
    cfg = apply_overrides(ExpertConfig(), {"corpus": str(corpus), "out": str(out / "run"), "num_envs": args.envs,
                                           "embodiment": args.embodiment,
                                           "max_iterations": 100000, "max_minutes": args.minutes,
                                           "save_interval": 10, "action_mode": args.action_mode,
                                           "residual_scale": args.residual_scale,
                                           "ppo": {"learning_rate": args.lr, "num_learning_epochs": args.epochs,
                                                   "init_std": args.init_std, "learn_std": not args.fixed_std}})
    extra = json.loads(args.set)
    cfg = apply_overrides(cfg, extra, "--set")
    console.print(f"[bold]bench_train_expert[/]: {args.sequence}, {args.envs} envs, {args.minutes:g} min; "
                  f"changed from Table B / InterMimic: learning_rate {args.lr:g} (2e-5), epochs {args.epochs} (6), "
                  f"action_mode {args.action_mode} (absolute), std {args.init_std:g} "
                  f"{'fixed' if args.fixed_std else 'learned'} (0.055 fixed); --set {extra}")
    tr = ExpertTrainer(cfg, console=console)
    tr.save()  # iteration 0 = the untrained policy
    run_cfg = tr.cfg
    untrained_actor = copy.deepcopy(tr.actor).eval()
    same_untrained = rollout_stats(run_cfg, untrained_actor)
    same_zero = rollout_stats(run_cfg, None, zero=True)
    tr.actor.train()
    untrained = evaluate_expert(cfg.out, corpus, out=out / "eval_untrained", render=False, console=console)
    t0 = time.perf_counter()
    summary = tr.train()
    wall = time.perf_counter() - t0
    trained = evaluate_expert(cfg.out, corpus, out=out / "eval_trained", console=console)
    same_trained = rollout_stats(run_cfg, tr.actor.eval())
    det = {"untrained": rollout_stats(run_cfg, untrained_actor, noise=0.0),
           "trained": rollout_stats(run_cfg, tr.actor.eval(), noise=0.0)}
    hist = tr.history
    tail = hist[-max(1, len(hist) // 10):]

    def mean(rows, key):
        v = np.array([r.get(key, math.nan) for r in rows], dtype=float)
        return float(np.nanmean(v)) if np.isfinite(v).any() else math.nan

    first = hist[0]
    res = {
        "sequence": args.sequence, "embodiment": args.embodiment, "envs": args.envs, "minutes": wall / 60,
        "iterations": summary["iterations"],
        "env_steps": summary["env_steps"], "learning_rate": args.lr, "epochs": args.epochs,
        "init_std": args.init_std, "learn_std": not args.fixed_std,
        "action_mode": args.action_mode, "residual_scale": args.residual_scale, "overrides": extra,
        "load_average_at_end": __import__("os").getloadavg()[0],
        "train_episode_length": {"untrained": first["episode_length"], "trained": mean(tail, "episode_length")},
        "train_track_reward": {"untrained": first["track"], "trained": mean(tail, "track")},
        "train_reward": {"untrained": first["reward"], "trained": mean(tail, "reward")},
        "same_conditions": {"untrained": same_untrained, "trained": same_trained, "zero_action": same_zero},
        "same_conditions_mean_action": det,
        "eval_untrained": untrained["overall"], "eval_trained": trained["overall"],
        "eval_tracked_frames": {"untrained": untrained["per_sequence"][0]["tracked_frames"],
                                "trained": trained["per_sequence"][0]["tracked_frames"]},
        "env_steps_per_s": mean(hist, "steps_per_s"), "collect_env_steps_per_s": mean(hist, "collect_steps_per_s"),
        "update_s": mean(hist, "update_s"), "collect_s": mean(hist, "collect_s"),
        "learning_curves": str(Path(cfg.out) / "learning_curves.png"), "render": trained.get("render"),
    }
    table = Table(title="Stage I expert: untrained vs trained", title_justify="left")
    for c in ("metric", "untrained", "trained"):
        table.add_column(c, justify="left" if c == "metric" else "right")
    rows = [("episode length, same rollout for both (steps)", same_untrained["episode_length"],
             same_trained["episode_length"]),
            ("r_track per step, same rollout for both", same_untrained["track"], same_trained["track"]),
            ("r_track per step, first 20 steps of an episode, same rollout", same_untrained["track_matched"],
             same_trained["track_matched"]),
            ("r_track summed over an episode, same rollout", same_untrained["track_per_episode"],
             same_trained["track_per_episode"]),
            *((name + ", same rollout, mean action", det["untrained"][key], det["trained"][key])
              for key, name in ROLLOUT_ROWS),
            ("episode length (training log: 1st iteration vs last 10 %)", *res["train_episode_length"].values()),
            ("r_track per step (train conditions)", *res["train_track_reward"].values()),
            ("reward per step (train conditions)", *res["train_reward"].values()),
            ("eval tracked frames (of 152)", *res["eval_tracked_frames"].values()),
            ("eval success rate", untrained["overall"]["success_rate"], trained["overall"]["success_rate"]),
            ("eval E_h (m)", untrained["overall"]["E_h_m"], trained["overall"]["E_h_m"]),
            ("eval E_o (m)", untrained["overall"]["E_o_m"], trained["overall"]["E_o_m"])]
    for name, a, b in rows:
        table.add_row(name, f"{a:.3f}", f"{b:.3f}")
    console.print(table)
    console.print(f"zero-action policy (PD on the reference alone), same rollout: episode length "
                  f"{same_zero['episode_length']:.1f} steps, r_track {same_zero['track']:.3f}")
    console.print(f"{res['iterations']} iterations, {res['env_steps']:,} env-steps in {res['minutes']:.1f} min: "
                  f"{res['env_steps_per_s']:,.0f} env-steps/s overall, {res['collect_env_steps_per_s']:,.0f} while "
                  f"collecting; PPO update {res['update_s']:.2f} s / iteration ({args.envs * cfg.ppo.horizon} samples "
                  f"x {cfg.ppo.num_learning_epochs} epochs, bf16)")
    dest = REPO / "benchmarks" / "results" / (args.results_name or "train_expert.json")
    dest.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest, json.dumps(res, indent=1))
    console.print(f"wrote {dest}")


if __name__ == "__main__":
    main()
