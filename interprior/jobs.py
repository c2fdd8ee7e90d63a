"""Corpus jobs: run many independent conversion tasks, each into its own shard, then merge them atomically.

``run_job(tasks, out)`` is the one entry point. Each :class:`Task` is a picklable call ``fn(*args) -> Shard``
(a module-level function and its arguments). For an output ``corpus.h5`` the runner keeps::

    corpus.h5.parts/<key>.h5        one reference file per task, written atomically (temp file + rename)
    corpus.h5.parts/manifest.json   every task's status, sequences, frames, error; rewritten atomically
    corpus.h5                       the merge of all finished shards, replaced atomically at the end
    corpus.h5.report.json           the run's summary and every failure as {key, file, field, reason}
    corpus.h5.config.json           the resolved configuration of the run

Resumable: a rerun with the same configuration skips the tasks the manifest records as done whose shard still
exists, and retries failed ones (a different configuration redoes everything). A SIGKILL at any moment loses at most the tasks in flight: every file above appears only complete, and
stale temporaries from a killed run are removed at the next start. One failing task never stops the batch: its
error is recorded and the exit status (:attr:`JobReport.ok`) says that something failed.

Executors: ``"local"`` runs tasks inline (``jobs=1``) or on a process pool (``jobs>1``, forkserver);
``"ray"`` submits the same tasks to a Ray cluster (``pip install interprior[distributed]``; ``RAY_ADDRESS`` picks
the cluster, otherwise a local instance starts) — workers return shard bytes, so no shared filesystem is needed.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

from interprior.atomic import atomic_path, atomic_write_text
from interprior.errors import InputError

MANIFEST_VERSION = 1
EXECUTORS = ("local", "ray")
_MANIFEST_EVERY_S = 0.5
#: Modules the forkserver imports once, so each pool worker starts without re-importing them.
_PRELOAD = ("numpy", "h5py", "interprior.reference.io", "interprior.datasets.cli", "interprior.datasets.assemble")


@dataclass
class Shard:
    """What a task returns: an in-memory corpus (``interprior.reference.schema.Corpus``) and notes for the summary."""

    corpus: object
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Task:
    """One unit of work. ``key`` is stable across runs and unique in a job; ``source`` is the file errors name."""

    key: str
    fn: Callable[..., Shard]
    args: tuple = ()
    source: str = ""
    frames_hint: int = 0


@dataclass
class TaskOutcome:
    key: str
    status: str  # "done" | "failed" | "skipped"
    source: str = ""
    shard: str | None = None  # file name inside the parts folder
    sequences: list[str] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    error: dict | None = None  # {"file", "field", "reason"} (+ "traceback" for unexpected errors)
    notes: list[str] = field(default_factory=list)


@dataclass
class JobReport:
    out: str
    outcomes: list[TaskOutcome]
    seconds: float
    merged: bool

    @property
    def failed(self) -> list[TaskOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def frames(self) -> int:
        return sum(o.frames for o in self.outcomes if o.status in ("done", "skipped"))

    def counts(self) -> dict[str, int]:
        out = {"done": 0, "skipped": 0, "failed": 0}
        for o in self.outcomes:
            out[o.status] += 1
        return out

    def to_dict(self) -> dict:
        return {
            "out": self.out, "ok": self.ok, "seconds": round(self.seconds, 3), "merged": self.merged,
            "counts": self.counts(), "frames": self.frames,
            "sequences": sum(len(o.sequences) for o in self.outcomes if o.status != "failed"),
            "failures": [{"key": o.key, **(o.error or {})} for o in self.failed],
            "notes": {o.key: o.notes for o in self.outcomes if o.notes},
        }  # fmt: skip


def parts_dir(out: str | Path) -> Path:
    """The folder of per-task shards and the manifest of output ``out``."""
    out = Path(out)
    return out.with_name(out.name + ".parts")


def shard_name(key: str) -> str:
    """File name of a task's shard: a readable, filesystem-safe form of the key plus a short hash (unique)."""
    import hashlib

    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in key).strip("._")[:80] or "task"
    return f"{safe}-{hashlib.sha1(key.encode()).hexdigest()[:8]}.h5"


# ------------------------------------------------------------------------------------------------ worker
def _write_shard(shard: Shard, path: Path) -> tuple[list[str], int]:
    from interprior.reference.io import write_corpus

    corpus = shard.corpus
    write_corpus(path, corpus)
    seqs = list(corpus.sequences)
    return seqs, int(sum(s.num_frames for s in corpus.sequences.values()))


def execute_task(task: Task, parts: str | None) -> TaskOutcome:
    """Run one task and write its shard atomically into the folder ``parts``.

    Never raises for a task's own failure: the outcome records the error (file, field, reason)."""
    t0 = time.perf_counter()
    out = TaskOutcome(key=task.key, status="failed", source=task.source)
    try:
        shard = task.fn(*task.args)
        out.notes = list(shard.notes)
        if len(shard.corpus.sequences):
            name = shard_name(task.key)
            out.sequences, out.frames = _write_shard(shard, Path(parts) / name)
            out.shard = name
        out.status = "done"
    except InputError as exc:
        out.error = exc.as_dict()
        if out.error.get("file") is None:
            out.error["file"] = task.source
    except Exception as exc:  # noqa: BLE001 - one bad task must not kill the batch
        out.error = {"file": task.source, "field": None, "reason": f"{type(exc).__name__}: {exc}",
                     "traceback": traceback.format_exc(limit=8)}
    out.seconds = time.perf_counter() - t0
    return out


def _execute_to_bytes(task: Task) -> tuple[TaskOutcome, bytes | None]:
    """Ray worker: write the shard to a local temporary folder and ship its bytes back to the driver."""
    with tempfile.TemporaryDirectory(prefix="interprior-shard-") as tmp:
        outcome = execute_task(task, tmp)
        data = (Path(tmp) / outcome.shard).read_bytes() if outcome.shard else None
    return outcome, data


# ---------------------------------------------------------------------------------------------- manifest
def read_manifest(parts: Path) -> dict:
    path = parts / "manifest.json"
    if not path.is_file():
        return {"version": MANIFEST_VERSION, "tasks": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:  # cannot happen with atomic writes, but never trust a file
        raise InputError(path, None, f"corrupt manifest: {exc}") from exc
    if data.get("version") != MANIFEST_VERSION:
        raise InputError(path, "version", f"unsupported manifest version {data.get('version')!r}")
    return data


def _write_manifest(parts: Path, manifest: dict) -> None:
    atomic_write_text(parts / "manifest.json", json.dumps(manifest, indent=1, sort_keys=True))


def _clean_stale(parts: Path) -> int:
    """Remove temporaries left by a killed run (hidden ``.<name>.*`` files of atomic writes)."""
    n = 0
    for p in parts.glob(".*"):
        if p.is_file() and (p.name.endswith(".tmp") or ".h5." in p.name or ".json." in p.name):
            p.unlink(missing_ok=True)
            n += 1
    return n


# ------------------------------------------------------------------------------------------------ runner
def _iter_local(pending: list[Task], parts: Path, jobs: int) -> Iterator[TaskOutcome]:
    if jobs <= 1:
        for task in pending:
            yield execute_task(task, str(parts))
        return
    method = "forkserver" if sys.platform.startswith("linux") else "spawn"
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":  # workers fork from a server that already imported the heavy modules
        ctx.set_forkserver_preload(list(_PRELOAD))
    queue = list(pending)
    suspects: list[Task] = []  # tasks in flight when a worker died: rerun one at a time to find the culprit
    while queue or suspects:
        isolate = bool(suspects)
        source = suspects if isolate else queue
        limit = 1 if isolate else 2 * jobs  # bounded in-flight queue: memory stays flat
        with ProcessPoolExecutor(max_workers=1 if isolate else jobs, mp_context=ctx) as pool:
            futures: dict = {}
            broken = False
            while (source or futures) and not broken:
                while source and len(futures) < limit and not broken:
                    task = source.pop(0)
                    try:
                        futures[pool.submit(execute_task, task, str(parts))] = task
                    except BrokenProcessPool:  # a worker died after the last wait(); keep the task for later
                        source.insert(0, task)
                        broken = True
                if not futures:
                    break
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    task = futures.pop(fut)
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if isolate:  # alone in its pool: this task killed the worker
                            yield _died(task)
                        else:
                            suspects.append(task)
            # a pool whose worker died (OOM kill, segfault) is replaced: the other in-flight tasks become
            # suspects too, and the isolation pass tells the culprit from the bystanders
            for task in futures.values():
                if isolate:
                    yield _died(task)
                else:
                    suspects.append(task)
            futures.clear()


def _died(task: Task) -> TaskOutcome:
    return TaskOutcome(key=task.key, status="failed", source=task.source,
                       error={"file": task.source, "field": None,
                              "reason": "worker process died (killed or crashed) while this task was in flight"})


def _iter_ray(pending: list[Task], parts: Path, jobs: int) -> Iterator[TaskOutcome]:
    try:
        import ray
    except ImportError as exc:
        raise InputError(None, "executor", "ray is not installed: pip install 'interprior[distributed]'") from exc
    started = False
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        kw = {} if address else {"num_cpus": max(jobs, 1)}
        ray.init(address=address, include_dashboard=False, log_to_driver=False, **kw)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_execute_to_bytes)
        refs = {}
        queue = list(pending)
        limit = max(2 * jobs, 2)
        while queue or refs:
            while queue and len(refs) < limit:
                task = queue.pop(0)
                refs[remote.remote(task)] = task
            done, _ = ray.wait(list(refs), num_returns=1)
            task = refs.pop(done[0])
            try:
                outcome, data = ray.get(done[0])
            except Exception as exc:  # noqa: BLE001 - a worker or node died
                yield TaskOutcome(key=task.key, status="failed", source=task.source,
                                  error={"file": task.source, "field": None, "reason": f"ray task failed: {exc}"})
                continue
            if data is not None and outcome.shard:
                with atomic_path(parts / outcome.shard, suffix=".h5.tmp") as tmp:
                    tmp.write_bytes(data)
            yield outcome
    finally:
        if started:
            ray.shutdown()


def run_job(
    tasks: Sequence[Task],
    out: str | Path,
    *,
    jobs: int = 1,
    executor: str = "local",
    config: dict | None = None,
    progress: bool = True,
    description: str = "convert",
    merge: bool = True,
) -> JobReport:
    """Run ``tasks`` into ``out`` (see the module docstring). Returns the :class:`JobReport`; writes the report and
    config JSON next to ``out``. ``merge=False`` leaves the shards unmerged (for callers that merge later)."""
    if executor not in EXECUTORS:
        raise InputError(None, "executor", f"must be one of {EXECUTORS}, got {executor!r}")
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})[:3]
        raise InputError(None, "tasks", f"duplicate task keys {dup}")
    out = Path(out)
    parts = parts_dir(out)
    parts.mkdir(parents=True, exist_ok=True)
    _clean_stale(parts)
    t0 = time.perf_counter()
    manifest = read_manifest(parts)
    config_key = json.dumps(config or {}, sort_keys=True, default=str)
    if manifest.get("config_key", config_key) != config_key:  # other options: nothing done before is reusable
        manifest["tasks"] = {}
    manifest["config"], manifest["config_key"] = config or {}, config_key
    records: dict = manifest.setdefault("tasks", {})
    atomic_write_text(out.with_name(out.name + ".config.json"),
                      json.dumps({"out": str(out), "jobs": jobs, "executor": executor, **(config or {})},
                                 indent=1, sort_keys=True, default=str))  # fmt: skip

    outcomes: dict[str, TaskOutcome] = {}
    pending: list[Task] = []
    for task in tasks:
        rec = records.get(task.key)
        if rec and rec.get("status") == "done" and (rec.get("shard") is None or (parts / rec["shard"]).is_file()):
            outcomes[task.key] = TaskOutcome(**{**rec, "status": "skipped", "seconds": 0.0})
        else:
            pending.append(task)

    it = _iter_local(pending, parts, jobs) if executor == "local" else _iter_ray(pending, parts, jobs)
    last_write = 0.0
    with _Progress(progress, description, len(tasks), len(tasks) - len(pending)) as bar:
        for outcome in it:
            outcomes[outcome.key] = outcome
            rec = asdict(outcome)
            rec.pop("status")
            records[outcome.key] = {"status": outcome.status, **rec}
            bar.advance(outcome)
            now = time.perf_counter()
            if now - last_write > _MANIFEST_EVERY_S:
                _write_manifest(parts, manifest)
                last_write = now
    _write_manifest(parts, manifest)

    ordered = [outcomes[k] for k in keys]
    shards = [parts / o.shard for o in ordered if o.status in ("done", "skipped") and o.shard]
    merged = False
    if merge and shards:
        _merge(shards, out)
        merged = True
    elif merge and not any(o.status == "failed" for o in ordered):  # nothing to convert: an empty, valid corpus
        from interprior.reference.io import write_corpus
        from interprior.reference.schema import Corpus

        write_corpus(out, Corpus(attrs={"fps": 30.0}))
        merged = True
    report = JobReport(out=str(out), outcomes=ordered, seconds=time.perf_counter() - t0, merged=merged)
    atomic_write_text(out.with_name(out.name + ".report.json"), json.dumps(report.to_dict(), indent=1))
    return report


def _merge(shards: list[Path], out: Path) -> None:
    try:
        from interprior.reference.io import merge_references
    except ImportError:
        from interprior.reference.edit import merge_references
    merge_references(shards, out)


# ---------------------------------------------------------------------------------------------- progress
class _Progress:
    """A rich progress bar with sequences done, sequences/s and frames/s (no-op when disabled)."""

    def __init__(self, enabled: bool, description: str, total: int, skipped: int):
        self.enabled = enabled and total > 0
        self.description, self.total, self.skipped = description, total, skipped
        self.frames = 0
        self.ran = 0
        self.t0 = time.perf_counter()

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.p = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), transient=False,
            )  # fmt: skip
            self.p.__enter__()
            self.task = self.p.add_task(self.description, total=self.total, completed=self.skipped,
                                        rate="seq/s -  frames/s -")
        return self

    def advance(self, outcome: TaskOutcome) -> None:
        self.frames += outcome.frames
        self.ran += 1
        if self.enabled:
            dt = max(time.perf_counter() - self.t0, 1e-9)
            rate = f"{self.ran / dt:.1f} seq/s  {self.frames / dt:,.0f} frames/s"
            if outcome.status == "failed":
                rate += "  [red]failures"
            self.p.update(self.task, advance=1, rate=rate)

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.p.__exit__(*exc)


def print_summary(report: JobReport, console=None) -> None:
    """A rich table of the run: counts, frames, and every failure with its file, field and reason."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console(stderr=True)
    c = report.counts()
    t = Table(title=f"{report.out}: {c['done']} converted, {c['skipped']} already done, {c['failed']} failed, "
                    f"{report.frames:,} frames in {report.seconds:.1f} s")  # fmt: skip
    t.add_column("task")
    t.add_column("status")
    t.add_column("frames", justify="right")
    t.add_column("file / field / reason")
    rows = [o for o in report.outcomes if o.status == "failed" or o.notes]
    for o in rows[:200]:
        if o.status == "failed":
            e = o.error or {}
            t.add_row(o.key, "[red]failed", "", f"{e.get('file')} [{e.get('field') or '-'}] {e.get('reason')}")
        else:
            t.add_row(o.key, o.status, str(o.frames), "; ".join(o.notes))
    if len(rows) > 200:
        t.add_row("...", "", "", f"{len(rows) - 200} more in the JSON report")
    console.print(t)
