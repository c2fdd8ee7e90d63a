"""Full-reference tracking evaluation of a Stage I expert (paper Sec. 4, metrics of InterMimic [88]) and plots.

For every sequence (``repeats`` rollouts each) the expert starts at the sequence's first frame (no RSI noise, no
impulses, no dynamics randomisation, deterministic mean actions) and tracks it to its last frame:

* **success** - the rollout reaches the end without violating the early-termination criteria
  (``interprior.sim.terminations``: fall, body / object deviation, interaction ratio, missing hand contact);
* **E_h** (m) - mean per-joint position error between simulated and reference human, hands excluded (the
  embodiment's hand bodies), averaged over the frames before the rollout ended;
* **E_o** (m) - mean position error between simulated and reference object origin.

Reported per sequence and overall (mean over all rollouts), written to ``<run>/eval/eval.json``, plus a PNG of the
rollout next to its reference (``rollout_vs_reference.png``).  :func:`plot_learning_curves` draws a run's
``metrics.json`` rows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

CURVES = (("episode_length", "episode length (steps)"), ("track", "tracking reward r_track per step"),
          ("reward", "reward per step"), ("loss_value", "value loss"), ("steps_per_s", "env-steps / s"))


def plot_learning_curves(history: list[dict], out: str | Path, title: str = "InterMimic+ expert") -> Path:
    """PNG of the learning curves (x = env-steps), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from interprior.atomic import atomic_path

    x = np.array([r.get("env_steps", i) for i, r in enumerate(history)], dtype=float)
    fig, axes = plt.subplots(1, len(CURVES), figsize=(3.4 * len(CURVES), 3.0))
    for ax, (key, label) in zip(axes, CURVES, strict=True):
        y = np.array([r.get(key, math.nan) for r in history], dtype=float)
        ok = np.isfinite(y)
        ax.plot(x[ok], y[ok], lw=1.2)
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("env-steps", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return out


def load_actor(state: dict):
    """The plain :class:`~interprior.policies.expert.ExpertActor` of a checkpoint dict, eval mode."""
    from interprior.train.config import ExpertConfig
    from interprior.train.expert import build_networks

    cfg = ExpertConfig.from_dict(state["config"], "checkpoint")
    actor, _ = build_networks(cfg, int(state["obs_dim"]), int(state["num_actions"]))
    sd = {k[len("net."):]: v for k, v in state["actor_state_dict"].items() if k.startswith("net.")}
    actor.load_state_dict(sd)
    return actor.eval(), cfg


def _start_at_first_frames(env, seq_index: torch.Tensor) -> None:
    """Put env i at frame 0 of sequence ``seq_index[i]`` exactly (no noise) and refresh its observation."""
    n = env.num_envs
    env.seq[:] = seq_index
    env.t[:] = 0
    env.episode_length_buf[:] = 0
    env.missing[:] = 0
    idx = env.lib.global_index(env.seq, env.t).numpy()
    env.backend.set_state(np.arange(n), env.lib.qpos[idx].copy(), env.lib.qvel[idx].copy())
    env._state = env.read_state()
    env._obs = env._observe(env._state)


def evaluate_expert(run_dir: str | Path, corpus: str | Path, repeats: int = 1, out: str | Path | None = None,
                    render: bool = True, console=None) -> dict:
    """Evaluate the newest checkpoint of ``run_dir`` on the sequences of ``corpus`` (see module doc)."""
    from interprior.train.expert import build_expert_env, load_checkpoint
    from interprior.train.ppo import autocast
    from rich.console import Console
    from rich.table import Table

    from interprior.atomic import atomic_write_text
    from interprior.errors import InputError
    from interprior.reference.io import open_reference

    console = console or Console()
    state, ckpt = load_checkpoint(run_dir)
    if state is None:
        raise InputError(Path(run_dir) / "checkpoints", None, "no loadable checkpoint (model_*.pt)")
    actor, cfg = load_actor(state)
    torch.set_num_threads(max(1, cfg.torch_threads))
    cfg.corpus = str(corpus)
    with open_reference(corpus) as ref:
        trained = [s for s in state.get("sequence_ids", []) if s in ref]
    cfg.sequences = trained or None
    from interprior.sim.object_variants import ShapeRandomization

    cfg.shapes = ShapeRandomization()  # the original object only
    probe, _, refs = build_expert_env(cfg, 1)
    S = len(refs.sequences)
    T = int(probe.lib.seq_len.max())
    del probe
    no_noise = {"reset_noise": {"root_pos": 0.0, "root_rot": 0.0, "joint_pos": 0.0, "obj_pos": 0.0, "obj_rot": 0.0},
                "impulses": None, "dynamics": None, "max_episode_steps": T + 1}
    env, venv, refs = build_expert_env(cfg, S * repeats, env_overrides=no_noise)
    n = env.num_envs
    seq_index = torch.arange(S).repeat(repeats)
    _start_at_first_frames(env, seq_index)
    body = ~env.hand_mask
    alive = torch.ones(n, dtype=torch.bool)
    success = torch.zeros(n, dtype=torch.bool)
    e_h, e_o, frames = torch.zeros(n), torch.zeros(n), torch.zeros(n)
    rec = {"body_pos": [], "body_quat": [], "obj_pos": [], "obj_quat": [], "contact": []}
    td = venv.get_observations()
    with torch.inference_mode():
        for _ in range(T):
            if not alive.any():
                break
            with autocast(cfg.ppo.bf16):
                a = actor(td["policy"]).float()
            td, _, dones, extras = venv.step(a)
            st, (ref, _) = env._state, env.reference(0)
            done = dones.bool()
            live = alive & ~done
            dh = (st.body_pos - ref.body_pos).norm(dim=-1)[:, body].mean(-1)
            do = (st.obj_pos - ref.obj_pos).norm(dim=-1)
            e_h += torch.where(live, dh, 0.0)
            e_o += torch.where(live, do, 0.0)
            frames += live.float()
            if live[0]:
                for k in rec:
                    rec[k].append(getattr(st, k)[0].clone())
            finished = alive & done
            success |= finished & extras["time_outs"].bool()
            alive &= ~done
    frames = frames.clamp_min(1)
    e_h, e_o = e_h / frames, e_o / frames
    rows = []
    for i, s in enumerate(refs.sequences):
        m = seq_index == i
        rows.append({"sequence": s.sequence_id, "frames": int(s.num_frames), "rollouts": int(m.sum()),
                     "success_rate": float(success[m].float().mean()), "E_h_m": float(e_h[m].mean()),
                     "E_o_m": float(e_o[m].mean()), "tracked_frames": float(frames[m].mean())})
    overall = {"sequences": S, "rollouts": n, "success_rate": float(success.float().mean()),
               "E_h_m": float(e_h.mean()), "E_o_m": float(e_o.mean())}
    out_dir = Path(out) if out else Path(run_dir) / "eval"
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {"checkpoint": str(ckpt), "iteration": int(state["iteration"]), "corpus": str(corpus),
              "overall": overall, "per_sequence": rows}
    if render and rec["body_pos"]:
        result["render"] = str(render_rollout_vs_reference(rec, refs, env, out_dir / "rollout_vs_reference.png"))
    if state.get("history"):
        result["learning_curves"] = str(plot_learning_curves(state["history"], out_dir / "learning_curves.png"))
    atomic_write_text(out_dir / "eval.json", json.dumps(result, indent=1))
    table = Table(title=f"expert eval: {ckpt.name}", title_justify="left")
    for c in ("sequence", "rollouts", "success", "E_h (m)", "E_o (m)", "tracked frames"):
        table.add_column(c, justify="left" if c == "sequence" else "right")
    for r in rows + [{"sequence": "overall", "rollouts": n, "success_rate": overall["success_rate"],
                      "E_h_m": overall["E_h_m"], "E_o_m": overall["E_o_m"], "tracked_frames": float(frames.mean())}]:
        table.add_row(r["sequence"], str(r["rollouts"]), f"{r['success_rate']:.2f}", f"{r['E_h_m']:.3f}",
                      f"{r['E_o_m']:.3f}", f"{r['tracked_frames']:.1f}")
    console.print(table)
    return result


def render_rollout_vs_reference(rec: dict, refs, env, out: Path) -> Path:
    """PNG: filmstrip of the simulated rollout of env 0 (top) above its reference over the same frames (bottom)."""
    import imageio.v2 as imageio

    from interprior.atomic import atomic_path
    from interprior.reference.render import render_png
    from interprior.sim.playback import sequence_from_states
    from interprior.sim.state import HoiState

    seq = refs.sequences[0]
    k = len(rec["body_pos"])
    st = HoiState.zeros((k,), env.scene.num_bodies)
    for name, vals in rec.items():
        setattr(st, name, torch.stack(vals))
    fps = 1.0 / env.scene.config.control_dt
    sim_seq = sequence_from_states(f"{seq.sequence_id} (simulated)", st, fps, embodiment=refs.embodiment)
    ref_seq = sequence_from_states(f"{seq.sequence_id} (reference)", env.lib.state.index(slice(1, k + 1)), fps,
                                   embodiment=refs.embodiment)
    parents = np.asarray(env.scene.meta["parents"])
    mesh = refs.mesh
    a = render_png(sim_seq, parents, out.with_name("_sim.png"), mesh)
    b = render_png(ref_seq, parents, out.with_name("_ref.png"), mesh)
    ia, ib = imageio.imread(a), imageio.imread(b)
    w = max(ia.shape[1], ib.shape[1])
    pad = lambda im: np.pad(im, ((0, 0), (0, w - im.shape[1]), (0, 0)), constant_values=255)  # noqa: E731
    with atomic_path(out, suffix=".png") as tmp:
        imageio.imwrite(tmp, np.concatenate([pad(ia), pad(ib)], axis=0), format="png")
    a.unlink(missing_ok=True)
    b.unlink(missing_ok=True)
    return out
