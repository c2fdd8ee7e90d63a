"""Collision primitives and masses of the SMPL-X humanoid's 52 bodies (InterMimic order).

One primitive per body, in the body frame (z-up, x forward, y left; world-aligned at the rest pose):

* capsules along the bone to the body's child joint for limbs, spine, neck, collar bones and finger segments
  (fingertip segments continue their parent's direction), a sphere for the pelvis and the head, boxes for the
  feet, toes and palms;
* sizes: from the body model's rest vertices when model files exist (:func:`shape_from_vertices`: each vertex goes
  to the body with the largest skinning weight; capsule radius = median vertex distance to the bone axis, box =
  5–95 % vertex extents), else from the β = 0 anthropometric defaults below (:func:`default_shape`);
* masses: de Leva (1996, J. Biomech. 29:1223, adjusted Zatsiorsky–Seluyanov table, male) segment mass fractions of
  the total mass — 70 kg by default, or 1000 kg/m³ × the body mesh volume when vertices and faces are known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES as NAMES

DEFAULT_TOTAL_MASS = 70.0  # kg, a reference adult (mean-shape default; no volume without model files)
BODY_DENSITY = 1000.0  # kg/m³, whole-body density ≈ water

# de Leva 1996 segment mass, % of body mass (male): head+neck 6.94, trunk 43.46 (upper 15.96, middle 16.33,
# lower 11.17), upper arm 2.71, forearm 1.62, hand 0.61, thigh 14.16, shank 4.33, foot 1.37.  Split across our
# bodies: middle trunk halves to Torso/Spine; upper trunk 70 % Chest + 15 % per Thorax; head+neck 80/20;
# hand 50 % palm + 50 % over 15 finger segments; foot 75 % Ankle + 25 % Toe.
_MASS_PERCENT = {
    "Pelvis": 11.17, "Torso": 16.33 / 2, "Spine": 16.33 / 2, "Chest": 15.96 * 0.70, "Thorax": 15.96 * 0.15,
    "Neck": 6.94 * 0.2, "Head": 6.94 * 0.8, "Shoulder": 2.71, "Elbow": 1.62, "Wrist": 0.61 * 0.5,
    "finger": 0.61 * 0.5 / 15, "Hip": 14.16, "Knee": 4.33, "Ankle": 1.37 * 0.75, "Toe": 1.37 * 0.25,
}  # fmt: skip

# β = 0 default radii (m) of the capsule bodies, anthropometric estimates for an average adult, and the fraction of
# the bone the capsule's axis spans (start, end).
_CAPSULE = {
    "Hip": (0.065, 0.12, 0.88), "Knee": (0.05, 0.1, 0.9), "Torso": (0.09, 0.2, 0.8), "Spine": (0.085, 0.2, 0.8),
    "Chest": (0.105, 0.15, 0.55), "Neck": (0.05, 0.15, 0.85), "Thorax": (0.055, 0.2, 0.8),
    "Shoulder": (0.045, 0.15, 0.85), "Elbow": (0.037, 0.12, 0.88),
    "1": (0.009, 0.15, 0.85), "2": (0.008, 0.15, 0.85), "3": (0.007, 0.1, 0.9),
}  # fmt: skip
_THUMB_EXTRA_RADIUS = 0.002  # m
_TIP_LENGTH_FRACTION = 0.75  # fingertip segment length / its parent segment length
_PELVIS_RADIUS, _HEAD_RADIUS, _HEAD_CENTER = 0.095, 0.1, (0.015, 0.0, 0.09)  # m
_HEEL_BACK, _FOOT_HALF_WIDTH, _SOLE_BELOW_TOE, _FOOT_TOP_ABOVE_TOE = 0.06, 0.045, 0.022, 0.03  # m
_TOE_LENGTH = 0.05  # m
_PALM_HALF_WIDTH, _PALM_HALF_THICKNESS = 0.045, 0.012  # m
_FINGERS = ("Index", "Middle", "Pinky", "Ring", "Thumb")


@dataclass(frozen=True)
class Primitive:
    """A collision geom in its body's frame. capsule: ``fromto`` (6,) m and ``size = (radius,)``; sphere: ``pos``
    and ``size = (radius,)``; box: ``pos`` and ``size`` = half-extents (axis-aligned). ``mass`` kg."""

    kind: str
    size: tuple[float, ...]
    mass: float
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fromto: tuple[float, ...] | None = None

    def lowest_z(self) -> float:
        """Lowest point of the geom, body-frame z (m)."""
        if self.kind == "capsule":
            return min(self.fromto[2], self.fromto[5]) - self.size[0]
        if self.kind == "sphere":
            return self.pos[2] - self.size[0]
        return self.pos[2] - self.size[2]


@dataclass(frozen=True)
class BodyShape:
    primitives: tuple[Primitive, ...]  # (52,), InterMimic order
    standing_height: float  # m: pelvis height that puts the lowest geom on z = 0 at the rest pose
    total_mass: float  # kg


def _base(name: str) -> str:
    b = name[2:] if name[:2] in ("L_", "R_") else name
    return "finger" if b[:-1] in _FINGERS else b


def mass_fractions() -> np.ndarray:
    """(52,) fraction of the total mass per body (sums to 1)."""
    f = np.array([_MASS_PERCENT[_base(n)] for n in NAMES]) / 100.0
    return f / f.sum()


def _children(parents: np.ndarray) -> list[list[int]]:
    ch: list[list[int]] = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0:
            ch[p].append(i)
    return ch


def _bone(i: int, joints: np.ndarray, parents: np.ndarray, children: list[list[int]]) -> np.ndarray:
    """Vector (3,) from body i's joint to the end of its bone, in the body frame, metres."""
    name = NAMES[i]
    if name == "Chest":
        return joints[NAMES.index("Neck")] - joints[i]
    if children[i]:
        return joints[children[i][0]] - joints[i]
    parent_bone = joints[i] - joints[parents[i]]  # fingertip: continue the parent's direction
    return _TIP_LENGTH_FRACTION * parent_bone


def _skeleton_primitives(joints: np.ndarray, parents: np.ndarray, radius_of=None, box_of=None,
                         sole_drop: float = 0.0) -> list[Primitive]:
    """Default-geometry primitives (masses 0 here); ``radius_of(i, a, b)`` / ``box_of(i, centre, half)`` may
    override the capsule radius and box extents (vertex fitting); ``sole_drop`` (m) lowers the soles of the foot
    and toe boxes (thicker feet)."""
    children = _children(parents)
    out: list[Primitive] = []
    for i, name in enumerate(NAMES):
        base = name[2:] if name[:2] in ("L_", "R_") else name
        if base == "Pelvis":
            out.append(Primitive("sphere", (radius_of(i, None, None) if radius_of else _PELVIS_RADIUS,), 0.0))
            continue
        if base == "Head":
            r = radius_of(i, np.array(_HEAD_CENTER), None) if radius_of else _HEAD_RADIUS
            out.append(Primitive("sphere", (r,), 0.0, pos=_HEAD_CENTER))
            continue
        if base in ("Ankle", "Toe", "Wrist"):
            centre, half = _box(i, name, joints, children, sole_drop)
            if box_of is not None:
                centre, half = box_of(i, centre, half)
            out.append(Primitive("box", tuple(float(x) for x in half), 0.0, pos=tuple(float(x) for x in centre)))
            continue
        key = base[-1] if base[:-1] in _FINGERS else base
        r, f0, f1 = _CAPSULE[key]
        if base.startswith("Thumb"):
            r += _THUMB_EXTRA_RADIUS
        bone = _bone(i, joints, parents, children)
        a, b = f0 * bone, f1 * bone
        if radius_of is not None:
            r = radius_of(i, a, b)
        out.append(Primitive("capsule", (float(r),), 0.0, fromto=tuple(float(x) for x in np.concatenate([a, b]))))
    return out


def _box(i: int, name: str, joints: np.ndarray, children: list[list[int]],
         sole_drop: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned (centre, half-extents) of the foot, toe and palm boxes in the body frame, metres."""
    base = name[2:]
    sole = _SOLE_BELOW_TOE + float(sole_drop)
    if base == "Ankle":
        toe = joints[children[i][0]] - joints[i]
        lo = np.array([-_HEEL_BACK, min(0.0, toe[1]) - _FOOT_HALF_WIDTH, toe[2] - sole])
        hi = np.array([toe[0], max(0.0, toe[1]) + _FOOT_HALF_WIDTH, toe[2] + _FOOT_TOP_ABOVE_TOE])
    elif base == "Toe":
        lo = np.array([0.0, -_FOOT_HALF_WIDTH, -sole])
        hi = np.array([_TOE_LENGTH, _FOOT_HALF_WIDTH, _FOOT_TOP_ABOVE_TOE * 0.5])
    else:  # Wrist: the palm, from the wrist to the middle finger's base
        mid = joints[NAMES.index(name[:2] + "Middle1")] - joints[i]
        lo = np.array([mid[0] * 0.5 - _PALM_HALF_WIDTH, min(0.0, mid[1]), mid[2] * 0.5 - _PALM_HALF_THICKNESS])
        hi = np.array([mid[0] * 0.5 + _PALM_HALF_WIDTH, max(0.0, mid[1]), mid[2] * 0.5 + _PALM_HALF_THICKNESS])
    return (lo + hi) / 2, (hi - lo) / 2


def _finish(prims: list[Primitive], joints: np.ndarray, total_mass: float) -> BodyShape:
    masses = mass_fractions() * total_mass
    prims = [Primitive(p.kind, p.size, float(m), p.pos, p.fromto) for p, m in zip(prims, masses, strict=True)]
    lowest = min(joints[i][2] + p.lowest_z() for i, p in enumerate(prims))
    return BodyShape(primitives=tuple(prims), standing_height=float(-lowest), total_mass=float(total_mass))


def default_shape(joints: np.ndarray, parents: np.ndarray, total_mass: float = DEFAULT_TOTAL_MASS,
                  sole_drop: float = 0.0) -> BodyShape:
    """Primitives from the anthropometric defaults for rest ``joints`` (52, 3) z-up m relative to the pelvis;
    ``sole_drop`` (m, >= 0) lowers the soles (see ``smplx_humanoid.fit_soles_to_floor``)."""
    joints = np.asarray(joints, dtype=np.float64)
    return _finish(_skeleton_primitives(joints, np.asarray(parents), sole_drop=sole_drop), joints, total_mass)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (m³) of a closed triangle mesh (divergence theorem; orientation-independent).  Taken about
    the vertex centroid, so a mesh with small holes gets a translation-independent estimate."""
    v = np.asarray(vertices, dtype=np.float64)
    v = (v - v.mean(axis=0))[np.asarray(faces)]
    return float(abs(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) / 6.0)


def shape_from_vertices(vertices: np.ndarray, weights: np.ndarray, joints: np.ndarray, parents: np.ndarray,
                        faces: np.ndarray | None = None, total_mass: float = DEFAULT_TOTAL_MASS) -> BodyShape:
    """Primitives fitted to a body mesh at the rest pose.

    vertices (V, 3) z-up m relative to the pelvis joint; weights (V, 52) skinning weights in InterMimic body order;
    joints (52, 3) like vertices; faces (F, 3) optional — when given the total mass is 1000 kg/m³ × mesh volume.
    Bodies with fewer than 4 vertices keep their default size.
    """
    v = np.asarray(vertices, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    owner = np.argmax(np.asarray(weights), axis=1)
    local = {i: v[owner == i] - joints[i] for i in range(len(NAMES))}

    def radius_of(i, a, b):
        pts = local[i]
        if len(pts) < 4:
            return default_r[i]
        if a is None:  # pelvis sphere about the joint
            return float(np.median(np.linalg.norm(pts, axis=1)))
        if b is None:  # head sphere about its centre
            return float(np.median(np.linalg.norm(pts - a, axis=1)))
        return float(np.median(_point_segment_distance(pts, a, b)))

    def box_of(i, centre, half):
        pts = local[i]
        if len(pts) < 4:
            return centre, half
        lo, hi = np.percentile(pts, 5, axis=0), np.percentile(pts, 95, axis=0)
        return (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-3)

    defaults = _skeleton_primitives(joints, np.asarray(parents))
    default_r = [p.size[0] for p in defaults]
    prims = _skeleton_primitives(joints, np.asarray(parents), radius_of=radius_of, box_of=box_of)
    mass = BODY_DENSITY * mesh_volume(v, faces) if faces is not None else total_mass
    return _finish(prims, joints, mass)


def add_geom(body, prim: Primitive, friction: float = 1.0) -> None:
    """Add ``prim`` to an ``MjsBody`` with its mass (MuJoCo derives the inertia from the shape)."""
    import mujoco

    kinds = {"capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
             "box": mujoco.mjtGeom.mjGEOM_BOX}  # fmt: skip
    g = body.add_geom(type=kinds[prim.kind], size=list(prim.size) + [0.0] * (3 - len(prim.size)))
    if prim.fromto is not None:
        g.fromto = list(prim.fromto)
    else:
        g.pos = list(prim.pos)
    g.mass = prim.mass
    g.friction = [friction, 0.005, 0.0001]
    g.condim = 3
