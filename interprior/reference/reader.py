"""Reading reference files: version-checked open, whole sequences, windows ``[t, t+H)``, metadata, meshes.

Window reads go through low-level ``h5py.h5d`` ids with a hyperslab selection, so only the chunks a window
touches are read and decompressed, with little per-call overhead.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from interprior import __version__
from interprior.errors import FormatVersionError, InputError
from interprior.reference import schema as S
from interprior.reference.layout import HIDDEN_PREFIX, STATIC_FIELDS, _attr_value, _strings, read_attrs

MAX_OPEN_SEQUENCES = 2048
"""Sequences whose dataset ids a :class:`ReferenceFile` keeps open (least recently used are closed)."""


def open_h5_checked(path: str | Path, mode: str = "r", **h5_kwargs) -> h5py.File:
    """Open a reference file, refusing non-reference files and newer format versions with a clear message."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, "file not found")
    try:
        import hdf5plugin  # noqa: F401  (registers the Blosc filter)
    except ImportError:  # pragma: no cover - hdf5plugin is a core dependency
        pass
    try:
        h5 = h5py.File(path, mode, **h5_kwargs)
    except OSError as exc:
        raise InputError(path, None, f"not a readable HDF5 file (truncated or corrupt?): {exc}") from exc
    fmt = _attr_value(h5.attrs.get("format", ""))
    if fmt != S.FORMAT_NAME:
        h5.close()
        raise InputError(path, "format", f"not an interprior reference file (format attribute {fmt!r})")
    version = int(_attr_value(h5.attrs.get("format_version", -1)))
    if version > S.FORMAT_VERSION:
        h5.close()
        raise FormatVersionError(path, "format_version",
                                 f"file is format version {version}, this interprior {__version__} reads up to "
                                 f"version {S.FORMAT_VERSION}: upgrade interprior (pip install -U interprior)")
    if version < 1:
        h5.close()
        raise InputError(path, "format_version", f"invalid format version {version}")
    return h5


class ReferenceFile:
    """Read access to one reference file: metadata, whole sequences and windows ``[start, start+length)``.

    Only the datasets (and, for windows, the chunks) asked for are read.  Use as a context manager or call
    :meth:`close`.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        # no chunk cache: random windows rarely revisit a chunk, and without one many sequences can stay open
        # cheaply (HDF5 then decompresses straight into the output buffer)
        self.h5 = open_h5_checked(self.path, rdcc_nbytes=0)
        self._seqs = self.h5["sequences"] if "sequences" in self.h5 else {}
        self._handles: OrderedDict[str, tuple] = OrderedDict()  # LRU of per-sequence dataset ids
        self._mspaces: dict[tuple, h5py.h5s.SpaceID] = {}
        self._embodiments: dict[str, S.Embodiment] | None = None
        self._objects: dict[str, S.ObjectMesh] | None = None

    def __enter__(self) -> ReferenceFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._handles.clear()
        self._mspaces.clear()
        self.h5.close()

    @property
    def attrs(self) -> dict:
        return read_attrs(self.h5)

    @property
    def fps(self) -> float:
        return float(self.h5.attrs.get("fps", S.DEFAULT_FPS))

    @property
    def sequence_ids(self) -> list[str]:
        return [k for k in self._seqs.keys() if not k.startswith(HIDDEN_PREFIX)]

    def __len__(self) -> int:
        return len(self.sequence_ids)

    def __contains__(self, seq_id: str) -> bool:
        return seq_id in self._seqs

    @property
    def embodiments(self) -> dict[str, S.Embodiment]:
        if self._embodiments is None:
            g = self.h5.get("embodiments", {})
            self._embodiments = {k: read_embodiment(g[k], k) for k in g.keys()}
        return self._embodiments

    @property
    def objects(self) -> dict[str, S.ObjectMesh]:
        if self._objects is None:
            g = self.h5.get("objects", {})
            self._objects = {k: read_object(g[k], k) for k in g.keys()}
        return self._objects

    def object(self, object_id: str) -> S.ObjectMesh | None:
        """One object's mesh (and extras), or None when the file has no such object."""
        if self._objects is not None:
            return self._objects.get(object_id)
        g = self.h5.get("objects", {})
        return read_object(g[object_id], object_id) if object_id in g else None

    def _group(self, seq_id: str) -> h5py.Group:
        if seq_id not in self._seqs or seq_id.startswith(HIDDEN_PREFIX):
            raise InputError(self.path, f"sequences/{seq_id}", "no such sequence")
        return self._seqs[seq_id]

    def meta(self, seq_id: str) -> S.SequenceMeta:
        """Provenance attributes of one sequence (no arrays are read)."""
        return meta_from_attrs(read_attrs(self._group(seq_id)))

    def num_frames(self, seq_id: str) -> int:
        return int(self._group(seq_id).attrs["num_frames"])

    def _datasets(self, seq_id: str) -> tuple:
        """Cached per-sequence handles: (meta, num_frames, [(key, low-level dataset id, shape, dtype, timed)],
        contact attrs).  Low-level ``h5py.h5d`` ids skip the high-level wrappers' per-call overhead."""
        h = self._handles.get(seq_id)
        if h is None:
            g = self._group(seq_id)
            meta = self.meta(seq_id)
            dsets = []
            for grp in ("human", "object", "contact"):
                if grp in g:
                    for name, ds in g[grp].items():
                        if isinstance(ds, h5py.Dataset) and not name.startswith(HIDDEN_PREFIX):
                            key = f"{grp}/{name}"
                            dsets.append((key, ds.id, ds.shape, ds.dtype, key not in STATIC_FIELDS and ds.ndim > 0,
                                          ds.id.get_space()))
            contact_attrs = read_attrs(g["contact"]) if "contact" in g else {}
            h = (meta, int(g.attrs["num_frames"]), dsets, contact_attrs)
            self._handles[seq_id] = h
            if len(self._handles) > MAX_OPEN_SEQUENCES:  # bound open ids (each holds an HDF5 chunk cache)
                self._handles.popitem(last=False)
        else:
            self._handles.move_to_end(seq_id)
        return h

    def read_arrays(self, seq_id: str, start: int = 0, length: int | None = None) -> dict[str, np.ndarray]:
        """The raw arrays of a sequence (or of frames ``[start, start+length)``) keyed ``group/name``."""
        meta, T, dsets, _ = self._datasets(seq_id)
        stop = T if length is None else start + int(length)
        if start < 0 or stop > T or stop <= start:
            raise InputError(self.path, f"sequences/{seq_id}",
                             f"window [{start}, {stop}) is outside the sequence's {T} frames")
        out = {}
        for key, dsid, shape, dtype, timed, fspace in dsets:
            if not timed or (start == 0 and stop == shape[0]):
                arr = np.empty(shape, dtype=dtype)
                if arr.size:
                    dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, arr)
            else:
                wshape = (stop - start,) + shape[1:]
                arr = np.empty(wshape, dtype=dtype)
                fspace.select_hyperslab((start,) + (0,) * (len(shape) - 1), wshape)
                mspace = self._mspaces.get(wshape)
                if mspace is None:
                    mspace = self._mspaces[wshape] = h5py.h5s.create_simple(wshape)
                dsid.read(mspace, fspace, arr)
            out[key] = arr
        return out

    def read_window(self, seq_id: str, start: int, length: int | None) -> S.Sequence:
        """Frames ``[start, start+length)`` of ``seq_id`` (all fields) without reading the other chunks."""
        meta, _, _, contact_attrs = self._datasets(seq_id)
        arrays = self.read_arrays(seq_id, start, length)
        return sequence_from_arrays(seq_id, meta, arrays, contact_attrs)

    def read_sequence(self, seq_id: str) -> S.Sequence:
        """The whole sequence ``seq_id`` as a :class:`~interprior.reference.schema.Sequence`."""
        return self.read_window(seq_id, 0, None)

    def iter_sequences(self, ids: Iterable[str] | None = None):
        for sid in ids if ids is not None else self.sequence_ids:
            yield self.read_sequence(sid)


def open_reference(path: str | Path) -> ReferenceFile:
    """Open a reference file for reading (checks the format name and version)."""
    return ReferenceFile(path)


def meta_from_attrs(a: dict) -> S.SequenceMeta:
    known = {k: a[k] for k in ("dataset", "source_file", "source_sha256", "subject", "gender", "object_id",
                               "embodiment") if k in a}
    opt = {k: a[k] for k in S.SEQUENCE_OPTIONAL_ATTRS if k in a}
    skip = set(known) | set(opt) | {"num_frames", "fps"}
    return S.SequenceMeta(**{"dataset": "", **known}, fps=float(a.get("fps", S.DEFAULT_FPS)), **opt,
                          extra={k: v for k, v in a.items() if k not in skip})


def sequence_from_arrays(seq_id: str, meta: S.SequenceMeta, arrays: dict[str, np.ndarray],
                         contact_attrs: dict | None = None) -> S.Sequence:
    def group(prefix: str) -> dict:
        return {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith(prefix + "/")}

    human = S.HumanTrack(**{k: v for k, v in group("human").items() if k in S.HUMAN_FIELDS + S.HUMAN_OPTIONAL})
    obj = S.ObjectTrack(**{k: v for k, v in group("object").items() if k in S.OBJECT_FIELDS})
    c = group("contact")
    contact = None
    if "body" in c and "object" in c:
        contact = S.ContactTrack(**{k: v for k, v in c.items() if k in S.CONTACT_FIELDS},
                                 attrs=dict(contact_attrs or {}))
    return S.Sequence(seq_id, meta, human, obj, contact)


def read_embodiment(g: h5py.Group, name: str) -> S.Embodiment:
    a = read_attrs(g)
    return S.Embodiment(
        name=name, kind=str(a.pop("kind", "")), body_names=_strings(g["body_names"]),
        parents=g["parents"][()].astype(np.int32),
        joint_names=_strings(g["joint_names"]) if "joint_names" in g else None,
        dof_names=_strings(g["dof_names"]) if "dof_names" in g else None,
        rest_offsets=g["rest_offsets"][()] if "rest_offsets" in g else None, attrs=a,
    )  # fmt: skip


def read_object(g: h5py.Group, name: str) -> S.ObjectMesh:
    a = read_attrs(g)
    extra: dict[str, np.ndarray] = {}
    sub_attrs: dict = {}

    def visit(rel, obj):
        if isinstance(obj, h5py.Dataset) and rel not in ("vertices", "faces"):
            extra[rel] = obj[()]
        elif isinstance(obj, h5py.Group):
            sub_attrs.update({f"{rel}/{k}": v for k, v in read_attrs(obj).items()})

    g.visititems(visit)
    return S.ObjectMesh(
        object_id=name, vertices=g["vertices"][()], faces=g["faces"][()], source=str(a.pop("source", "")),
        centering=str(a.pop("centering", "")), mesh_sha256=str(a.pop("mesh_sha256", "")), extra=extra,
        attrs={**a, **sub_attrs},
    )  # fmt: skip


def load_corpus(path: str | Path) -> S.Corpus:
    """Read a whole reference file into memory (small corpora; see ``InMemoryCorpus`` for training)."""
    with open_reference(path) as ref:
        seqs = {sid: ref.read_sequence(sid) for sid in ref.sequence_ids}
        attrs = ref.attrs
        return S.Corpus(embodiments=dict(ref.embodiments), objects=dict(ref.objects), sequences=seqs, attrs=attrs)
