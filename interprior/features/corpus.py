"""``interprior features corpus.h5``: fill ``contact/*`` of every sequence in place.

Per sequence: read it, compute (:func:`interprior.features.compute.compute_contacts`), then replace its
``contact`` group with ``interprior.reference.edit.update_sequence_group`` — crash-safe per sequence, so a
killed run leaves every sequence either untouched or complete.  Resumable: a sequence whose ``contact``
group already carries this ``features_version`` and the same configuration hash is skipped unless
``force``.  A failing sequence is recorded and the batch goes on; the run writes
``<file>.features-report.json`` (counts, failures with file/field/reason, throughput) and the resolved
configuration ``<file>.features-config.json`` beside the corpus.

Labels a converter copied from the source (e.g. InterMimic's ``contact_human``/``contact_obj``) are kept
as ``contact/source_body`` and ``contact/source_object`` the first time features replace them.

With ``jobs > 1`` sequences are computed on a process pool; reading and writing stay in the parent (HDF5
has one writer), so the file is never open twice for writing.
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from interprior.atomic import atomic_write_text
from interprior.errors import InputError
from interprior.features.compute import FEATURES_VERSION, compute_contacts
from interprior.features.geometry import SURFACE_MAX_POINTS, SURFACE_SPACING
from interprior.features.labels import ContactConfig


@dataclass
class FeaturesConfig:
    """Everything that determines the features of a corpus (saved beside it, hashed into each sequence)."""

    contact: ContactConfig = field(default_factory=ContactConfig)
    surface_spacing: float = SURFACE_SPACING
    surface_max_points: int = SURFACE_MAX_POINTS
    backend: str = "auto"  # auto | grid | mesh

    def digest(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:12]


@dataclass
class FeaturesReport:
    path: str
    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    backends: dict[str, str] = field(default_factory=dict)
    surfaces: dict[str, str] = field(default_factory=dict)  # sequence -> body geometry used (vertex path)

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict:
        return {
            "path": self.path, "ok": self.ok, "seconds": round(self.seconds, 3),
            "counts": {"done": len(self.done), "skipped": len(self.skipped), "failed": len(self.failed)},
            "frames_computed": self.frames,
            "frames_per_second": round(self.frames / self.seconds, 1) if self.seconds > 0 else None,
            "object_backends": self.backends, "body_geometry": self.surfaces, "failures": self.failed,
            "done": self.done,
        }  # fmt: skip


def _is_done(contact, digest: str) -> bool:
    if contact is None:
        return False
    a = contact.attrs
    return int(a.get("features_version", -1)) == FEATURES_VERSION and str(a.get("features_config", "")) == digest


# ------------------------------------------------------------------------------------------ workers
_WORKER: dict = {}


def _init_worker(surfaces: dict, geometries: dict, cfg: ContactConfig) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER.update(surfaces=surfaces, geometries=geometries, cfg=cfg)


def _compute_one(seq, vertices=None):
    w = _WORKER
    return compute_contacts(seq, w["surfaces"][seq.meta.embodiment], w["geometries"][seq.meta.object_id], w["cfg"],
                            vertices=vertices)


def vertex_inputs(seq, body_models_dir, cache: dict, body_names: list[str], max_per_body: int = 128):
    """``(vertices (T, P, 3) world m, ids (P,), offsets (B + 1,))`` of the posed body-model mesh of ``seq``
    for ``compute_contacts(..., vertices=...)``, or ``(None, reason)`` when the sequence carries no SMPL
    parameters, the model files are missing, or the posed joints do not reproduce the sequence's bodies
    (median > 2 cm: other parameters/frame), in which case the collision primitives are used."""
    from interprior.body_models import skeleton as sk
    from interprior.features.mesh_vertices import joint_to_body, vertex_segmentation

    h = seq.human
    model_type = str(seq.meta.extra.get("smpl_model", ""))
    if h.smpl_pose is None or h.smpl_trans is None or model_type not in sk.MODEL_TYPES:
        return None, "no SMPL parameters"
    betas = np.zeros(10) if h.betas is None else np.asarray(h.betas, np.float64).reshape(-1)
    key = (model_type, seq.meta.gender, len(betas))
    if key not in cache:
        import warnings

        from interprior.body_models.body_model import BodyModel

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            bm = BodyModel.load(model_type, seq.meta.gender, body_models_dir, num_betas=len(betas))
        seg = None
        if bm.skeleton_kind == "model":
            seg = vertex_segmentation(bm.arrays.weights, joint_to_body(model_type, body_names), len(body_names),
                                      max_per_body)
        cache[key] = (bm, seg)
    bm, seg = cache[key]
    if seg is None:
        return None, "no body-model files"
    verts, joints = bm.vertices(h.smpl_pose, h.smpl_trans, betas)
    table = sk.SMPLX_TO_INTERMIMIC if model_type == "smplx" else sk.SMPLH_TO_INTERMIMIC
    have = table < joints.shape[1]
    err = float(np.median(np.linalg.norm(joints[:, table[have]] - h.body_pos[:, have], axis=-1)))
    if err > 0.02:
        return None, f"posed joints differ from body_pos by {err * 100:.1f} cm (median)"
    ids, offsets = seg
    return (np.ascontiguousarray(verts[:, ids], np.float32), np.arange(len(ids)), offsets), "mesh vertices"


def _arrays(seq, track, digest: str) -> tuple[dict, dict]:
    arrays = {"body": track.body, "object": track.object, "signed_distance": track.signed_distance,
              "nearest": track.nearest, "ground": track.ground}
    old = seq.contact
    if old is not None and "features_version" not in old.attrs:  # labels from the source dataset
        arrays["source_body"] = np.asarray(old.body, np.int8)
        arrays["source_object"] = np.asarray(old.object, np.int8)
    attrs = {**track.attrs, "features_config": digest}
    if old is not None and "source" in old.attrs:
        attrs["source_labels"] = str(old.attrs["source"])
    return arrays, attrs


def _error(path: Path, seq_id: str, exc: BaseException) -> dict:
    if isinstance(exc, InputError):
        return {"sequence": seq_id, "file": exc.path or str(path), "field": exc.field, "reason": exc.reason}
    return {"sequence": seq_id, "file": str(path), "field": f"sequences/{seq_id}",
            "reason": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=4)}


# ------------------------------------------------------------------------------------------- driver
def compute_corpus_features(
    path: str | Path,
    assets_dir: str | Path | None = None,
    jobs: int = 1,
    force: bool = False,
    cfg: FeaturesConfig | None = None,
    progress: bool = True,
    surfaces: dict | None = None,
    body_models_dir: str | Path | None = None,
) -> FeaturesReport:
    """Fill ``contact/*`` of every sequence of reference file ``path`` in place (module docstring).

    ``surfaces`` optionally maps embodiment names to :class:`~interprior.features.body_surface.BodySurface`
    (custom body geometry); others come from the embodiment registry's collision primitives.
    ``body_models_dir``: SMPL-family model files; sequences that carry SMPL parameters then use their posed
    mesh vertices segmented per body (:func:`vertex_inputs`), the others the collision primitives.
    """
    from interprior.features.geometry import object_geometry, surface_for_embodiment
    from interprior.reference.edit import update_sequence_group
    from interprior.reference.io import open_reference

    path = Path(path)
    cfg = cfg or FeaturesConfig()
    digest = cfg.digest() + ("+verts" if body_models_dir else "")
    vcache: dict = {}
    report = FeaturesReport(path=str(path))
    t0 = time.perf_counter()
    atomic_write_text(path.with_name(path.name + ".features-config.json"),
                      json.dumps({"features_version": FEATURES_VERSION, "config_digest": digest,
                                  "assets": str(assets_dir) if assets_dir else None, **asdict(cfg)},
                                 indent=1, sort_keys=True))  # fmt: skip

    surfaces, geometries, pending = dict(surfaces or {}), {}, []
    with open_reference(path) as rf:  # first pass: 1-frame windows (metadata + contact attrs), geometry
        embodiments = rf.embodiments
        objects = rf.objects
        for sid in rf.sequence_ids:
            try:
                head = rf.read_window(sid, 0, 1)
                if not force and _is_done(head.contact, digest):
                    report.skipped.append(sid)
                    continue
                emb, oid = head.meta.embodiment, head.meta.object_id
                if emb not in surfaces:
                    names = embodiments[emb].body_names if emb in embodiments else None
                    surfaces[emb] = surface_for_embodiment(emb, names, cfg.surface_spacing, cfg.surface_max_points)
                if oid not in geometries:
                    if oid not in objects:
                        raise InputError(path, f"sequences/{sid}.object_id", f"object {oid!r} is not in /objects")
                    geometries[oid] = object_geometry(objects[oid], assets_dir, cfg.backend)
                    report.backends[oid] = geometries[oid].kind
                pending.append(sid)
            except Exception as exc:  # noqa: BLE001 - one bad sequence never stops the batch
                report.failed.append(_error(path, sid, exc))

    def write(seq, track) -> None:
        arrays, attrs = _arrays(seq, track, digest)
        # one index rebuild at the end, not one per sequence (each is a pass over the whole file)
        update_sequence_group(path, seq.sequence_id, "contact", arrays, attrs, keep_existing=True,
                              consolidate_index=False)
        report.done.append(seq.sequence_id)
        report.frames += seq.num_frames

    def read(sid):
        with open_reference(path) as rf:
            return rf.read_sequence(sid)

    def verts_for(seq):
        if not body_models_dir:
            return None
        v, note = vertex_inputs(seq, body_models_dir, vcache, surfaces[seq.meta.embodiment].body_names)
        report.surfaces[seq.sequence_id] = note
        return v

    bar = _progress(progress, len(pending))
    try:
        if jobs <= 1:
            for sid in pending:
                try:
                    seq = read(sid)
                    write(seq, compute_contacts(seq, surfaces[seq.meta.embodiment], geometries[seq.meta.object_id],
                                                cfg.contact, vertices=verts_for(seq)))
                except Exception as exc:  # noqa: BLE001
                    report.failed.append(_error(path, sid, exc))
                bar(sid)
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("forkserver")
            with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                                     initargs=(surfaces, geometries, cfg.contact)) as pool:
                queue, running = list(pending), {}
                while queue or running:
                    while queue and len(running) < 2 * jobs:
                        sid = queue.pop(0)
                        try:
                            seq = read(sid)
                            running[pool.submit(_compute_one, seq, verts_for(seq))] = seq
                        except Exception as exc:  # noqa: BLE001
                            report.failed.append(_error(path, sid, exc))
                            bar(sid)
                    done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                    for fut in done:
                        seq = running.pop(fut)
                        try:
                            write(seq, fut.result())
                        except Exception as exc:  # noqa: BLE001
                            report.failed.append(_error(path, seq.sequence_id, exc))
                        bar(seq.sequence_id)
    finally:
        bar(None)
        if report.done:  # the consolidated /index the per-sequence updates dropped
            from interprior.reference.io import consolidate_file

            consolidate_file(path)
        report.seconds = time.perf_counter() - t0
        atomic_write_text(path.with_name(path.name + ".features-report.json"), json.dumps(report.to_dict(), indent=1))
    return report


def _progress(enabled: bool, total: int):
    """A tiny rich progress bar: call with a sequence id to advance, with None to close."""
    if not enabled or total == 0:
        return lambda sid: None
    from rich.progress import Progress

    prog = Progress(transient=False)
    prog.start()
    task = prog.add_task("features", total=total)

    def step(sid):
        if sid is None:
            prog.stop()
        else:
            prog.advance(task)

    return step
