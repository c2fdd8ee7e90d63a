"""From a source reference sequence to the solver's :class:`~interprior.retarget.solver.Problem`.

* keypoints: the source bodies named by the keypoint map, scaled about the floor point under the frame-0 pelvis
  (:mod:`interprior.retarget.scaling`);
* stance ("stick") labels per foot, OmniRetarget's rule on the SOURCE toe: horizontal displacement <= 1 cm per
  frame, plus the toe within ``stance_height`` of the sequence's lowest toe height, runs shorter than 3 frames
  removed;
* hand contact labels: the source's ``contact/body`` hand labels (1 on any wrist/finger body) when present, else
  the source hand joints within ``hand_contact_distance`` of the object surface;
* hand targets: the source wrist in the object frame (unscaled), placed through the scaled-trajectory object pose.

All arrays world frame, metres, wxyz; T frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from interprior.retarget import scaling as S
from interprior.retarget.robot import RobotModel, sdf_function
from interprior.retarget.solver import Problem

from interprior.geometry import rotations as R
from interprior.reference.schema import Sequence


@dataclass
class TargetConfig:
    stick_speed: float = 0.01  # m per frame, source toe xy displacement (OmniRetarget)
    stance_height: float = 0.05  # m above the sequence's lowest toe height
    min_run: int = 3  # frames
    hand_contact_distance: float = 0.03  # m, only when the source has no contact labels
    root_rot_offset: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # wxyz, source pelvis -> robot


def stick_labels(toe_pos: np.ndarray, cfg: TargetConfig) -> np.ndarray:
    """Stance flags ``(T, F)`` from source toe positions ``toe_pos (T, F, 3)`` m (see module docstring)."""
    from interprior.features.labels import remove_short_runs

    p = np.asarray(toe_pos, np.float64)
    step = np.zeros(p.shape[:2])
    step[1:] = np.linalg.norm(p[1:, :, :2] - p[:-1, :, :2], axis=-1)
    step[0] = step[1] if len(p) > 1 else 0.0
    low = p[..., 2] <= p[..., 2].min() + cfg.stance_height
    flags = (step <= cfg.stick_speed) & low
    return np.stack([remove_short_runs(flags[:, f], cfg.min_run) for f in range(p.shape[1])], 1)


def stance_drift(toe_xy: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """``(T, F, 2)`` m: toe xy ``toe_xy (T, F, 2)`` minus its mean over each stance run of ``stance (T, F)``;
    0 off stance."""
    out = np.zeros_like(toe_xy, dtype=np.float64)
    for f in range(stance.shape[1]):
        m = stance[:, f].astype(np.int64)
        ids = np.cumsum(np.concatenate([m[:1], np.clip(np.diff(m), 0, None)])) - 1
        ids = np.where(stance[:, f], ids, -1)
        if not stance[:, f].any():
            continue
        n = ids.max() + 1
        sums = np.zeros((n, 2))
        np.add.at(sums, ids[ids >= 0], toe_xy[ids >= 0, f])
        cnt = np.bincount(ids[ids >= 0], minlength=n)[:, None]
        out[ids >= 0, f] = toe_xy[ids >= 0, f] - (sums / cnt)[ids[ids >= 0]]
    return out


def _first(names: tuple[str, ...], lookup: dict[str, int]) -> int:
    for n in names:
        if n in lookup:
            return lookup[n]
    raise KeyError(f"none of {names} in the source bodies")


def hand_contact_labels(seq: Sequence, body_names: list[str], robot: RobotModel, sdf, cfg: TargetConfig) -> np.ndarray:
    """``(T, H)`` bool: source hand in contact with the object (see module docstring)."""
    lookup = {n: i for i, n in enumerate(body_names)}
    out = []
    for _kp, bodies in robot.kmap.hands:
        idx = [lookup[b] for b in bodies if b in lookup]
        if seq.contact is not None and seq.contact.body is not None and np.any(seq.contact.body[:, idx] != 0):
            out.append(np.any(np.asarray(seq.contact.body)[:, idx] == 1, axis=1))
        elif sdf is not None:
            p = np.asarray(seq.human.body_pos, np.float64)[:, idx]
            local = R.quat_rotate_inverse(np.asarray(seq.object.quat, np.float64)[:, None],
                                          p - np.asarray(seq.object.pos, np.float64)[:, None])  # fmt: skip
            sd, _ = sdf(torch.from_numpy(local.reshape(-1, 3)))
            out.append(sd.numpy().reshape(len(p), -1).min(1) < cfg.hand_contact_distance)
        else:
            out.append(np.zeros(seq.num_frames, bool))
    return np.stack(out, 1)


def _grid_radius(grid) -> float:
    """Bounding radius (m) of an SdfGrid's box about the object-frame origin; 0 without a grid."""
    if grid is None:
        return 0.0
    lo = np.asarray(grid.origin, np.float64)
    hi = lo + (np.asarray(grid.dims, np.float64) - 1) * np.asarray(grid.spacing, np.float64)
    return float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))


def _grid_box(grid, T: int) -> np.ndarray | None:
    """``(T, 2, 3)`` m: the SdfGrid's object-frame box (low, high corners) repeated per frame; None without one."""
    if grid is None:
        return None
    lo = np.asarray(grid.origin, np.float64)
    hi = lo + (np.asarray(grid.dims, np.float64) - 1) * np.asarray(grid.spacing, np.float64)
    return np.broadcast_to(np.stack([lo, hi]), (T, 2, 3))


def build_problem(
    seq: Sequence,
    body_names: list[str],
    robot: RobotModel,
    scaling: S.ScalingConfig,
    cfg: TargetConfig,
    grid=None,
) -> Problem:
    """The solver inputs for ``seq`` whose bodies are ``body_names``; ``grid`` the object's SdfGrid or None."""
    path = f"sequence {seq.sequence_id}"
    hidx = robot.kmap.resolve_human(body_names, path)
    bp = np.asarray(seq.human.body_pos, np.float64)
    kp = bp[:, hidx]
    s, sinfo = S.subject_scale(kp, robot.rest_keypoints, robot.kmap, scaling,
                               meta_height=(seq.meta.extra or {}).get("height"), betas=seq.human.betas,
                               gender=seq.meta.gender)  # fmt: skip
    center = np.asarray(seq.human.root_pos[0, :2], np.float64)
    uniform = S.scale_about(kp, center, s)
    hrot = R.quat_to_matrix(np.asarray(seq.human.body_quat, np.float64)[:, hidx])
    targets = S.bone_targets(kp, robot.kmap.parents, robot.rest_keypoints, uniform[:, 0], robot.kmap.rigid, hrot)
    lookup = {n: i for i, n in enumerate(body_names)}
    toe = bp[:, [_first(f[2], lookup) for f in robot.kmap.feet]]
    stance = stick_labels(toe, cfg)
    drift = stance_drift(S.scale_about(toe, center, s)[..., :2], stance)
    rq = R.quat_mul(np.asarray(seq.human.root_quat, np.float64), np.asarray(cfg.root_rot_offset, np.float64))
    sdf = sdf_function(grid) if grid is not None else None
    obj_pos = S.scale_object_xy(seq.object.pos, center, s)
    obj_rot = R.quat_to_matrix(np.asarray(seq.object.quat, np.float64))
    contact = hand_contact_labels(seq, body_names, robot, sdf, cfg)
    hand_kp = np.array([robot.kmap.index(h[0]) for h in robot.kmap.hands])
    src_hand = kp[:, hand_kp]
    local = np.einsum("tji,thj->thi", obj_rot, src_hand - np.asarray(seq.object.pos, np.float64)[:, None])
    hand_target = obj_pos[:, None] + np.einsum("tij,thj->thi", obj_rot, local)
    w = np.array([[k.w_xy, k.w_xy, k.w_z] for k in robot.kmap.keypoints])
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a))  # noqa: E731
    return Problem(
        kp_body=robot.kp_body, kp_local=robot.kp_local, targets=t(targets), kp_w=t(w),
        root_ref=t(R.quat_to_matrix(rq)), stance=t(stance), stance_drift=t(drift), sole_body=robot.sole_body, sole_local=robot.sole_local,
        hand_kp=t(hand_kp), hand_contact=t(contact), hand_target=t(hand_target),
        col_body=robot.col_body, col_local=robot.col_local, col_radius=robot.col_radius,
        obj_pos=t(obj_pos) if sdf is not None else None, obj_rot=t(obj_rot) if sdf is not None else None,
        sdf=sdf, self_pairs=robot.self_pairs, self_boxes=robot.self_boxes, obj_radius=_grid_radius(grid),
        obj_box=t(_grid_box(grid, seq.num_frames)) if sdf is not None else None,
        info={"scale": sinfo, "center_xy": center.tolist(), "stance_frames": stance.sum(0).tolist(),
              "hand_contact_frames": contact.sum(0).tolist(), "object_pos": obj_pos, "object_local_hand": local,
              "source_keypoints": kp, "scaled_keypoints": uniform},
    )  # fmt: skip
