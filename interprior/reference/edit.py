"""Changing reference files: merging shards into one corpus and crash-safe in-place additions (``contact/*``...).

In-place update protocol (``update_sequences``), per sequence group ``/sequences/<id>``:

1. the new datasets are written under a hidden sibling ``__tmp__<group>`` and the file is flushed — the live
   ``<group>`` is untouched, so a crash here leaves the old data intact plus garbage under a hidden name;
2. the live ``<group>`` (if any) is renamed ``__old__<group>``, ``__tmp__<group>`` is renamed ``<group>``,
   ``__old__<group>`` is unlinked and the file is flushed again.  Renames are single link operations in the
   group's link table, so readers see either the old group or the complete new one, never a half-written one.
3. on the next update (or :func:`recover`) leftovers are repaired: a ``__old__X`` without ``X`` is renamed back
   (rollback), every ``__tmp__*`` is deleted.  Readers and the validator ignore names starting with ``__``.

HDF5 has no metadata journal: a process killed *while the library flushes its metadata cache* can still leave a
file HDF5 refuses to open.  Pass ``copy_on_write=True`` to work on a temporary copy that replaces the file by an
atomic rename at the end (cost: one file copy) when the file is irreplaceable; corpus jobs instead write
per-sequence shards and merge them with :func:`merge_references`, which is always atomic.
Deleted space inside an HDF5 file is not reclaimed; ``h5repack`` compacts a file after many updates.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import h5py
import numpy as np

from interprior.atomic import atomic_path
from interprior.errors import InputError
from interprior.reference.index import consolidate

TMP_PREFIX = "__tmp__"
OLD_PREFIX = "__old__"


def recover(seq_group: h5py.Group) -> list[str]:
    """Repair the leftovers of an interrupted update inside one sequence group; returns what was done."""
    done = []
    for name in list(seq_group.keys()):
        if name.startswith(OLD_PREFIX):
            live = name[len(OLD_PREFIX):]
            if live in seq_group:
                del seq_group[name]
                done.append(f"deleted {name}")
            else:
                seq_group.move(name, live)
                done.append(f"rolled back {live}")
    for name in list(seq_group.keys()):
        if name.startswith(TMP_PREFIX):
            del seq_group[name]
            done.append(f"deleted {name}")
    return done


def update_sequence_group(path: str | Path, seq_id: str, group: str, arrays: Mapping[str, np.ndarray],
                          attrs: Mapping | None = None, *, keep_existing: bool = False,
                          copy_on_write: bool = False, consolidate_index: bool = True) -> None:
    """Add or replace ``/sequences/<seq_id>/<group>`` in place, crash-safely (see module docstring).

    ``arrays`` maps dataset names to arrays; those whose first axis is ``num_frames`` are chunked along time.
    Known fields get their canonical dtype (e.g. ``contact/body`` int8).  ``attrs`` become the group's
    attributes.  ``keep_existing=True`` keeps datasets of the old group that ``arrays`` does not replace.
    ``consolidate_index``: rebuild the file's consolidated ``/index`` at the end (a pass over every sequence's
    objects: a loop of single-sequence updates should pass False and call
    :func:`interprior.reference.io.consolidate_file` once, or use :func:`update_sequences`).
    """
    update_sequences(path, group, {seq_id: arrays}, {seq_id: dict(attrs or {})}, keep_existing=keep_existing,
                     copy_on_write=copy_on_write, consolidate_index=consolidate_index)


def update_sequences(path: str | Path, group: str, arrays_by_seq: Mapping[str, Mapping[str, np.ndarray]],
                     attrs_by_seq: Mapping[str, Mapping] | None = None, *, keep_existing: bool = False,
                     copy_on_write: bool = False, progress: bool = False, consolidate_index: bool = True) -> None:
    """:func:`update_sequence_group` for many sequences with one open of the file (one copy if
    ``copy_on_write``) and one rebuild of the consolidated index."""
    path = Path(path)
    if not group or "/" in group or group.startswith("__"):
        raise InputError(path, group, "group must be a single name such as 'contact'")
    if copy_on_write:
        with atomic_path(path, suffix=".h5.tmp") as tmp:
            shutil.copyfile(path, tmp)
            _update(tmp, path, group, arrays_by_seq, attrs_by_seq or {}, keep_existing, progress, consolidate_index)
    else:
        _update(path, path, group, arrays_by_seq, attrs_by_seq or {}, keep_existing, progress, consolidate_index)


def _update(work: Path, shown: Path, group, arrays_by_seq, attrs_by_seq, keep_existing, progress,
            consolidate_index: bool = True) -> None:
    from interprior.reference.io import SEQUENCE_DTYPES, STATIC_FIELDS, open_h5_checked, write_time_dataset

    h5 = open_h5_checked(work, "r+")
    try:
        compression = str(h5.attrs.get("compression", "none"))
        seqs = h5["sequences"]
        for seq_id, arrays in _progress(arrays_by_seq.items(), progress, f"update {group}"):
            if seq_id not in seqs:
                raise InputError(shown, f"sequences/{seq_id}", "no such sequence")
            g = seqs[seq_id]
            recover(g)
            T = int(g.attrs["num_frames"])
            B = g["human/body_pos"].shape[1] if "human/body_pos" in g else None
            tmp = g.create_group(TMP_PREFIX + group)
            if keep_existing and group in g:
                for name, ds in g[group].items():
                    if name not in arrays:
                        g.copy(ds, tmp, name=name)
                for k, v in g[group].attrs.items():
                    tmp.attrs[k] = v
            for name, arr in arrays.items():
                key = f"{group}/{name}"
                arr = np.asarray(arr)
                if key in SEQUENCE_DTYPES:
                    arr = arr.astype(SEQUENCE_DTYPES[key], copy=False)
                    if key not in STATIC_FIELDS and arr.shape[:1] != (T,):
                        del g[TMP_PREFIX + group]
                        raise InputError(shown, f"sequences/{seq_id}/{key}",
                                         f"first axis must be num_frames={T}, got {arr.shape}")
                    if group in ("contact",) and arr.ndim >= 2 and B is not None and arr.shape[1] != B:
                        del g[TMP_PREFIX + group]
                        raise InputError(shown, f"sequences/{seq_id}/{key}", f"second axis must be {B} bodies")
                write_time_dataset(tmp, name, arr, compression, T)
            for k, v in (attrs_by_seq.get(seq_id) or {}).items():
                tmp.attrs[k] = v
            h5.flush()  # step 1 durable: new data complete under the hidden name
            if group in g:
                g.move(group, OLD_PREFIX + group)
            g.move(TMP_PREFIX + group, group)
            if OLD_PREFIX + group in g:
                del g[OLD_PREFIX + group]
            h5.flush()
        if consolidate_index:  # opening for writing dropped /index: rebuild it so loads stay on the offset path
            consolidate(h5)
    finally:
        h5.close()


def _progress(items, enabled: bool, label: str):
    items = list(items)
    if not enabled:
        yield from items
        return
    from rich.progress import track

    yield from track(items, description=label)


def merge_references(paths: Sequence[str | Path], out: str | Path, progress: bool = False) -> Path:
    """Merge reference shards into one file ``out`` (atomically).

    Embodiments and objects of the same name must be identical across inputs (same body names/parents, same
    mesh hash or vertices); a sequence id present in two inputs is an error naming both files.  Datasets are
    copied chunk by chunk without recompression.  All inputs must share one ``fps``.
    """
    from interprior.reference.io import CREATE_KWARGS, HIDDEN_PREFIX, open_h5_checked, write_root_attrs

    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError(out, None, "nothing to merge")
    out = Path(out)
    seen: dict[str, Path] = {}
    with atomic_path(out, suffix=".h5.tmp") as tmp:
        with h5py.File(tmp, "w", **CREATE_KWARGS) as dst:
            fps = compression = None
            for g in ("embodiments", "objects", "sequences"):
                dst.create_group(g)
            for path in _progress(paths, progress, "merge"):
                src = open_h5_checked(path)
                try:
                    f = float(src.attrs.get("fps"))
                    if fps is None:
                        fps, compression = f, str(src.attrs.get("compression", "none"))
                        write_root_attrs(dst, fps, compression)
                    elif abs(f - fps) > 1e-9:
                        raise InputError(path, "fps", f"fps {f} differs from {fps} of {paths[0]}")
                    for name, g in src.get("embodiments", {}).items():
                        _merge_shared(dst["embodiments"], name, g, path, _same_embodiment)
                    for name, g in src.get("objects", {}).items():
                        _merge_shared(dst["objects"], name, g, path, _same_object)
                    for name, g in src.get("sequences", {}).items():
                        if name.startswith(HIDDEN_PREFIX):
                            continue
                        if name in seen:
                            raise InputError(path, f"sequences/{name}", f"sequence id also in {seen[name]}")
                        seen[name] = path
                        src.copy(g, dst["sequences"], name=name)
                        recover(dst["sequences"][name])
                finally:
                    src.close()
            consolidate(dst)  # the consolidated /index of the merged file (docs/format.md)
    return out


def _merge_shared(dst_parent: h5py.Group, name: str, g: h5py.Group, path: Path, same) -> None:
    if name in dst_parent:
        if not same(dst_parent[name], g):
            raise InputError(path, f"{g.parent.name.strip('/')}/{name}",
                             "differs from the one of the same name in an earlier input")
        return
    g.file.copy(g, dst_parent, name=name)


def _same_embodiment(a: h5py.Group, b: h5py.Group) -> bool:
    return (list(a["body_names"][()]) == list(b["body_names"][()])
            and np.array_equal(a["parents"][()], b["parents"][()]))


def _same_object(a: h5py.Group, b: h5py.Group) -> bool:
    ha, hb = a.attrs.get("mesh_sha256", ""), b.attrs.get("mesh_sha256", "")
    if ha and hb:
        return ha == hb
    return a["vertices"].shape == b["vertices"].shape and np.array_equal(a["vertices"][()], b["vertices"][()])
