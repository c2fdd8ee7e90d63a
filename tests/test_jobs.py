"""Corpus job runner: shards + manifest, resume, failure isolation, SIGKILL safety, process pool, ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from interprior.datasets.fixtures.tasks import toy_shard

from interprior.jobs import Task, parts_dir, run_job
from interprior.reference.io import open_reference

REPO = Path(__file__).resolve().parents[1]


def _tasks(n, fail_at=(), crash_at=(), delay=0.0):
    out = []
    for i in range(n):
        fail = "input" if i in fail_at else "crash" if i in crash_at else ""
        out.append(Task(key=f"seq{i:02d}", fn=toy_shard, args=(f"seq{i:02d}", 20, delay, fail),
                        source=f"/data/seq{i:02d}.npz"))
    return out


def test_failures_are_isolated_reported_and_retried(tmp_path):
    out = tmp_path / "corpus.h5"
    report = run_job(_tasks(5, fail_at=(1,), crash_at=(3,)), out, progress=False)
    assert not report.ok and report.counts() == {"done": 3, "skipped": 0, "failed": 2}
    with open_reference(out) as ref:
        assert sorted(ref.sequence_ids) == ["toy:seq00", "toy:seq02", "toy:seq04"]
        assert list(ref.embodiments) == ["smplx_humanoid"] and list(ref.objects) == ["largebox"]
    rep = json.loads((tmp_path / "corpus.h5.report.json").read_text())
    fails = {f["key"]: f for f in rep["failures"]}
    assert fails["seq01"]["file"] == "/data/seq01.npz" and fails["seq01"]["field"] == "poses"
    assert "(T, 156)" in fails["seq01"]["reason"]
    assert fails["seq03"]["file"] == "/data/seq03.npz" and "RuntimeError" in fails["seq03"]["reason"]
    manifest = json.loads((parts_dir(out) / "manifest.json").read_text())
    assert manifest["tasks"]["seq00"]["status"] == "done" and manifest["tasks"]["seq01"]["status"] == "failed"
    assert json.loads((tmp_path / "corpus.h5.config.json").read_text())["executor"] == "local"

    # rerun with the bug fixed: the 3 done tasks are skipped, the 2 failed ones retried
    report2 = run_job(_tasks(5), out, progress=False)
    assert report2.ok and report2.counts() == {"done": 2, "skipped": 3, "failed": 0}
    with open_reference(out) as ref:
        assert len(ref.sequence_ids) == 5
        assert ref.read_sequence("toy:seq00").num_frames == 20


def test_a_dying_worker_does_not_stop_the_pool(tmp_path):
    tasks = _tasks(6)
    tasks[2] = Task(key="seq02", fn=toy_shard, args=("seq02", 20, 0.0, "die"), source="/data/seq02.npz")
    report = run_job(tasks, tmp_path / "d.h5", jobs=2, progress=False)
    # the pool is replaced; the tasks in flight with the dying one are rerun one at a time, so only the
    # culprit fails and every bystander still converts
    assert {o.key for o in report.failed} == {"seq02"} and report.counts()["done"] == 5
    assert "worker process died" in report.failed[0].error["reason"]
    report = run_job(_tasks(6), tmp_path / "d.h5", progress=False)  # the rerun finishes the rest
    assert report.ok and report.counts() == {"done": 1, "skipped": 5, "failed": 0}


def test_a_changed_configuration_redoes_everything(tmp_path):
    out = tmp_path / "c.h5"
    assert run_job(_tasks(2), out, config={"heading": False}, progress=False).counts()["done"] == 2
    assert run_job(_tasks(2), out, config={"heading": False}, progress=False).counts()["skipped"] == 2
    assert run_job(_tasks(2), out, config={"heading": True}, progress=False).counts()["done"] == 2


def test_process_pool_gives_the_same_corpus(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    run_job(_tasks(4), a, progress=False)
    report = run_job(_tasks(4), b, jobs=2, progress=False)
    assert report.ok and report.frames == 80
    with open_reference(a) as ra, open_reference(b) as rb:
        assert sorted(ra.sequence_ids) == sorted(rb.sequence_ids)
        for sid in ra.sequence_ids:
            assert (ra.read_sequence(sid).human.body_pos == rb.read_sequence(sid).human.body_pos).all()


_KILL_SCRIPT = """
import sys
from interprior.datasets.fixtures.tasks import toy_shard
from interprior.jobs import Task, run_job
tasks = [Task(key=f"s{i:02d}", fn=toy_shard, args=(f"s{i:02d}", 20, 0.25), source=f"s{i}") for i in range(16)]
run_job(tasks, sys.argv[1], progress=False)
"""


def test_sigkill_loses_nothing_written_and_leaves_no_corrupt_file(tmp_path):
    out = tmp_path / "corpus.h5"
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, str(script), str(out)], env=env)
    parts = parts_dir(out)
    deadline = time.time() + 60
    while time.time() < deadline:  # wait until a few shards exist, then kill mid-run
        if len(list(parts.glob("*.h5"))) >= 3:
            break
        time.sleep(0.05)
    time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()  # the merged corpus never appears half-written
    shards = sorted(parts.glob("*.h5"))
    assert 3 <= len(shards) < 16
    for s in shards:  # every shard under its final name is complete
        with open_reference(s) as ref:
            assert len(ref.sequence_ids) == 1
    if (parts / "manifest.json").exists():
        json.loads((parts / "manifest.json").read_text())  # never a torn manifest

    from interprior.jobs import Task as T

    tasks = [T(key=f"s{i:02d}", fn=toy_shard, args=(f"s{i:02d}", 20), source=f"s{i}") for i in range(16)]
    report = run_job(tasks, out, progress=False)
    c = report.counts()
    assert report.ok and c["failed"] == 0 and c["skipped"] >= 1 and c["done"] + c["skipped"] == 16
    assert not [p for p in parts.iterdir() if p.name.startswith(".")]  # stale temporaries cleaned
    with open_reference(out) as ref:
        assert len(ref.sequence_ids) == 16


def test_no_tasks_gives_an_empty_valid_corpus(tmp_path):
    report = run_job([], tmp_path / "e.h5", progress=False)
    assert report.ok and report.merged
    with open_reference(tmp_path / "e.h5") as ref:
        assert ref.sequence_ids == []


def test_duplicate_keys_and_bad_executor_refused(tmp_path):
    from interprior.errors import InputError

    t = _tasks(1)
    with pytest.raises(InputError):
        run_job(t + t, tmp_path / "x.h5", progress=False)
    with pytest.raises(InputError):
        run_job(t, tmp_path / "x.h5", executor="dask", progress=False)


@pytest.mark.ray
def test_ray_executor_local_instance(tmp_path):
    pytest.importorskip("ray")
    report = run_job(_tasks(3, fail_at=(2,)), tmp_path / "r.h5", jobs=2, executor="ray", progress=False)
    assert report.counts() == {"done": 2, "skipped": 0, "failed": 1}
    with open_reference(tmp_path / "r.h5") as ref:
        assert sorted(ref.sequence_ids) == ["toy:seq00", "toy:seq01"]
