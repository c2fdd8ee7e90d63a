"""Retarget reference sequences to a robot: batches of sequences -> one solve -> G1 reference sequences.

:func:`retarget_sequences` is the in-memory entry point (sequences + their body names + object meshes -> robot
sequences with metrics); :func:`retarget_file` drives a whole reference file through ``interprior.jobs`` (resumable,
parallel, a failing batch never stops the others) and writes the report.

Output sequences (embodiment ``g1``): ``human/dof_pos (T, 29)`` rad in the embodiment's dof order, root and body
states from MuJoCo forward kinematics of the compiled embodiment model (world, m, wxyz), the object track with
its trajectory scaled horizontally like the human (object size unchanged, see :mod:`interprior.retarget.scaling`),
and ``contact/*`` recomputed on the robot bodies by :mod:`interprior.features`.  ``meta.extra`` records the scale,
its rule, the method and the metrics (JSON).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from interprior.retarget import kinematics as K
from interprior.retarget import solver as SV
from interprior.retarget import targets as TG
from interprior.retarget.robot import RobotModel, load_grid, load_robot, object_sdf_grid, save_grid
from interprior.retarget.scaling import ScalingConfig

from interprior.geometry import rotations as R
from interprior.reference.schema import Sequence, SequenceMeta, human_from_poses, object_from_poses

RETARGET_VERSION = 1


@dataclass
class RetargetConfig:
    robot: str = "g1"
    method: str = "ours"  # ours | gmr (the baseline of benchmarks/bench_retarget.py)
    scaling: ScalingConfig = field(default_factory=ScalingConfig)
    targets: TG.TargetConfig = field(default_factory=TG.TargetConfig)
    solver: SV.SolverConfig = field(default_factory=SV.SolverConfig)
    surface_spacing: float = 0.06  # m, solver collision samples on box/cylinder faces (robot.load_robot)
    surface_max_points: int = 48  # per body
    face_radius: float = 0.04  # m, largest inscribed sphere covering box faces (robot.face_spheres)
    sdf_resolution: int = 64  # object SDF grid samples along the longest axis when the asset has none
    batch_frames: int = 3000  # sequences are solved together up to this many frames
    contacts: bool = True  # recompute contact/* on the robot
    metrics: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> RetargetConfig:
        d = dict(d)
        return cls(scaling=ScalingConfig(**d.pop("scaling", {})), targets=TG.TargetConfig(**d.pop("targets", {})),
                   solver=SV.SolverConfig(**d.pop("solver", {})), **d)  # fmt: skip


@dataclass
class Retargeted:
    sequence: Sequence
    metrics: dict
    seconds: float


def concat_problems(probs: list[SV.Problem]) -> SV.Problem:
    """One batched problem over several sequences: per-frame tensors concatenated, sequence starts recorded so
    the smoothness terms never couple two sequences; per-sequence objects through per-frame SDF callables."""
    if len(probs) == 1:
        return probs[0]
    per_frame = ("targets", "root_ref", "stance", "stance_drift", "hand_contact", "hand_target")
    kw = {k: torch.cat([getattr(p, k) for p in probs]) for k in per_frame}
    lens = [p.targets.shape[0] for p in probs]
    starts = np.cumsum([0] + lens[:-1])
    first = probs[0]
    kw |= {k: getattr(first, k) for k in ("kp_body", "kp_local", "kp_w", "sole_body", "sole_local", "hand_kp",
                                          "col_body", "col_local", "col_radius", "self_pairs",
                                          "self_boxes")}  # fmt: skip
    with_obj = [p for p in probs if p.sdf is not None]
    if with_obj:
        eye = torch.eye(3, dtype=torch.float64)
        kw["obj_pos"] = torch.cat([p.obj_pos if p.sdf is not None else torch.full((n, 3), 1e6, dtype=torch.float64)
                                   for p, n in zip(probs, lens, strict=True)])  # fmt: skip
        kw["obj_rot"] = torch.cat([p.obj_rot if p.sdf is not None else eye.expand(n, 3, 3)
                                   for p, n in zip(probs, lens, strict=True)])  # fmt: skip
        bounds = torch.as_tensor(np.r_[starts, sum(lens)])
        fns = [p.sdf for p in probs]

        def sdf(points: torch.Tensor, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            """Each sequence's own SDF on its contiguous slice of the (frame-sorted) points."""
            order = None
            if len(frames) > 1 and not bool((frames[1:] >= frames[:-1]).all()):
                order = torch.argsort(frames)
                points, frames = points[order], frames[order]
            sd = torch.full((len(points),), 1e3, dtype=points.dtype)
            grad = torch.zeros(len(points), 3, dtype=points.dtype)
            cut = torch.searchsorted(frames, bounds).tolist()
            for i, fn in enumerate(fns):
                a, b = cut[i], cut[i + 1]
                if fn is not None and b > a:
                    sd[a:b], grad[a:b] = fn(points[a:b], frames[a:b])
            if order is not None:
                inv = torch.empty_like(order)
                inv[order] = torch.arange(len(order))
                sd, grad = sd[inv], grad[inv]
            return sd, grad

        kw["sdf"] = sdf
        kw["obj_radius"] = max(p.obj_radius for p in with_obj)
        if all(p.obj_box is not None for p in with_obj):
            kw["obj_box"] = torch.cat([p.obj_box if p.sdf is not None else torch.zeros(n, 2, 3, dtype=torch.float64)
                                       for p, n in zip(probs, lens, strict=True)])  # fmt: skip
    return SV.Problem(**kw, starts=starts, info={"parts": [p.info for p in probs], "lengths": lens})


def _mujoco_fk(robot: RobotModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World body positions ``(T, B, 3)`` m and orientations ``(T, B, 4)`` wxyz by ``mj_kinematics``."""
    import mujoco

    m, d = robot.model, mujoco.MjData(robot.model)
    pos = np.empty((len(qpos), m.nbody - 1, 3))
    quat = np.empty((len(qpos), m.nbody - 1, 4))
    for t, q in enumerate(qpos):  # ~3 us per frame in MuJoCo; the solver itself never calls MuJoCo
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pos[t], quat[t] = d.xpos[1:], d.xquat[1:]
    return pos, quat


def robot_sequence(x: torch.Tensor, root_ref: torch.Tensor, source: Sequence, info: dict, robot: RobotModel,
                   method: str) -> Sequence:
    """The robot reference for solution ``x (T, 6+D)`` of ``source`` (see the module docstring)."""
    rot = root_ref @ K.so3_exp(x[:, 3:6])
    quat = R.quat_standardize(R.matrix_to_quat(rot.numpy()))
    q = x[:, 6:].numpy()
    qpos = np.concatenate([x[:, 0:3].numpy(), quat, q], 1)
    bpos, bquat = _mujoco_fk(robot, qpos)
    fps = source.fps
    human = human_from_poses(bpos, bquat, fps, dof_pos=q.astype(np.float32))
    obj = object_from_poses(info["object_pos"], source.object.quat, fps)
    sc = info["scale"]
    extra = dict(source.meta.extra or {})
    extra.update(retarget_method=method, retarget_version=RETARGET_VERSION, retarget_scale=float(sc["scale"]),
                 retarget_scale_rule=str(sc["rule"]), retarget_source_embodiment=source.meta.embodiment,
                 retarget_center_xy=json.dumps(info["center_xy"]))  # fmt: skip
    meta = SequenceMeta(**{**asdict(source.meta), "embodiment": robot.name, "extra": extra})
    return Sequence(sequence_id=source.sequence_id, meta=meta, human=human, object=obj, contact=None)


def _contacts(seq: Sequence, robot: RobotModel, mesh, grid):
    from interprior.features.body_surface import surface_from_mjmodel
    from interprior.features.compute import compute_contacts, grid_geometry

    surf = surface_from_mjmodel(robot.model, list(robot.tree.body_names))
    return compute_contacts(seq, surf, grid_geometry(grid, np.asarray(mesh.vertices)))


def retarget_sequences(
    seqs: list[Sequence],
    body_names: list[list[str]],
    meshes: dict,
    cfg: RetargetConfig | None = None,
    grids: dict | None = None,
) -> list[Retargeted]:
    """Retarget ``seqs`` (human references whose bodies are ``body_names[i]``) to ``cfg.robot``; ``meshes`` maps
    object ids to :class:`~interprior.reference.schema.ObjectMesh` (missing: no object terms).  ``grids`` caches
    object SdfGrids by id (filled in place).  All sequences are solved in one batched problem."""
    import time

    cfg = cfg or RetargetConfig()
    robot = load_robot(cfg.robot, cfg.surface_spacing, cfg.surface_max_points, cfg.face_radius)
    grids = {} if grids is None else grids
    t0 = time.process_time()
    for s in seqs:
        oid = s.meta.object_id
        if oid in meshes and oid not in grids:
            grids[oid] = object_sdf_grid(meshes[oid], cfg.sdf_resolution)
    t_grid = time.process_time() - t0
    probs, xs = [], []
    t0 = time.process_time()
    if cfg.method == "ours":
        probs = [TG.build_problem(s, n, robot, cfg.scaling, cfg.targets, grids.get(s.meta.object_id))
                 for s, n in zip(seqs, body_names, strict=True)]  # fmt: skip
        x, _log = SV.solve(robot.tree, concat_problems(probs), cfg.solver)
        xs = torch.split(x, [p.targets.shape[0] for p in probs])
    elif cfg.method == "gmr":
        from interprior.retarget.baseline_gmr import gmr_retarget

        for s, n in zip(seqs, body_names, strict=True):
            p = TG.build_problem(s, n, robot, cfg.scaling, cfg.targets, grids.get(s.meta.object_id))
            probs.append(p)
            xs.append(gmr_retarget(s, n, robot, p))
    else:
        raise ValueError(f"RetargetConfig.method must be ours|gmr, got {cfg.method!r}")
    t_solve = time.process_time() - t0
    out = []
    for s, n, p, x in zip(seqs, body_names, probs, xs, strict=True):
        seq = robot_sequence(x, p.root_ref, s, p.info, robot, cfg.method)
        grid = grids.get(s.meta.object_id)
        if cfg.contacts and grid is not None:
            seq.contact = _contacts(seq, robot, meshes[s.meta.object_id], grid)
        m = {}
        if cfg.metrics:
            from interprior.retarget.metrics import retarget_metrics

            m = retarget_metrics(seq, s, n, robot, grid, cfg.targets)
            seq.meta.extra["retarget_metrics"] = json.dumps(m)
        share = s.num_frames / max(sum(q.num_frames for q in seqs), 1)
        out.append(Retargeted(seq, m, share * t_solve))
    del t_grid
    return out


# ------------------------------------------------------------------------------------------------ files
def _batches(ref, ids: list[str], batch_frames: int) -> list[list[str]]:
    """Consecutive groups of sequence ids of at most ``batch_frames`` frames (a longer sequence is alone)."""
    out: list[list[str]] = []
    cur: list[str] = []
    n = 0
    for sid in ids:
        f = ref.num_frames(sid)
        if cur and n + f > batch_frames:
            out.append(cur)
            cur, n = [], 0
        cur.append(sid)
        n += f
    if cur:
        out.append(cur)
    return out


def retarget_batch(src: str, seq_ids: list[str], cfg_dict: dict, grid_dir: str | None = None):
    """Task body (module level, picklable): retarget ``seq_ids`` of reference file ``src`` -> a Shard holding the
    robot embodiment, the objects used and the robot sequences.  ``grid_dir`` holds ``<object_id>.npz`` SDF grids
    built once per corpus by :func:`retarget_file`."""
    from interprior.embodiments import get_embodiment
    from interprior.errors import InputError
    from interprior.jobs import Shard
    from interprior.reference.io import open_reference
    from interprior.reference.schema import Corpus

    torch.set_num_threads(1)
    cfg = RetargetConfig.from_dict(cfg_dict)
    with open_reference(src) as ref:
        embs = ref.embodiments
        seqs, names, meshes = [], [], {}
        for sid in seq_ids:
            seq = ref.read_sequence(sid)
            emb = embs.get(seq.meta.embodiment)
            if emb is None:
                raise InputError(src, f"/sequences/{sid}.embodiment", f"unknown embodiment {seq.meta.embodiment!r}")
            if emb.kind in ("g1",):
                raise InputError(src, f"/sequences/{sid}.embodiment", "already a robot sequence")
            oid = seq.meta.object_id
            if oid and oid not in meshes:
                mesh = ref.object(oid)
                if mesh is not None:
                    meshes[oid] = mesh
            seqs.append(seq)
            names.append(list(emb.body_names))
    grids = {}
    for oid in meshes:
        path = Path(grid_dir) / f"{_safe(oid)}.npz" if grid_dir else None
        if path is not None and path.is_file():
            grids[oid] = load_grid(path)
    results = retarget_sequences(seqs, names, meshes, cfg, grids)
    robot_emb = get_embodiment(cfg.robot).to_reference()
    corpus = Corpus(embodiments={robot_emb.name: robot_emb},
                    objects={k: v for k, v in meshes.items()},
                    sequences={r.sequence.sequence_id: r.sequence for r in results},
                    attrs={"fps": float(seqs[0].fps) if seqs else 30.0})  # fmt: skip
    notes = [f"{r.sequence.sequence_id}: contact error {r.metrics.get('contact_error_m', 0):.3f} m, "
             f"foot sliding {r.metrics.get('foot_sliding_frac', 0):.3f}" for r in results if r.metrics]
    return Shard(corpus=corpus, notes=notes)


def retarget_file(src: str | Path, out: str | Path, cfg: RetargetConfig | None = None, *, jobs: int = 1,
                  executor: str = "local", report: str | Path | None = None, progress: bool = True,
                  sequence_ids: list[str] | None = None) -> dict:
    """Retarget every human sequence of reference file ``src`` into ``out`` (resumable, parallel; see
    ``interprior.jobs``).  Returns the report dict (job summary, per-sequence metrics, corpus summary) and writes
    it atomically to ``report`` (default ``<out>.retarget.json``); the resolved config is saved beside ``out``."""
    from interprior.retarget.metrics import summarize

    from interprior.atomic import atomic_write_text
    from interprior.jobs import Task, parts_dir, run_job
    from interprior.reference.io import open_reference

    cfg = cfg or RetargetConfig()
    src, out = Path(src), Path(out)
    grid_dir = parts_dir(out) / "sdf"
    with open_reference(src) as ref:
        ids = sequence_ids or list(ref.sequence_ids)
        groups = _batches(ref, ids, cfg.batch_frames)
        frames = {g[0]: sum(ref.num_frames(s) for s in g) for g in groups}
        for oid in sorted({ref.meta(s).object_id for s in ids} - {""}):  # once per object, reused by every task
            path = grid_dir / f"{_safe(oid)}.npz"
            mesh = ref.object(oid)
            if mesh is not None and not path.is_file():
                save_grid(path, object_sdf_grid(mesh, cfg.sdf_resolution))
    tasks = [Task(key="+".join(g) if len(g) < 4 else f"{g[0]}+{len(g) - 1}more:{hash_ids(g)}", fn=retarget_batch,
                  args=(str(src), g, cfg.to_dict(), str(grid_dir)), source=str(src), frames_hint=frames[g[0]])
             for g in groups]  # fmt: skip
    job = run_job(tasks, out, jobs=jobs, executor=executor, progress=progress, description=f"retarget {cfg.robot}",
                  config={"src": str(src), "retarget": cfg.to_dict()})  # fmt: skip
    per_seq: dict[str, dict] = {}
    if out.exists():
        with open_reference(out) as ref:
            for sid in ref.sequence_ids:
                m = (ref.meta(sid).extra or {}).get("retarget_metrics")
                if m:
                    per_seq[sid] = json.loads(m)
    rep = {"job": job.to_dict(), "config": cfg.to_dict(), "summary": summarize(per_seq), "sequences": per_seq}
    atomic_write_text(Path(report) if report else out.with_name(out.name + ".retarget.json"),
                      json.dumps(rep, indent=1, default=float))  # fmt: skip
    return rep


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def hash_ids(ids: list[str]) -> str:
    import hashlib

    return hashlib.sha1("\n".join(ids).encode()).hexdigest()[:10]
