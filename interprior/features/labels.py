"""Contact labels from distances and kinematics: pure numpy kernels with thresholds in a dataclass.

Definitions (all thresholds are fields of :class:`ContactConfig`, stored as ``contact/*`` attributes):

``contact/body (T, B) int8``
    ``1`` where the body's signed distance to the object is below ``contact_distance`` (2 cm),
    ``-1`` where it is above ``no_contact_distance`` (10 cm), ``0`` (unknown) in between — the three-way
    InterMimic label (formats.md §5.3, columns 331:383), so a policy is not punished for near misses.

``contact/ground (T, B) int8``, same coding as ``contact/body``
    ``1`` where the body's lowest point is below ``ground_height`` (3 cm above z = 0) **and** the body's
    horizontal speed is below ``ground_speed`` (0.3 m/s, a planted, non-sliding support); ``-1`` where the
    lowest point is above ``ground_clear_height`` (10 cm: surely off the floor); ``0`` in between (low but
    sliding or lifting).  Computed for every body (feet, but also hands or the pelvis when someone sits on the
    floor); the embodiment's foot bodies are the usual consumers.

``contact/object (T,) int8`` — "the object is held or moved by the human"
    ``held = touched AND NOT resting AND NOT falling`` where

    * ``touched``: some body is within ``contact_distance`` of the object (min over bodies of the signed
      distance < 2 cm);
    * ``resting``: the object is supported by the floor (its lowest point below ``floor_support_height``,
      2 cm) **and** still (speed below ``rest_speed`` 0.05 m/s and angular speed below
      ``rest_angular_speed`` 0.3 rad/s) — a box being pushed along the floor is moving, hence *moved by
      the human*; a box merely touched where it stands is not;
    * ``falling``: the object is off the floor and accelerates downwards at more than ``fall_accel``
      (half of g) — it was released and flies freely even if a hand is still within 2 cm.

    Supports other than the floor (a table top) are not known to the reference, so an object at rest on a
    table and touched by a hand counts as held.  Runs shorter than ``min_run_frames`` (isolated flips of
    one or two frames) are removed last, both ways.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

GRAVITY = 9.81


@dataclass
class ContactConfig:
    """Thresholds of the contact labels (metres, m/s, rad/s, m/s^2, frames)."""

    contact_distance: float = 0.02
    no_contact_distance: float = 0.10
    ground_height: float = 0.03
    ground_speed: float = 0.3
    ground_clear_height: float = 0.10
    floor_support_height: float = 0.02
    rest_speed: float = 0.05
    rest_angular_speed: float = 0.3
    fall_accel: float = 0.5 * GRAVITY
    min_run_frames: int = 3

    def __post_init__(self) -> None:
        if not 0 <= self.contact_distance <= self.no_contact_distance:
            raise ValueError(
                f"need 0 <= contact_distance <= no_contact_distance, got {self.contact_distance}, "
                f"{self.no_contact_distance}"
            )

    def as_attrs(self) -> dict:
        return {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def body_contact_labels(signed_distance: np.ndarray, contact: float = 0.02, no_contact: float = 0.10) -> np.ndarray:
    """Three-way labels ``(T, B) int8`` from signed distances ``(T, B)`` metres: 1 if ``d < contact``,
    -1 if ``d > no_contact``, else 0.  NaN distances (no object) are -1."""
    d = np.asarray(signed_distance)
    out = np.zeros(d.shape, np.int8)
    out[d < contact] = 1
    out[(d > no_contact) | np.isnan(d)] = -1
    return out


def ground_contact_labels(
    lowest_height: np.ndarray, horizontal_speed: np.ndarray, height: float = 0.03, speed: float = 0.3,
    clear_height: float = 0.10,
) -> np.ndarray:
    """Body-floor contact ``(T, B) int8``: 1 where the lowest point ``(T, B)`` m is below ``height`` above
    z = 0 and the horizontal speed ``(T, B)`` m/s below ``speed``; -1 where the lowest point is above
    ``clear_height``; 0 otherwise."""
    h = np.asarray(lowest_height)
    v = np.asarray(horizontal_speed)
    out = np.zeros(h.shape, np.int8)
    out[(h < height) & (v < speed)] = 1
    out[h > clear_height] = -1
    return out


def remove_short_runs(flags: np.ndarray, min_run: int) -> np.ndarray:
    """Flip runs of equal values shorter than ``min_run`` frames in a boolean track ``(T,)``, except runs
    touching either end (they may continue outside the clip).  Runs of ones are removed first (short
    blips), then runs of zeros (short gaps)."""
    x = np.asarray(flags, bool).copy()
    if min_run <= 1 or x.size < 3:
        return x
    for value in (True, False):
        change = np.flatnonzero(np.diff(x.astype(np.int8))) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [x.size]])
        for s, e in zip(starts, ends, strict=True):
            if x[s] == value and e - s < min_run and s > 0 and e < x.size:
                x[s:e] = not value
    return x


def object_held_labels(
    min_distance: np.ndarray,
    object_lowest_height: np.ndarray,
    object_lin_vel: np.ndarray,
    object_ang_vel: np.ndarray,
    fps: float,
    cfg: ContactConfig | None = None,
) -> np.ndarray:
    """``contact/object (T,) int8``: the object is held or moved by the human (see the module docstring).

    ``min_distance (T,)`` m: min over bodies of the body-object signed distance; ``object_lowest_height
    (T,)`` m: the posed object's lowest point above z = 0; ``object_lin_vel (T, 3)`` m/s and
    ``object_ang_vel (T, 3)`` rad/s in the world frame; ``fps`` frames per second (for the acceleration).
    """
    cfg = cfg or ContactConfig()
    d = np.asarray(min_distance, np.float64)
    h = np.asarray(object_lowest_height, np.float64)
    v = np.asarray(object_lin_vel, np.float64)
    w = np.asarray(object_ang_vel, np.float64)
    touched = d < cfg.contact_distance
    supported = h < cfg.floor_support_height
    still = (np.linalg.norm(v, axis=-1) < cfg.rest_speed) & (np.linalg.norm(w, axis=-1) < cfg.rest_angular_speed)
    resting = supported & still
    acc_z = vertical_acceleration(v[:, 2], fps)
    falling = (~supported) & (acc_z < -cfg.fall_accel)
    held = touched & ~resting & ~falling
    return remove_short_runs(held, cfg.min_run_frames).astype(np.int8)


def vertical_acceleration(vz: np.ndarray, fps: float) -> np.ndarray:
    """Vertical acceleration ``(T,)`` m/s^2 from vertical velocity ``(T,)`` m/s: central differences
    (one-sided at the ends), smoothed with a 3-frame box filter against capture noise."""
    vz = np.asarray(vz, np.float64)
    if vz.size < 2:
        return np.zeros_like(vz)
    a = np.gradient(vz) * fps
    if a.size >= 3:
        pad = np.concatenate([a[:1], a, a[-1:]])
        a = (pad[:-2] + pad[1:-1] + pad[2:]) / 3.0
    return a
