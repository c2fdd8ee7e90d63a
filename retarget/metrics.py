"""Retargeting quality metrics (OmniRetarget's definitions, docs/embodiments.md §4, plus kinematic checks).

Per sequence, from the robot's world body poses (MuJoCo FK of the written ``dof_pos``) and the source:

* ``pen_floor_frac`` / ``pen_floor_max_m``: fraction of frames in which some robot collision-surface sample lies
  more than 1 cm below the floor (z < -0.01 m), and the deepest penetration (m, >= 0).  Samples: every collision
  primitive of the robot, capsules/spheres as swept spheres (clearance = centre distance - radius), box and
  cylinder faces every 1.5 cm (``robot.METRIC_SPACING``), denser than the solver's own samples so that the
  metric checks the geometry rather than the points the solver constrained;
* ``pen_object_frac`` / ``pen_object_max_m``: the same against the object (signed distance < -0.01 m through the
  object's SDF, object frame);
* ``foot_sliding_frac``: over the frames where the SOURCE toe is stuck (xy displacement <= 1 cm/frame, on the
  ground; both this and the previous frame), the fraction where the robot toe moves more than 1 cm in xy;
* ``contact_error_m``: on source hand-contact frames, the mean distance between the robot hand point and the source
  hand, both in the OBJECT frame (the robot's object pose is the one written with it); ``contact_error_max_m``;
* ``keypoint_error_m``: mean distance between robot keypoints and the uniformly scaled source keypoints, both
  relative to their own pelvis (so global placement is not counted);
* ``limit_violation_frac`` / ``limit_violation_max_rad``: frames with a dof outside its range by > 1e-3 rad;
* ``jerk_rad_s3``: mean |third time difference| of ``dof_pos`` times fps^3; ``max_dof_vel_rad_s``;
* ``self_collision_frac``: frames with a MuJoCo contact deeper than 1 cm between robot geoms that do not touch at
  the zero pose (parent-child pairs are excluded by MuJoCo).

:func:`robot_metrics` needs only the robot sequence (what ``interprior validate`` can check on any G1 file);
:func:`retarget_metrics` adds the source-relative ones.
"""

from __future__ import annotations

import numpy as np
import torch
from interprior.retarget import kinematics as K
from interprior.retarget.robot import RobotModel, sdf_function

from interprior.geometry import rotations as R
from interprior.reference.schema import Sequence

PEN_TOL = 0.01  # m
SLIDE_TOL = 0.01  # m per frame
METRIC_KEYS = (
    "pen_floor_frac", "pen_floor_max_m", "pen_object_frac", "pen_object_max_m", "foot_sliding_frac",
    "contact_error_m", "contact_error_max_m", "keypoint_error_m", "limit_violation_frac", "limit_violation_max_rad",
    "jerk_rad_s3", "max_dof_vel_rad_s", "self_collision_frac",
)  # fmt: skip


def _fk(robot: RobotModel, seq: Sequence):
    """Torch FK of a robot sequence (root pose + dof_pos); equals MuJoCo's (tests/test_retarget_kinematics.py)."""
    h = seq.human
    T = seq.num_frames
    x = torch.zeros(T, robot.tree.num_vars, dtype=torch.float64)
    x[:, 0:3] = torch.from_numpy(np.asarray(h.root_pos, np.float64))
    x[:, 6:] = torch.from_numpy(np.asarray(h.dof_pos, np.float64))
    ref = torch.from_numpy(R.quat_to_matrix(R.quat_normalize(np.asarray(h.root_quat, np.float64))))
    return K.forward(robot.tree, x, ref)


def self_collision_frames(robot: RobotModel, qpos: np.ndarray, depth: float = PEN_TOL) -> np.ndarray:
    """``(T,)`` bool: some robot-robot contact deeper than ``depth`` among geom pairs apart at the zero pose and
    the ``stand`` key.  ``qpos (T, 7 + D)`` MuJoCo layout (wxyz root)."""
    import mujoco

    m = robot.model
    d = mujoco.MjData(m)
    rest: set[tuple[int, int]] = set()
    for q in (np.r_[0, 0, 1, 1, 0, 0, 0, np.zeros(m.nq - 7)], m.key_qpos[0] if m.nkey else None):
        if q is None:
            continue
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        rest |= {tuple(sorted((int(c.geom1), int(c.geom2)))) for c in d.contact[: d.ncon]}
    out = np.zeros(len(qpos), bool)
    for t, q in enumerate(qpos):  # MuJoCo collision is per configuration; cheap (~20 us) and off the hot path
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[: d.ncon]:
            if c.dist < -depth and tuple(sorted((int(c.geom1), int(c.geom2)))) not in rest:
                out[t] = True
                break
    return out


def robot_metrics(seq: Sequence, robot: RobotModel, grid=None) -> dict:
    """Metrics that need only the robot sequence (+ the object's SdfGrid, object frame, when given)."""
    h = seq.human
    fk = _fk(robot, seq)
    from interprior.retarget.robot import metric_surface

    body, local_pts, rad = metric_surface(robot.name)  # dense samples, not the solver's (docstring)
    pc = K.points_world(fk, body, local_pts)  # (T,P,3) swept-sphere centres; clearance = distance - radius
    low = (pc[..., 2] - rad).min(1).values.numpy()
    out = {"frames": int(seq.num_frames)}
    out["pen_floor_frac"] = float(np.mean(low < -PEN_TOL))
    out["pen_floor_max_m"] = float(max(0.0, -low.min()))
    if grid is not None:
        rot = torch.from_numpy(R.quat_to_matrix(np.asarray(seq.object.quat, np.float64)))
        local = (pc - torch.from_numpy(np.asarray(seq.object.pos, np.float64))[:, None]) @ rot
        sd, _ = sdf_function(grid)(local.reshape(-1, 3))
        sdm = (sd.reshape(pc.shape[:2]) - rad).min(1).values.numpy()
        out["pen_object_frac"] = float(np.mean(sdm < -PEN_TOL))
        out["pen_object_max_m"] = float(max(0.0, -sdm.min()))
    q = np.asarray(h.dof_pos, np.float64)
    lo, hi = robot.tree.lower.numpy(), robot.tree.upper.numpy()
    viol = np.maximum(q - hi, 0) + np.maximum(lo - q, 0)
    out["limit_violation_frac"] = float(np.mean(viol.max(1) > 1e-3))
    out["limit_violation_max_rad"] = float(viol.max())
    fps = seq.fps
    out["jerk_rad_s3"] = float(np.abs(np.diff(q, 3, axis=0)).mean() * fps**3) if len(q) > 3 else 0.0
    out["max_dof_vel_rad_s"] = float(np.abs(np.diff(q, axis=0)).max() * fps) if len(q) > 1 else 0.0
    qpos = np.concatenate([h.root_pos, h.root_quat, q], 1)
    out["self_collision_frac"] = float(np.mean(self_collision_frames(robot, qpos)))
    return out


def retarget_metrics(robot_seq: Sequence, source: Sequence, source_body_names: list[str], robot: RobotModel,
                     grid=None, target_cfg=None) -> dict:
    """:func:`robot_metrics` plus foot sliding, hand-object contact error and keypoint error against ``source``
    (same frames).  Stance and contact labels come from the source exactly as the retargeter derives them
    (:mod:`interprior.retarget.targets`), so every method is judged on the same frames."""
    from interprior.retarget import targets as TG

    cfg = target_cfg or TG.TargetConfig()
    out = robot_metrics(robot_seq, robot, grid)
    fk = _fk(robot, robot_seq)
    pk = K.points_world(fk, robot.kp_body, robot.kp_local).numpy()
    kmap = robot.kmap
    lookup = {n: i for i, n in enumerate(source_body_names)}
    toe_src = np.asarray(source.human.body_pos, np.float64)[:, [TG._first(f[2], lookup) for f in kmap.feet]]
    stick = TG.stick_labels(toe_src, cfg)
    both = stick[1:] & stick[:-1]
    toe_kp = [kmap.index(f"{side}_toe") for side in ("left", "right")]
    step = np.linalg.norm(np.diff(pk[:, toe_kp, :2], axis=0), axis=-1)  # (T-1, F)
    out["foot_sliding_frac"] = float(np.mean(step[both] > SLIDE_TOL)) if both.any() else 0.0
    out["stick_frames"] = int(both.sum())
    sdf = sdf_function(grid) if grid is not None else None
    contact = TG.hand_contact_labels(source, source_body_names, robot, sdf, cfg)
    hand_kp = [kmap.index(hh[0]) for hh in kmap.hands]
    hidx = kmap.resolve_human(source_body_names)
    src_hand = np.asarray(source.human.body_pos, np.float64)[:, hidx[hand_kp]]
    src_local = R.quat_rotate_inverse(np.asarray(source.object.quat, np.float64)[:, None],
                                      src_hand - np.asarray(source.object.pos, np.float64)[:, None])  # fmt: skip
    rob_local = R.quat_rotate_inverse(np.asarray(robot_seq.object.quat, np.float64)[:, None],
                                      pk[:, hand_kp] - np.asarray(robot_seq.object.pos, np.float64)[:, None])  # fmt: skip
    e = np.linalg.norm(rob_local - src_local, axis=-1)[contact]
    out["contact_error_m"] = float(e.mean()) if e.size else 0.0
    out["contact_error_max_m"] = float(e.max()) if e.size else 0.0
    out["contact_frames"] = int(contact.sum())
    info = (robot_seq.meta.extra or {})
    s = float(info.get("retarget_scale", 1.0))
    src_kp = np.asarray(source.human.body_pos, np.float64)[:, hidx]
    rel_src = s * (src_kp - src_kp[:, :1])
    rel_rob = pk - pk[:, :1]
    out["keypoint_error_m"] = float(np.linalg.norm(rel_rob - rel_src, axis=-1)[:, 1:].mean())
    return out


def summarize(per_sequence: dict[str, dict]) -> dict:
    """Corpus figures: frame-weighted means of every metric (maxima for the ``*_max_*`` ones)."""
    rows = [m for m in per_sequence.values() if m]
    if not rows:
        return {}
    w = np.array([m.get("frames", 1) for m in rows], np.float64)
    out = {"sequences": len(rows), "frames": int(w.sum())}
    for k in METRIC_KEYS:
        vals = [(m[k], wi) for m, wi in zip(rows, w, strict=True) if k in m]
        if not vals:
            continue
        v, ww = np.array([a for a, _ in vals]), np.array([b for _, b in vals])
        out[k] = float(v.max()) if "_max_" in k or k.startswith("max_") else float((v * ww).sum() / ww.sum())
    return out


#: Thresholds above which :func:`quality_issues` warns (fractions of frames, metres, rad/s).
QUALITY_LIMITS = {"pen_floor_frac": 0.05, "pen_object_frac": 0.10, "limit_violation_frac": 0.0,
                  "self_collision_frac": 0.20, "max_dof_vel_rad_s": 30.0, "foot_sliding_frac": 0.10,
                  "contact_error_m": 0.05}  # fmt: skip


def file_metrics(path, sequence_ids: list[str] | None = None) -> dict[str, dict]:
    """Metrics of every robot sequence of reference file ``path`` (for ``interprior validate``): the
    robot-only ones recomputed now (:func:`robot_metrics`, object SDF from the file's object mesh) merged over
    the source-relative ones the retargeter stored in ``meta.extra["retarget_metrics"]``.  Non-robot sequences
    are skipped."""
    import json

    from interprior.retarget.keypoints import _MAPS
    from interprior.retarget.robot import load_robot, object_sdf_grid

    from interprior.reference.io import open_reference

    out: dict[str, dict] = {}
    grids: dict = {}
    with open_reference(path) as ref:
        embs = ref.embodiments
        for sid in sequence_ids or ref.sequence_ids:
            meta = ref.meta(sid)
            emb = embs.get(meta.embodiment)
            if emb is None or emb.kind not in _MAPS:
                continue
            seq = ref.read_sequence(sid)
            robot = load_robot(meta.embodiment)
            oid = meta.object_id
            if oid and oid not in grids:
                mesh = ref.object(oid)
                grids[oid] = object_sdf_grid(mesh) if mesh is not None else None
            stored = json.loads((meta.extra or {}).get("retarget_metrics", "{}"))
            out[sid] = {**stored, **robot_metrics(seq, robot, grids.get(oid))}
    return out


def quality_issues(metrics: dict, limits: dict | None = None) -> list[tuple[str, str, str]]:
    """``(level, metric, message)`` for every metric over its limit (:data:`QUALITY_LIMITS`); joint-limit
    violations are errors, the rest warnings."""
    out = []
    for k, lim in (limits or QUALITY_LIMITS).items():
        v = metrics.get(k)
        if v is not None and v > lim:
            level = "error" if k == "limit_violation_frac" else "warning"
            out.append((level, k, f"{k} = {v:.4g} exceeds {lim:g}"))
    return out


def add_to_validation(report, path) -> int:
    """Append retargeting-quality issues (check ``"retarget"``) of every robot sequence of ``path`` to a
    ``interprior.reference.validate.ValidationReport`` and the metrics to each sequence's ``stats``; returns the
    number of robot sequences checked.  Meant for the ``interprior validate`` command (the reference layer itself
    does not import the retargeter)."""
    per = file_metrics(path)
    by_id = {s.sequence_id: s for s in report.sequences}
    for sid, m in per.items():
        rep = by_id.get(sid)
        if rep is None:
            continue
        rep.stats.update({f"retarget_{k}": float(v) for k, v in m.items() if isinstance(v, (int, float))})
        issues = quality_issues(m)
        for level, k, msg in issues:
            rep.add(level, "retarget", k, msg)
        if not issues:
            rep.passed("retarget")
    return len(per)
