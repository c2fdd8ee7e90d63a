"""Per-subject human -> robot scaling and the scaled targets.

Rule (configurable, :class:`ScalingConfig`):

* ``mode="height"`` (default): uniform ``s = robot_height / human_height`` (OmniRetarget, robot_height 1.32 m).
  The human height is taken, first hit wins, from the config (``subject_height``), the sequence attribute
  ``height`` (metres), the betas through :mod:`interprior.body_models` when the licensed model files exist, or it
  is *measured* from the motion: the summed median lengths of the keypoint chains (legs, spine, neck) relative to
  the same chains on the robot at its zero pose.
* ``mode="skeleton"``: ``s`` = robot chain length / human chain length (the measured rule, always).
* ``mode="fixed"``: ``s = fixed_scale``.

Applied as a uniform scaling of the human about the floor point under the frame-0 pelvis, ``c = (x0, y0, 0)``:
``p' = c + s (p - c)``.  Feet on the floor stay on the floor and planted feet stay planted.  **The object is not
resized** (the robot must hold the real object, and the reference keeps one object asset per id): its trajectory
gets the same horizontal scaling about ``c`` (``xy' = c + s (xy - c)``) while its height and orientation are kept,
so an object resting on the floor stays on it.  Hand contact targets are the human hand position in the object
frame, unscaled, so hands land on the real surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from interprior.retarget.keypoints import KeypointMap


@dataclass
class ScalingConfig:
    mode: str = "height"  # height | skeleton | fixed
    subject_height: float | None = None  # m, overrides everything in "height" mode
    fixed_scale: float = 0.75
    min_scale: float = 0.5
    max_scale: float = 1.2


def chain_length(points: np.ndarray, kmap: KeypointMap) -> float:
    """Summed length (m) of ``kmap.scale_chains`` for keypoints ``points (T, K, 3)`` or ``(K, 3)``, median over
    frames (bone lengths are constant for rigid skeletons; the median ignores glitches)."""
    p = np.asarray(points, dtype=np.float64)
    p = p[None] if p.ndim == 2 else p
    total = 0.0
    for a, b in kmap.scale_chains:
        total += float(np.median(np.linalg.norm(p[:, kmap.index(a)] - p[:, kmap.index(b)], axis=-1)))
    return total


def height_from_betas(betas: np.ndarray | None, gender: str = "neutral") -> float | None:
    """Standing height (m) of the body model's rest mesh for ``betas``, or None when the licensed model files
    (or :mod:`interprior.body_models`) are unavailable."""
    if betas is None:
        return None
    try:
        import warnings

        from interprior.body_models import BodyModel  # type: ignore[attr-defined]

        with warnings.catch_warnings():  # no model files -> the mean-shape fallback warns; we return None then
            warnings.simplefilter("ignore")
            model = BodyModel.load("smplx", gender, num_betas=int(np.asarray(betas).shape[-1]))
        if getattr(model, "skeleton_kind", "mean_shape") != "model":
            return None
        zeros = np.zeros((1, len(model.joint_names) if hasattr(model, "joint_names") else 55, 3))
        verts = np.asarray(model.vertices(zeros, np.zeros((1, 3)), np.asarray(betas)))
        # vertices are in the parameters' own frame; height along the body's long axis at the rest pose
        ext = verts.reshape(-1, 3).max(0) - verts.reshape(-1, 3).min(0)
        return float(ext.max())
    except Exception:  # noqa: BLE001 - no model files / API not available: fall back to measuring
        return None


def subject_scale(
    human_keypoints: np.ndarray,
    robot_rest_keypoints: np.ndarray,
    kmap: KeypointMap,
    cfg: ScalingConfig,
    meta_height: float | None = None,
    betas: np.ndarray | None = None,
    gender: str = "neutral",
) -> tuple[float, dict]:
    """The scale ``s`` and how it was obtained (``{"rule", "human_height", ...}``).

    ``human_keypoints (T, K, 3)`` m, the source keypoints in map order; ``robot_rest_keypoints (K, 3)`` m, the
    robot's keypoints at its zero pose."""
    l_h = chain_length(human_keypoints, kmap)
    l_r = chain_length(robot_rest_keypoints, kmap)
    info: dict = {"human_chain_m": l_h, "robot_chain_m": l_r}
    if cfg.mode == "fixed":
        s, rule = cfg.fixed_scale, "fixed"
    elif cfg.mode == "skeleton":
        s, rule = l_r / l_h, "skeleton"
    elif cfg.mode == "height":
        h, rule = cfg.subject_height, "config_height"
        if h is None and meta_height:
            h, rule = float(meta_height), "sequence_height"
        if h is None:
            h = height_from_betas(betas, gender)
            rule = "betas_height"
        if h is None:
            h, rule = kmap.robot_height * l_h / l_r, "measured_height"
        info["human_height_m"] = float(h)
        s = kmap.robot_height / float(h)
    else:
        raise ValueError(f"ScalingConfig.mode must be height|skeleton|fixed, got {cfg.mode!r}")
    s = float(np.clip(s, cfg.min_scale, cfg.max_scale))
    info.update(rule=rule, scale=s)
    return s, info


def bone_targets(human_kp: np.ndarray, parents: np.ndarray, robot_rest_kp: np.ndarray, root: np.ndarray,
                 rigid: np.ndarray | None = None, human_rot: np.ndarray | None = None) -> np.ndarray:
    """Keypoint targets ``(T, K, 3)`` m with the robot's proportions and the human's bone directions.

    Each keypoint = its parent's target + (robot bone length) x (unit human bone direction), starting from
    ``root (T, 3)`` (the scaled pelvis).  ``human_kp (T, K, 3)`` m world, ``parents (K,)`` (-1 = root),
    ``robot_rest_kp (K, 3)`` m (robot keypoints at the zero pose, world-aligned body frames).  Bones flagged
    ``rigid (K,)`` (fixed on one robot body: pelvis->hip, torso->shoulder/head, ankle->toe) instead use the
    robot's rest offset rotated by the human parent body's orientation ``human_rot (T, K, 3, 3)`` (the body of
    each keypoint; the humanoid's body frames are world-aligned at rest like the robot's).  Uniform scaling
    cannot absorb the G1's short trunk and arms (measured on the fixtures: 8-10 cm head/shoulder mismatch at
    s = 0.83); bone directions can, so every target is reachable up to joint limits."""
    hk = np.asarray(human_kp, np.float64)
    out = np.empty_like(hk)
    for k, p in enumerate(parents):
        if p < 0:
            out[:, k] = root
            continue
        if rigid is not None and rigid[k] and human_rot is not None:
            out[:, k] = out[:, p] + human_rot[:, p] @ (robot_rest_kp[k] - robot_rest_kp[p])
            continue
        d = hk[:, k] - hk[:, p]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, k] = out[:, p] + np.linalg.norm(robot_rest_kp[k] - robot_rest_kp[p]) * d
    return out


def scale_about(points: np.ndarray, center_xy: np.ndarray, s: float) -> np.ndarray:
    """``c + s (p - c)`` with ``c = (cx, cy, 0)``: points ``(..., 3)`` m."""
    c = np.array([center_xy[0], center_xy[1], 0.0])
    return c + s * (np.asarray(points, dtype=np.float64) - c)


def scale_object_xy(pos: np.ndarray, center_xy: np.ndarray, s: float) -> np.ndarray:
    """Object positions ``(T, 3)`` m with only x, y scaled about ``center_xy``; height unchanged."""
    out = np.asarray(pos, dtype=np.float64).copy()
    out[..., :2] = center_xy + s * (out[..., :2] - center_xy)
    return out
