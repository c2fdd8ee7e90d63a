"""Stage I end to end on tiny networks: smoke training, SIGKILL + --resume, evaluation, 2-process gloo DDP, G1."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from interprior.train.config import ExpertConfig, apply_overrides
from interprior.train.expert import ExpertTrainer, checkpoint_paths, load_checkpoint

REPO = Path(__file__).resolve().parents[1]
TINY = {"network": {"actor_hidden": [32, 32], "critic_hidden": [32, 32]}, "ppo": {"horizon": 6},
        "save_interval": 1, "num_envs": 4, "sim_threads": 1}
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def demo_corpus(tmp_path_factory) -> Path:
    from interprior.procedural import demo_corpus as make
    from interprior.reference.io import write_corpus

    return write_corpus(tmp_path_factory.mktemp("corpus") / "demo.h5", make(1))


def tiny_cfg(corpus, out, **kw) -> ExpertConfig:
    return apply_overrides(ExpertConfig(), {**TINY, "corpus": str(corpus), "out": str(out), **kw})


@pytest.fixture(scope="module")
def smoke_run(demo_corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    tr = ExpertTrainer(tiny_cfg(demo_corpus, out, max_iterations=2))
    before = [p.detach().clone() for p in tr.actor.parameters()]
    summary = tr.train()
    return out, tr, before, summary


def test_smoke_training_writes_run_folder(smoke_run):
    out, tr, before, summary = smoke_run
    assert summary["iterations"] == 2 and summary["env_steps"] == 2 * 4 * 6
    assert any(not torch.equal(a, b) for a, b in zip(tr.actor.parameters(), before, strict=True))
    assert [p.name for p in checkpoint_paths(out)] == ["model_000001.pt", "model_000002.pt"]
    saved = json.loads((out / "config.json").read_text())
    assert saved["ppo"]["num_mini_batches"] == 1 and saved["ppo"]["minibatch_size"] == 24  # resolved for 4 envs
    assert (out / "checkpoints" / "config.json").is_file() and list((out / "tb").glob("events.*"))
    assert (out / "learning_curves.png").stat().st_size > 5000
    rows = json.loads((out / "metrics.json").read_text())
    assert [r["iteration"] for r in rows] == [1, 2]
    for r in rows:
        assert r["steps_per_s"] > 0 and 0 <= r["track"] <= 1 and np.isfinite(r["loss_value"])
    state, _ = load_checkpoint(out)
    assert state["iteration"] == 2 and state["config"]["num_envs"] == 4 and state["num_actions"] == 153


def test_sigkill_then_resume_continues(demo_corpus, tmp_path):
    cfg_file = tmp_path / "tiny.json"
    cfg_file.write_text(json.dumps(TINY))
    out = tmp_path / "killed"
    base = [sys.executable, "-m", "interprior.cli", "train", "expert", "--corpus", str(demo_corpus), "--out", str(out),
            "--config", str(cfg_file)]
    proc = subprocess.Popen(base + ["--iterations", "1000"], env=ENV, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    deadline = time.time() + 90
    try:
        while time.time() < deadline and len(checkpoint_paths(out)) < 2:
            assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
            time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    state, path = load_checkpoint(out)
    k = int(state["iteration"])
    assert k >= 2
    res = subprocess.run(base + ["--resume", "--iterations", str(k + 2)], env=ENV, cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert f"resumed from {path}" in res.stdout.replace("\n", "") and f"iteration {k}," in res.stdout
    after, _ = load_checkpoint(out)
    assert after["iteration"] == k + 2
    assert [r["iteration"] for r in after["history"]] == list(range(1, k + 3))
    assert after["env_steps"] == (k + 2) * 4 * 6
    # the resumed run started from the checkpoint's weights, not a fresh init: Adam's step count carried on
    steps = [s["step"] for s in after["optimizer_state_dict"]["state"].values()]
    per_it = 6 * 1  # learning epochs x minibatches
    assert float(steps[0]) == float([s["step"] for s in state["optimizer_state_dict"]["state"].values()][0]) + 2 * per_it


def test_eval_expert_metrics(smoke_run, demo_corpus, tmp_path):
    from typer.testing import CliRunner

    from interprior.cli import app

    out, _, _, _ = smoke_run
    cli = CliRunner().invoke(app, ["eval", "expert", str(out), "--corpus", str(demo_corpus), "--repeats", "2",
                                   "--out", str(tmp_path / "eval")])
    assert cli.exit_code == 0, cli.output
    assert "overall" in cli.output and "E_h (m)" in cli.output
    res = json.loads((tmp_path / "eval" / "eval.json").read_text())
    ov = res["overall"]
    assert ov["rollouts"] == 2 and 0.0 <= ov["success_rate"] <= 1.0
    assert 0.0 <= ov["E_h_m"] < 2.0 and 0.0 <= ov["E_o_m"] < 2.0
    (row,) = res["per_sequence"]
    # deterministic policy, no noise: both rollouts of the sequence are identical
    assert row["rollouts"] == 2 and row["tracked_frames"] >= 1
    if row["success_rate"] == 1.0:
        assert row["tracked_frames"] >= row["frames"] - 3
    assert Path(res["render"]).stat().st_size > 10000 and Path(res["learning_curves"]).is_file()


DDP_SCRIPT = r"""
import json, sys, torch
from interprior.train.config import ExpertConfig, apply_overrides
from interprior.train.ddp import init_distributed, shutdown
from interprior.train.expert import ExpertTrainer
info = init_distributed()
cfg = apply_overrides(ExpertConfig(), json.loads(sys.argv[1]))
tr = ExpertTrainer(cfg, dist=info)
init = torch.cat([p.detach().flatten().clone() for p in tr.actor.parameters()])
s = tr.train()
final = torch.cat([p.detach().flatten() for p in tr.actor.parameters()])
torch.save({"init": init, "final": final, "env_steps": s["env_steps"], "world": info.world_size},
           f"{cfg.out}/rank{info.rank}.pt")
shutdown(info)
"""


@pytest.mark.slow  # two torchrun workers: ~15-30 s on 2 cores; run with `pytest -m slow tests/test_train_expert.py`
def test_ddp_two_processes_gloo(demo_corpus, tmp_path):
    script = tmp_path / "ddp_run.py"
    script.write_text(DDP_SCRIPT)
    out = tmp_path / "ddp"
    over = {**TINY, "corpus": str(demo_corpus), "out": str(out), "max_iterations": 2}
    res = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                          str(script), json.dumps(over)], env=ENV, cwd=REPO, capture_output=True, text=True,
                         timeout=150)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    r0, r1 = (torch.load(out / f"rank{i}.pt", weights_only=True) for i in (0, 1))
    assert r0["world"] == 2 and r0["env_steps"] == 2 * 2 * 4 * 6  # both processes' samples counted
    torch.testing.assert_close(r0["init"], r1["init"])  # rank 0's initial weights broadcast
    assert not torch.equal(r0["final"], r0["init"])
    # different rollouts on each rank (seed + rank), yet identical weights: the gradients were averaged
    torch.testing.assert_close(r0["final"], r1["final"], rtol=1e-5, atol=1e-6)
    assert [p.name for p in checkpoint_paths(out)] == ["model_000001.pt", "model_000002.pt"]  # rank 0 only


def test_g1_expert_iteration(tmp_path):
    from interprior.embodiments import get_embodiment
    from interprior.procedural import box_mesh
    from interprior.reference import schema as S
    from interprior.reference.io import write_corpus
    from interprior.sim.scene import BoxObject, build_embodiment_scene
    from tests.test_sim_env import g1_reference

    scene = build_embodiment_scene("g1_39", BoxObject())
    seq = g1_reference(scene, 30)
    seq.meta.object_id = "box40"
    v, f = box_mesh(np.array([0.4, 0.4, 0.4]))
    corpus = S.Corpus(embodiments={"g1_39": get_embodiment("g1_39").to_reference()},
                      objects={"box40": S.ObjectMesh("box40", v, f)}, sequences={seq.sequence_id: seq})
    path = write_corpus(tmp_path / "g1.h5", corpus)
    tr = ExpertTrainer(tiny_cfg(path, tmp_path / "g1run", embodiment="g1", max_iterations=1))
    assert tr.refs.embodiment == "g1_39" and tr.venv.num_actions == 29
    assert tr.env.scene.model.body_mass[tr.env.scene.object_body_id] == pytest.approx(12.8)  # exact box, density 200
    # Table D randomisation: per-env friction in U(1, 3)
    fr = tr.env.backend.batch.expanded("geom_friction")[:, tr.env.scene.model.geom_bodyid == tr.env.scene.object_body_id, 0]
    assert fr.min() >= 1.0 and fr.max() <= 3.0
    s = tr.train()
    assert s["iterations"] == 1 and np.isfinite(s["last"]["reward"])
    assert 0 < s["last"]["reward_table_c"] <= 1 and s["last"]["table_c_feet_orientation"] >= 0  # Table C active


def test_residual_action_map_targets_next_reference_frame(demo_corpus, tmp_path):
    from interprior.train.expert import build_expert_env

    cfg = tiny_cfg(demo_corpus, tmp_path / "res", action_mode="residual", residual_scale=0.25)
    env, _, _ = build_expert_env(cfg, 3)
    assert env.scene.variants.count == 5 and env.variant.shape == (3,)  # the default shape augmentation
    env.seq[:] = 0
    env.t[:] = torch.tensor([0, 5, 191])  # t + 1 = 192 is clipped to the sequence's final frame (191)
    sc, lib = env.scene, env.lib
    ctrl = env.action_map(torch.zeros(3, 153))
    want = lib.qpos[[1, 6, 191]][:, sc.actuator_qpos_adr]
    assert int(lib.seq_len[0]) == 192
    np.testing.assert_allclose(ctrl.numpy(), np.clip(want, *sc.model.actuator_ctrlrange.T), atol=1e-6)
    a = torch.zeros(3, 153)
    a[:, 10] = 1.0
    d = (env.action_map(a) - ctrl)[:, 10]
    hi = sc.model.actuator_ctrlrange[10, 1]
    assert torch.all(((d - 0.25).abs() < 1e-6) | (ctrl[:, 10] + 0.25 > hi))  # 0.25 rad per unit
    with pytest.raises(Exception, match="action_mode"):
        build_expert_env(tiny_cfg(demo_corpus, tmp_path / "bad", action_mode="relative"), 1)


def test_humanoid_fitted_to_the_real_reference_starts_on_it(tmp_path):
    """On the real InterMimic table-carry fixture the run's humanoid is fitted to the subject's skeleton: after the
    reference-state reset (no noise) its bodies sit on the reference within 1.5 cm; the β = 0 mean shape, 6 cm
    shorter, starts about 4 cm off on average."""
    from conftest import fixture_path

    src = fixture_path("intermimic", "OMOMO_new", "sub2_largetable_000.pt")
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_train_expert import convert_fixture
    from interprior.train.evaluate import _start_at_first_frames
    from interprior.train.expert import build_expert_env

    corpus = convert_fixture(tmp_path / "table.h5", str(src.relative_to(src.parents[1])), assets=False)
    err = {}
    for sk in ("reference", "mean_shape"):
        cfg = tiny_cfg(corpus, tmp_path / sk, skeleton=sk)
        with pytest.warns(UserWarning, match="no convex decomposition"):
            env, _, _ = build_expert_env(cfg, 2)
        assert env.scene.meta["skeleton"] == ("reference" if sk == "reference" else "default")
        env.reset()
        _start_at_first_frames(env, torch.zeros(2, dtype=torch.long))
        state, (ref, _) = env.read_state(), env.reference(0)
        err[sk] = float((state.body_pos - ref.body_pos).norm(dim=-1).mean())
    assert err["reference"] < 0.015 and err["mean_shape"] > 0.03, err
