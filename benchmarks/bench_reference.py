"""Reference-format speed on a synthetic 1,000-sequence corpus, one core.

The corpus: procedural walk-and-lift clips (``interprior.procedural``; 52 bodies, varied length, heading, gait)
replicated with small random offsets to ``--sequences`` sequences, plus ``contact/body`` (T, 52) int8 and
``contact/object`` (T,) int8 — the fields a training run reads.  Per compression filter:

* write MB/s and frames/s (raw array bytes / wall time of ``write_corpus``, including fsync + rename);
* file bytes per frame and compression ratio;
* load-into-memory GB/s (``InMemoryCorpus.from_file``), cold (file evicted from the page cache with
  ``posix_fadvise(DONTNEED)``) and warm;
* random 32-frame windows/s of all fields of a sequence from disk (``ReferenceFile.read_window``), cold and warm;
* random 32-frame windows/s from the in-memory corpus (zero-copy ``window``) and batched (``gather`` of 256);
* for ``none`` also load and disk windows of the same file without its consolidated ``/index`` (the per-object
  read path of merged / updated / older files).

Pinned to one CPU (``sched_setaffinity``), ``BLOSC_NTHREADS=1``.  Prints a rich table and writes
``benchmarks/results/reference.json``.

    python benchmarks/bench_reference.py [--sequences 1000] [--windows 3000] [--filters blosc-lz4,none,gzip,lzf]
"""

from __future__ import annotations

import os

os.environ.setdefault("BLOSC_NTHREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from interprior.atomic import atomic_write_text  # noqa: E402
from interprior.procedural import WalkLiftConfig, embodiment, walk_and_lift  # noqa: E402
from interprior.reference import io  # noqa: E402
from interprior.reference import schema as S  # noqa: E402
from interprior.reference.dataset import InMemoryCorpus  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "reference.json"
TARGETS = {"write_MBps": 300.0, "load_GBps": 1.0, "disk_windows_per_s": 1000.0, "memory_windows_per_s": 100_000.0}
WINDOW = 32


def synthetic_corpus(n: int, seed: int = 0, n_base: int = 40) -> S.Corpus:
    """``n`` sequences built from ``n_base`` procedural clips, each copy shifted in xy and jittered."""
    rng = np.random.default_rng(seed)
    corpus = S.Corpus(embodiments={"smplx_humanoid": embodiment()}, attrs={"fps": 30.0})
    bases = []
    for i in range(n_base):
        cfg = WalkLiftConfig(walk_time=float(rng.uniform(2.0, 8.0)), heading=float(rng.uniform(-3, 3)),
                             step_hz=float(rng.uniform(0.8, 1.1)), seed=i)
        seq, mesh, _ = walk_and_lift(cfg, f"base_{i}")
        corpus.objects.setdefault(mesh.object_id, mesh)
        bases.append(seq)
    for k in range(n):
        b = bases[k % n_base]
        T = b.num_frames
        shift = np.array([*rng.uniform(-5, 5, 2), 0.0], dtype=np.float32)
        jitter = rng.normal(scale=1e-3, size=b.human.body_pos.shape).astype(np.float32)
        human = S.HumanTrack(root_pos=b.human.root_pos + shift, root_quat=b.human.root_quat,
                             body_pos=b.human.body_pos + shift + jitter, body_quat=b.human.body_quat,
                             body_lin_vel=b.human.body_lin_vel, body_ang_vel=b.human.body_ang_vel)
        obj = S.ObjectTrack(b.object.pos + shift, b.object.quat, b.object.lin_vel, b.object.ang_vel)
        contact = S.ContactTrack(body=(rng.random((T, 52)) < 0.1).astype(np.int8),
                                 object=(np.arange(T) > T // 2).astype(np.int8))
        sid = f"seq_{k:05d}"
        corpus.sequences[sid] = S.Sequence(sid, b.meta, human, obj, contact)
    return corpus


def raw_bytes(corpus: S.Corpus) -> int:
    return sum(a.nbytes for s in corpus.sequences.values() for a in io.sequence_arrays(s).values())


def evict(path: Path) -> bool:
    """Drop the file's pages from the page cache (no root needed); False where unsupported."""
    if not hasattr(os, "posix_fadvise"):
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)
    return True


class Clock:
    """Wall and CPU (process) time of a block; on a shared, overloaded machine CPU time is our own cost."""

    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.w, time.process_time() - self.c


def disk_windows(path: Path, n: int, rng, batch: int = 200) -> tuple[float, float, float]:
    """Random windows through ``ReferenceFile.read_window``: overall wall rate, CPU rate, best batch (wall)."""
    with io.open_reference(path) as ref:
        ids = ref.sequence_ids
        lengths = np.array([ref.num_frames(i) for i in ids])
        picks = rng.integers(0, len(ids), n)
        starts = (rng.random(n) * (lengths[picks] - WINDOW + 1)).astype(int)
        best = 0.0
        with Clock() as c:
            for k in range(0, n, batch):
                t = time.perf_counter()
                for p, s in zip(picks[k:k + batch].tolist(), starts[k:k + batch].tolist(), strict=True):
                    ref.read_window(ids[p], s, WINDOW)
                best = max(best, len(picks[k:k + batch]) / (time.perf_counter() - t))
        return n / c.wall, n / c.cpu, best


def memory_windows(mem: InMemoryCorpus, n: int, rng, batch: int = 10_000) -> tuple[float, float, float]:
    """Zero-copy ``window`` views (overall and best batch of 10k) and ``gather`` batches of 256 (copies)."""
    picks = rng.integers(0, len(mem), n)
    starts = (rng.random(n) * (mem.lengths[picks] - WINDOW + 1)).astype(int)
    best = 0.0
    t0 = time.perf_counter()
    for k in range(0, n, batch):
        t = time.perf_counter()
        for p, s in zip(picks[k:k + batch].tolist(), starts[k:k + batch].tolist(), strict=True):
            mem.window(p, s, WINDOW)
        best = max(best, len(picks[k:k + batch]) / (time.perf_counter() - t))
    single = n / (time.perf_counter() - t0)
    t = time.perf_counter()
    for k in range(0, n, 256):
        mem.gather(picks[k:k + 256], starts[k:k + 256], WINDOW)
    batched = n / (time.perf_counter() - t)
    return single, best, batched


def read_figures(path: Path, n_windows: int, rng) -> dict:
    """Load-into-memory (cold once, warm twice) and disk windows (cold, warm) of an existing file."""
    cold = evict(path)
    with Clock() as lc:
        mem = InMemoryCorpus.from_file(path)
    best_load = 0.0
    for _ in range(2):  # the previous copy stays alive: each load fills fresh memory (page faults included)
        with Clock() as lw:
            mem = InMemoryCorpus.from_file(path)
        best_load = max(best_load, mem.nbytes / lw.wall / 1e9)
    evict(path)
    disk_cold, _, _ = disk_windows(path, n_windows, rng)
    disk_warm, disk_cpu, disk_best = disk_windows(path, n_windows, rng)
    with io.open_reference(path) as ref:
        indexed = ref.has_index
    return {"indexed": indexed, "load_GBps_cold": mem.nbytes / lc.wall / 1e9 if cold else None,
            "load_GBps": mem.nbytes / lw.wall / 1e9, "load_GBps_cpu": mem.nbytes / lw.cpu / 1e9,
            "load_GBps_best": best_load, "disk_windows_per_s_cold": disk_cold if cold else None,
            "disk_windows_per_s": disk_warm, "disk_windows_per_s_cpu": disk_cpu, "disk_windows_per_s_best": disk_best,
            "_mem": mem}


def bench_filter(corpus: S.Corpus, filt: str, tmp: Path, n_windows: int, raw: int, frames: int,
                 no_index: bool = False) -> list[dict]:
    """Figures of one filter; with ``no_index`` also the same file without its ``/index`` (as merged or updated
    files are until ``consolidate_file``): the per-object read path."""
    path = tmp / f"bench_{filt}.h5"
    with Clock() as w:
        io.write_corpus(path, corpus, compression=filt)
    size = path.stat().st_size
    best_write = 0.0  # best of 3 writes of a 50-sequence slice: our cost with less interference
    part = S.Corpus(corpus.embodiments, corpus.objects, dict(list(corpus.sequences.items())[:50]), corpus.attrs)
    part_raw = raw_bytes(part)
    for _ in range(3):
        t = time.perf_counter()
        io.write_corpus(tmp / "part.h5", part, compression=filt)
        best_write = max(best_write, part_raw / (time.perf_counter() - t) / 1e6)
    rng = np.random.default_rng(1)
    r = read_figures(path, n_windows, rng)
    mem = r.pop("_mem")
    single, single_best, batched = memory_windows(mem, max(n_windows * 30, 100_000), rng)
    del mem
    row = {"filter": filt, "sequences": len(corpus.sequences), "frames": frames, "raw_bytes": raw,
           "file_bytes": size, "ratio": raw / size, "bytes_per_frame": size / frames,
           "write_MBps": raw / w.wall / 1e6, "write_MBps_cpu": raw / w.cpu / 1e6, "write_MBps_best": best_write,
           "write_frames_per_s": frames / w.wall, **r,
           "memory_windows_per_s": single, "memory_windows_per_s_best": single_best,
           "memory_windows_per_s_batched": batched}
    rows = [row]
    if no_index:
        io.open_h5_checked(path, "r+").close()  # opening for writing drops /index
        r2 = read_figures(path, n_windows, np.random.default_rng(1))
        r2.pop("_mem")
        rows.append({**{k: (None if k.startswith(("write", "memory")) else v) for k, v in row.items()},
                     "filter": f"{filt}, no /index", **r2})
    path.unlink()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=1000)
    ap.add_argument("--windows", type=int, default=3000)
    ap.add_argument("--filters", default="blosc-lz4,none,gzip,lzf")
    ap.add_argument("--compare-sequences", type=int, default=200,
                    help="Sequences for the slow filters (gzip, lzf), which only serve as a comparison.")
    ap.add_argument("--tmp", default=None, help="Folder for the temporary files (default: system temp).")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    corpus = synthetic_corpus(args.sequences)
    raw = raw_bytes(corpus)
    frames = sum(s.num_frames for s in corpus.sequences.values())
    tmp = Path(tempfile.mkdtemp(prefix="bench_reference_", dir=args.tmp))
    rows = []
    try:
        small = S.Corpus(corpus.embodiments, corpus.objects,
                         dict(list(corpus.sequences.items())[:args.compare_sequences]), corpus.attrs)
        for filt in args.filters.split(","):
            c = small if filt in ("gzip", "lzf") else corpus
            rows.extend(bench_filter(c, filt, tmp, args.windows, raw_bytes(c),
                                     sum(s.num_frames for s in c.sequences.values()), no_index=filt == "none"))
            print(f"{filt}: done", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    from rich.console import Console
    from rich.table import Table

    console = Console(width=200)
    tab = Table(title=f"reference format, {args.sequences} sequences, {frames:,} frames, {raw / 1e6:,.0f} MB raw, "
                      "1 core (targets: write 300 MB/s, load 1 GB/s, disk 1k win/s, memory 100k win/s)")
    cols = ("filter", "seqs", "ratio", "B/frame", "write MB/s wall|cpu|best", "write fr/s",
            "load GB/s cold|warm|cpu|best", "disk win/s cold|warm|cpu|best", "mem win/s all|best", "mem batch256 win/s")
    for c in cols:
        tab.add_column(c, justify="right")

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    for r in rows:
        wr = "-" if r["write_MBps"] is None else (f"{r['write_MBps']:,.0f} | {r['write_MBps_cpu']:,.0f} | "
                                                  f"{r['write_MBps_best']:,.0f}")
        tab.add_row(r["filter"], str(r["sequences"]), f"{r['ratio']:.3f}", f"{r['bytes_per_frame']:,.0f}", wr,
                    f(r["write_frames_per_s"], ",.0f"),
                    f"{f(r['load_GBps_cold'], '.2f')} | {r['load_GBps']:.2f} | {r['load_GBps_cpu']:.2f} | "
                    f"{r['load_GBps_best']:.2f}",
                    f"{f(r['disk_windows_per_s_cold'], ',.0f')} | {r['disk_windows_per_s']:,.0f} | "
                    f"{r['disk_windows_per_s_cpu']:,.0f} | {r['disk_windows_per_s_best']:,.0f}",
                    f"{f(r['memory_windows_per_s'], ',.0f')} | {f(r['memory_windows_per_s_best'], ',.0f')}",
                    f(r["memory_windows_per_s_batched"], ",.0f"))
    console.print(tab)
    console.print("cpu = over this process's CPU time; best = best batch (write: best of 3 writes of 50 "
                  "sequences; windows: best batch of 200 / 10k), i.e. our cost with the least interference on a "
                  "shared machine; cold = file evicted from the page cache first; load average: "
                  f"{os.getloadavg() if hasattr(os, 'getloadavg') else '?'}")
    import h5py
    import hdf5plugin

    meta = {"python": platform.python_version(), "machine": platform.machine(), "cpu": platform.processor(),
            "h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version, "hdf5plugin": hdf5plugin.version,
            "chunk_frames": io.CHUNK_FRAMES, "window": WINDOW, "cores": 1, "targets": TARGETS,
            "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    atomic_write_text(RESULTS, json.dumps({"meta": meta, "results": rows}, indent=1))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
