"""Training-time access: a whole corpus in contiguous arrays, and a torch ``Dataset`` over fixed-length windows.

:class:`InMemoryCorpus` concatenates every per-frame field of every selected sequence along time into one array
(``fields["human/body_pos"]`` is ``(N_total, B, 3)``) with a ``starts``/``lengths`` index, so a window is a
zero-copy slice and a batch of random windows is one vectorised gather.  All sequences must share one
embodiment (bodies B); pass ``embodiment=`` to pick one from a mixed file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import torch
import torch.utils.data

from interprior.errors import InputError
from interprior.reference import schema as S
from interprior.reference.index import dataset_entry, read_into

DEFAULT_FIELDS = tuple(f"human/{n}" for n in S.HUMAN_FIELDS) + tuple(f"object/{n}" for n in S.OBJECT_FIELDS)


@dataclass
class InMemoryCorpus:
    """Per-frame fields of many sequences, concatenated along time.

    ``fields[key]`` (N_total, ...) for keys like ``"human/body_pos"`` (units/frames as in ``docs/format.md``);
    sequence i occupies rows ``starts[i] : starts[i] + lengths[i]``.  ``static[key][i]`` holds per-sequence
    non-temporal arrays (``human/betas``).
    """

    sequence_ids: list[str]
    starts: np.ndarray  # (S,) int64
    lengths: np.ndarray  # (S,) int64
    fields: dict[str, np.ndarray]
    metas: list[S.SequenceMeta]
    embodiment: S.Embodiment | None = None
    fps: float = S.DEFAULT_FPS
    static: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.sequence_ids)

    @property
    def num_frames(self) -> int:
        return int(self.lengths.sum())

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.fields.values())

    def index_of(self, sequence_id: str) -> int:
        return self.sequence_ids.index(sequence_id)

    # ------------------------------------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path: str | Path, sequence_ids: list[str] | None = None, fields: tuple[str, ...] | None = None,
                  embodiment: str | None = None, progress: bool = False) -> InMemoryCorpus:
        """Load ``fields`` (default: every per-frame field present in all selected sequences) of the selected
        sequences of a reference file into preallocated contiguous arrays.

        Contiguous datasets are read by file offset, sorted by offset and coalesced into one ``preadv`` per run
        of adjacent byte ranges (the kernel copies straight into the destination rows); chunked/compressed ones
        through HDF5.  With a current ``/index`` no HDF5 object of a sequence is opened at all."""
        from interprior.reference.io import STATIC_FIELDS, meta_from_attrs, open_reference, read_attrs

        with open_reference(path) as ref:
            ids = list(sequence_ids) if sequence_ids is not None else ref.sequence_ids
            idx = ref._get_index()
            it = ids
            if progress:
                from rich.progress import track

                it = track(ids, description="load corpus", transient=True)
            # one record per sequence: from /index (no HDF5 object opened), else its attributes + group id, the
            # datasets then opened by name as they are needed (as few HDF5 calls as the per-object layout allows)
            records = []
            for sid in it:
                rec = idx.record(ref, sid) if idx and sid in idx.row else None
                if rec is None:
                    g = ref._group(sid)
                    attrs = read_attrs(g)
                    rec = (meta_from_attrs(attrs), int(attrs["num_frames"]), g.id)
                records.append(rec)
            metas = [r[0] for r in records]
            embs = {m.embodiment for m in metas}
            if embodiment is not None:
                keep = [k for k, m in enumerate(metas) if m.embodiment == embodiment]
                ids, metas, records = [ids[k] for k in keep], [metas[k] for k in keep], [records[k] for k in keep]
            elif len(embs) > 1:
                raise InputError(path, "embodiment", f"sequences use several embodiments {sorted(embs)}: pass "
                                                      "embodiment=... to select one")
            if not ids:
                raise InputError(path, "sequences", "no sequence selected")
            fields_of = [_Fields(ref, sid, r) for sid, r in zip(ids, records, strict=True)]
            keys = fields if fields is not None else _common_fields(fields_of)
            lengths = np.array([r[1] for r in records], dtype=np.int64)
            starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            total = int(lengths.sum())
            out, static = {}, {}
            for key in keys:
                if key in STATIC_FIELDS:
                    static[key] = [_whole(ref, f, key) for f in fields_of]
                    continue
                f0 = fields_of[0].get(key)
                out[key] = np.empty((total,) + f0[2][1:], dtype=f0[3])
            reads = []  # (file offset, destination rows) of contiguous datasets
            for k, fk in enumerate(fields_of):
                a, b = int(starts[k]), int(starts[k] + lengths[k])
                for key, dest_all in out.items():
                    _, dsid, shape, dtype, _, _, off = fk.get(key)
                    dest = dest_all[a:b]
                    if shape != dest.shape or dtype != dest.dtype:
                        raise InputError(path, f"sequences/{ids[k]}/{key}", f"shape {shape} {dtype} does "
                                         f"not match {dest.shape[1:]} {dest.dtype} of the other sequences")
                    if off is not None:
                        if dest.size:
                            reads.append((off, dest))
                    elif dest.size:
                        dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, dest)
                if fk.gid is not None:  # opened by name (no index): let this sequence's dataset ids close now
                    fk.by_key.clear()
            _read_runs(ref, reads)
            emb_name = metas[0].embodiment
            emb = ref.embodiments.get(emb_name)
            return cls(ids, starts, lengths, out, metas, emb, ref.fps, static)

    @classmethod
    def from_sequences(cls, sequences: list[S.Sequence], embodiment: S.Embodiment | None = None) -> InMemoryCorpus:
        """Concatenate in-memory sequences (tests, procedural data)."""
        from interprior.reference.io import STATIC_FIELDS, sequence_arrays

        arrays = [sequence_arrays(s) for s in sequences]
        keys = [k for k in arrays[0] if all(k in a for a in arrays)]
        lengths = np.array([s.num_frames for s in sequences], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        fields = {k: np.concatenate([a[k] for a in arrays], axis=0) for k in keys if k not in STATIC_FIELDS}
        static = {k: [a[k] for a in arrays] for k in keys if k in STATIC_FIELDS}
        return cls([s.sequence_id for s in sequences], starts, lengths, fields, [s.meta for s in sequences],
                   embodiment, float(sequences[0].fps), static)

    # ------------------------------------------------------------------------------------------ access
    def window(self, index: int, start: int, length: int) -> dict[str, np.ndarray]:
        """Frames ``[start, start+length)`` of sequence ``index`` as zero-copy views, keyed like ``fields``."""
        n = int(self.lengths[index])
        if start < 0 or length < 1 or start + length > n:
            raise IndexError(f"window [{start}, {start + length}) outside sequence {index} of {n} frames")
        a = int(self.starts[index]) + start
        return {k: v[a:a + length] for k, v in self.fields.items()}

    def sequence_arrays(self, index: int) -> dict[str, np.ndarray]:
        return self.window(index, 0, int(self.lengths[index]))

    def to_sequence(self, index: int) -> S.Sequence:
        from interprior.reference.io import sequence_from_arrays

        arrays = dict(self.sequence_arrays(index))
        arrays.update({k: v[index] for k, v in self.static.items()})
        return sequence_from_arrays(self.sequence_ids[index], self.metas[index], arrays)

    def window_index(self, length: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """All windows of ``length`` frames every ``stride`` frames: ``(sequence_index, start)`` int64 arrays.
        Sequences shorter than ``length`` contribute none."""
        counts = np.maximum((self.lengths - length) // stride + 1, 0)
        seq = np.repeat(np.arange(len(self), dtype=np.int64), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        start = (np.arange(int(counts.sum()), dtype=np.int64) - first) * stride
        return seq, start

    def gather(self, seq_index: np.ndarray, start: np.ndarray, length: int) -> dict[str, np.ndarray]:
        """A batch of windows, ``(N, length, ...)`` per field, in one vectorised gather."""
        rows = (self.starts[seq_index] + start)[:, None] + np.arange(length)[None]
        return {k: v[rows] for k, v in self.fields.items()}

    def sample_windows(self, n: int, length: int, rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
        """``n`` windows drawn uniformly over all valid window positions; adds ``sequence_index`` and ``start``."""
        rng = rng or np.random.default_rng()
        counts = np.maximum(self.lengths - length + 1, 0)
        if counts.sum() == 0:
            raise ValueError(f"no sequence has {length} frames")
        seq = rng.choice(len(self), size=n, p=counts / counts.sum())
        start = (rng.random(n) * counts[seq]).astype(np.int64)
        batch = self.gather(seq, start, length)
        batch["sequence_index"], batch["start"] = seq, start
        return batch


class _Fields:
    """The datasets of one sequence for loading: from its /index record, or opened by name on first use."""

    def __init__(self, ref, sid: str, record: tuple):
        self.ref, self.sid = ref, sid
        if len(record) == 4:  # an index record: every field known up front
            self.by_key, self.gid = {f[0]: f for f in record[2]}, None
        else:
            self.by_key, self.gid = {}, record[2]

    def has(self, key: str) -> bool:
        return key in self.by_key if self.gid is None else self.gid.__contains__(key.encode("utf-8"))

    def get(self, key: str) -> tuple:
        f = self.by_key.get(key)
        if f is None:
            if self.gid is not None:
                try:
                    dsid = h5py.h5d.open(self.gid, key.encode("utf-8"))
                except (KeyError, ValueError, TypeError):
                    dsid = None
                if dsid is not None:
                    off, shape, dtype = dataset_entry(dsid)
                    f = self.by_key[key] = self.ref._field(self.sid, key, dsid, shape, dtype, off)
            if f is None:
                raise InputError(self.ref.path, f"sequences/{self.sid}/{key}", "missing (pass fields=... to load "
                                                                              "only fields every sequence has)")
        return f


def _common_fields(fields_of: list[_Fields]) -> tuple[str, ...]:
    """Fields of the first sequence that the others have too (checked on a sample of up to 64 for speed;
    a sequence missing one of them raises while loading)."""
    from interprior.reference.io import SEQUENCE_DTYPES

    sample = fields_of[:: max(1, len(fields_of) // 64)]
    return tuple(k for k in SEQUENCE_DTYPES if all(f.has(k) for f in sample))


def _whole(ref, fields: _Fields, key: str) -> np.ndarray:
    _, dsid, shape, dtype, _, _, off = fields.get(key)
    arr = np.empty(shape, dtype=dtype)
    if arr.size:
        if off is not None:
            ref._pread(arr, off, f"sequences/{fields.sid}/{key}")
        else:
            dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, arr)
    return arr


_MAX_IOV = 512  # buffers per preadv call (Linux allows 1024)
_MAX_RUN = 1 << 30  # bytes per call (Linux moves at most ~2 GiB per read)


def _read_runs(ref, reads: list[tuple[int, np.ndarray]]) -> None:
    """Read every ``(offset, destination)`` in file order, one ``preadv`` per run of adjacent byte ranges."""
    reads.sort(key=lambda r: r[0])
    i, n = 0, len(reads)
    while i < n:
        off, first = reads[i]
        bufs, end, j = [first], off + first.nbytes, i + 1
        while j < n and reads[j][0] == end and len(bufs) < _MAX_IOV and end - off < _MAX_RUN:
            bufs.append(reads[j][1])
            end += reads[j][1].nbytes
            j += 1
        if read_into(ref._fh, bufs, off) != end - off:
            raise InputError(ref.path, "sequences", f"file is shorter than its datasets (byte {end}; truncated?)")
        i = j


class WindowDataset(torch.utils.data.Dataset):
    """A ``torch.utils.data.Dataset`` of every window of ``length`` frames (every ``stride`` frames).

    Item i is a dict of torch tensors keyed like :attr:`InMemoryCorpus.fields` (shape ``(length, ...)``) plus
    ``sequence_index`` and ``start`` (int64 scalars); the default collate stacks them into batches.
    """

    def __init__(self, corpus: InMemoryCorpus, length: int, stride: int = 1, fields: tuple[str, ...] | None = None):
        self.corpus = corpus
        self.length = int(length)
        self.keys = tuple(fields) if fields is not None else tuple(corpus.fields)
        self.seq_index, self.starts = corpus.window_index(self.length, stride)

    def __len__(self) -> int:
        return int(self.seq_index.shape[0])

    def __getitem__(self, i: int) -> dict:
        s, t = int(self.seq_index[i]), int(self.starts[i])
        w = self.corpus.window(s, t, self.length)
        item = {k: torch.from_numpy(np.ascontiguousarray(w[k])) for k in self.keys}
        item["sequence_index"] = torch.tensor(s)
        item["start"] = torch.tensor(t)
        return item
