"""Everything the retargeter needs of one robot, resolved once: the compiled MuJoCo model (from the embodiment
registry's ``MjSpec``), its kinematic tree, the keypoint map bound to body indices, collision surface samples
and the self-collision proxy pairs; plus the object distance fields the solver queries.

Frames: robot body frames as in the embodiment; points in metres in their body's frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from interprior.retarget import kinematics as K
from interprior.retarget.keypoints import KeypointMap, keypoint_map

#: Self-collision proxy pairs (body name patterns, ``{s}`` = left/right): forearms/hands against the trunk and
#: thighs, hands against each other, and the two shanks/feet.  Each body is represented by its collision surface
#: samples treated as small spheres (:data:`SELF_RADIUS`).
SELF_PAIRS = (
    ("{s}_shoulder_yaw_link", "torso_link"), ("{s}_elbow_link", "torso_link"), ("{s}_wrist_roll_link", "torso_link"),
    ("{s}_wrist_pitch_link", "torso_link"), ("{s}_wrist_yaw_link", "torso_link"), ("{s}_wrist_yaw_link", "pelvis"),
    ("{s}_elbow_link", "pelvis"), ("{s}_wrist_yaw_link", "{s}_shoulder_pitch_link"),
    ("{s}_wrist_yaw_link", "{s}_hip_yaw_link"), ("{s}_wrist_yaw_link", "{s}_hip_roll_link"),
    ("left_wrist_yaw_link", "right_wrist_yaw_link"), ("left_wrist_pitch_link", "right_wrist_yaw_link"),
    ("right_wrist_pitch_link", "left_wrist_yaw_link"),
    ("left_knee_link", "right_knee_link"), ("left_ankle_roll_link", "right_ankle_roll_link"),
    ("left_knee_link", "right_ankle_roll_link"), ("right_knee_link", "left_ankle_roll_link"),
    ("left_hip_yaw_link", "right_hip_yaw_link"),
)  # fmt: skip


@dataclass
class RobotModel:
    name: str
    model: object  # mujoco.MjModel
    tree: K.KinematicTree
    kmap: KeypointMap
    kp_body: torch.Tensor  # (K,)
    kp_local: torch.Tensor  # (K,3) m
    col_body: torch.Tensor  # (P,)
    col_local: torch.Tensor  # (P,3) m
    col_radius: torch.Tensor  # (P,) m: swept-sphere radius of each sample (capsules, spheres; 0 on box faces)
    sole_body: torch.Tensor  # (F,)
    sole_local: torch.Tensor  # (F,S,3) m
    self_pairs: tuple[torch.Tensor, ...]  # (sphere body (Q,), centre (Q,3) m, radius (Q,) m, pair a (M,), pair b (M,))
    rest_keypoints: np.ndarray  # (K,3) m, world, at the zero pose standing on the floor
    #: box primitives kept exact against self-collision spheres: (box body (Kb,), centre (Kb,3) m and rotation
    #: (Kb,3,3) in the body frame, half extents (Kb,3) m, sphere index (M,) and box index (M,) of each pair)
    self_boxes: tuple[torch.Tensor, ...] | None = None

    @property
    def dof_names(self) -> tuple[str, ...]:
        return self.tree.dof_names


def proxy_spheres(prims, tree: K.KinematicTree, step: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sphere proxies ``(body (Q,), centre (Q,3) m in the body frame, radius (Q,) m)`` of collision primitives
    (:class:`interprior.embodiments.CollisionPrimitive`): capsules/cylinders as 3 spheres along their axis, boxes as
    spheres of the smallest half-extent on a grid spaced at most ``step`` times that radius (inscribed: the union
    stays inside the box; its faces dip by at most ``r (1 - sqrt(1 - step**2 / 4))`` between centres), spheres as
    themselves."""
    from interprior.geometry import rotations as R

    body, cen, rad = [], [], []
    for p in prims:
        rot = R.quat_to_matrix(np.asarray(p.quat, np.float64))
        if p.kind in ("capsule", "cylinder"):
            r, h = p.size[0], p.size[1]
            local = np.array([[0, 0, -h], [0, 0, 0], [0, 0, h]], np.float64)
            rr = np.full(3, r)
        elif p.kind == "box":  # spheres of the smallest half-extent on a grid over the two larger axes
            half = np.asarray(p.size, np.float64)
            r = float(half.min())
            axes = [np.linspace(-(h - r), h - r, int(np.ceil((h - r) / (step * r))) + 1) if h > r else np.zeros(1)
                    for h in half]  # fmt: skip
            local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            rr = np.full(len(local), r)
        elif p.kind == "sphere":
            local, rr = np.zeros((1, 3)), np.array([p.size[0]])
        else:
            continue
        body += [tree.body_index(p.body)] * len(rr)
        cen.append(local @ rot.T + np.asarray(p.pos))
        rad.append(rr)
    return np.asarray(body, np.int64), np.concatenate(cen), np.concatenate(rad)


def face_spheres(prims, tree: K.KinematicTree, radius: float = 0.05, step: float = 0.6
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Swept-sphere samples ``(body (Q,), centre (Q,3) m body frame, radius (Q,) m)`` covering the faces of box and
    cylinder primitives from inside: spheres of radius ``r = min(radius, smallest half-extent)`` touching each
    face, centres on a grid spaced ``step * r`` (a flat object pressing a face between centres enters by at most
    ``r (1 - sqrt(1 - step**2 / 2))``, 4 mm at the defaults), so the union never leaves the primitive.  Cylinders:
    their proxy spheres (:func:`proxy_spheres`: three along the axis, conservative at the flat ends)."""
    from interprior.geometry import rotations as R

    body, cen, rad = [], [], []
    for p in prims:
        if p.kind != "box":
            b, c, r = proxy_spheres([p], tree)
            body.append(b), cen.append(c), rad.append(r)
            continue
        half = np.asarray(p.size, np.float64)
        r = float(min(radius, half.min()))
        inner = half - r  # centres live in this box
        axes = [np.linspace(-a, a, int(np.ceil(2 * a / (step * r))) + 1) if a > 1e-9 else np.zeros(1) for a in inner]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        shell = grid[np.any(np.isclose(np.abs(grid), inner, atol=1e-9), axis=1)]  # centres touching a face
        rot = R.quat_to_matrix(np.asarray(p.quat, np.float64))
        body.append(np.full(len(shell), tree.body_index(p.body)))
        cen.append(shell @ rot.T + np.asarray(p.pos))
        rad.append(np.full(len(shell), r))
    return np.concatenate(body).astype(np.int64), np.concatenate(cen), np.concatenate(rad)


def _surface(model, body_names: list[str], spacing: float, max_points: int = 48
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision-surface samples ``(points (P,3) m body frame, body index (P,), radius (P,) m)``: capsules and
    spheres are swept spheres (axis samples with the capsule radius), boxes surface points with radius 0
    (:mod:`interprior.features.body_surface`).  A sample's clearance is ``distance(centre) - radius``."""
    from interprior.features.body_surface import surface_from_mjmodel

    surf = surface_from_mjmodel(model, body_names, spacing=spacing, min_points=4, max_points=max_points)
    return surf.points.astype(np.float64), surf.body_index.astype(np.int64), surf.radius.astype(np.float64)


#: Collision samples of the metrics (m, per body at most 400): dense enough that an object edge or corner cannot
#: hide between samples (measured on the benchmark clips: with the solver's 6 cm samples a 1.5 cm check found
#: frames > 1 cm deep that the 6 cm samples called clean; 2 and 3 cm checks still missed some of them).
METRIC_SPACING = 0.015


@lru_cache(maxsize=4)
def metric_surface(name: str = "g1") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(body (P,), local (P,3) m, radius (P,) m)`` collision samples of the penetration metrics
    (:data:`METRIC_SPACING`), independent of the solver's own (coarser) samples; cached per process."""
    robot = load_robot(name)
    pts, idx, rad = _surface(robot.model, list(robot.tree.body_names), METRIC_SPACING, max_points=400)
    return torch.from_numpy(idx), torch.from_numpy(pts), torch.from_numpy(rad)


@lru_cache(maxsize=8)
def load_robot(name: str = "g1", surface_spacing: float = 0.06, surface_max_points: int = 48,
               face_radius: float = 0.04) -> RobotModel:
    """Compile ``get_embodiment(name)`` and bind its keypoint map, with collision samples every
    ``surface_spacing`` m on box/cylinder faces (at most ``surface_max_points`` per body; capsules and spheres are
    swept spheres whatever the spacing) plus :func:`face_spheres` of radius <= ``face_radius`` m on box faces;
    cached per process."""
    from interprior.embodiments import get_embodiment

    emb = get_embodiment(name)
    model = emb.build_spec().compile()
    tree = K.tree_from_model(model)
    kmap = keypoint_map(emb.kind if emb.kind in ("g1",) else name)
    kp_body = torch.tensor([tree.body_index(k.robot_body) for k in kmap.keypoints])
    kp_local = torch.tensor([k.offset for k in kmap.keypoints], dtype=torch.float64)
    pts, idx, rad = _surface(model, list(tree.body_names), surface_spacing, surface_max_points)
    # box and cylinder faces: the surface samples above sit up to surface_spacing apart, so an object edge can
    # press between them; inscribed spheres cover the faces (dip <= 3 % of r at step 0.5) for a few samples each
    flat = [p for p in emb.collision_primitives() if p.kind in ("box", "cylinder")]
    if flat:
        fb, fc, fr = face_spheres(flat, tree, radius=face_radius)
        pts, idx, rad = np.concatenate([pts, fc]), np.concatenate([idx, fb]), np.concatenate([rad, fr])
    order = np.argsort(idx, kind="stable")  # sorted by body: kinematics.points_world goes body by body
    pts, idx, rad = pts[order], idx[order], rad[order]
    sole_body = torch.tensor([tree.body_index(f[0]) for f in kmap.feet])
    sole_local = torch.tensor([f[1] for f in kmap.feet], dtype=torch.float64)
    prims = emb.collision_primitives()
    boxes = [p for p in prims if p.kind == "box"]
    nb_body, nb_c, nb_r = proxy_spheres([p for p in prims if p.kind != "box"], tree)
    bx_body, bx_c, bx_r = proxy_spheres(boxes, tree)
    sph_body, sph_c, sph_r = np.r_[nb_body, bx_body], np.r_[nb_c, bx_c], np.r_[nb_r, bx_r]
    from_box = np.r_[np.zeros(len(nb_body), bool), np.ones(len(bx_body), bool)]
    box_body = np.array([tree.body_index(p.body) for p in boxes], np.int64)
    qa, qb, sa, kb = [], [], [], []
    for a, b in SELF_PAIRS:  # the b side's boxes are exact boxes (sphere-box distance), the rest sphere pairs
        for s in (("left", "right") if "{s}" in a + b else ("",)):
            ia = np.flatnonzero(sph_body == tree.body_index(a.format(s=s)))
            ib = np.flatnonzero((sph_body == tree.body_index(b.format(s=s))) & ~from_box)
            qa.append(np.repeat(ia, len(ib)))
            qb.append(np.tile(ib, len(ia)))
            ik = np.flatnonzero(box_body == tree.body_index(b.format(s=s)))
            sa.append(np.repeat(ia, len(ik)))
            kb.append(np.tile(ik, len(ia)))
    t = torch.from_numpy
    self_pairs = (t(sph_body), t(sph_c), t(sph_r), t(np.concatenate(qa)), t(np.concatenate(qb)))
    from interprior.geometry import rotations as R

    self_boxes = (t(box_body), torch.tensor([p.pos for p in boxes], dtype=torch.float64),
                  t(R.quat_to_matrix(np.array([p.quat for p in boxes], np.float64))),
                  torch.tensor([p.size for p in boxes], dtype=torch.float64), t(np.concatenate(sa)), t(np.concatenate(kb)))
    x0 = torch.zeros(1, tree.num_vars, dtype=torch.float64)
    fk = K.forward(tree, x0, torch.eye(3, dtype=torch.float64)[None])
    ns = sole_local.shape[1]
    sole_z = K.points_world(fk, sole_body.repeat_interleave(ns), sole_local.reshape(-1, 3))[..., 2].min()
    rest = K.points_world(fk, kp_body, kp_local)[0].numpy().copy()
    rest[:, 2] -= float(sole_z)
    return RobotModel(name, model, tree, kmap, kp_body, kp_local, torch.from_numpy(idx), torch.from_numpy(pts),
                      torch.from_numpy(rad), sole_body, sole_local, self_pairs, rest, self_boxes)  # fmt: skip


# ------------------------------------------------------------------------------------------ object distances
def object_sdf_grid(mesh, resolution: int = 64):
    """An ``SdfGrid`` (object frame) for ``mesh`` (:class:`~interprior.reference.schema.ObjectMesh`): the one
    stored with the asset (``extra["sdf/values"]``, ``"sdf/origin"``, ``"sdf/spacing"``) when present, else built
    by the asset pipeline's narrow-band builder (``interprior.assets_pipeline.sdf_grid.build_sdf_grid``) at
    ``resolution`` samples along the longest axis (64: ~1.3 cm voxels for a 0.6 m table; enough for a 1 cm
    penetration tolerance, and a few seconds per object once per corpus)."""
    from interprior.geometry.sdf import SdfGrid

    ex = getattr(mesh, "extra", {}) or {}
    if {"sdf/values", "sdf/origin", "sdf/spacing"} <= set(ex):
        return SdfGrid(np.asarray(ex["sdf/origin"], np.float32), np.asarray(ex["sdf/spacing"], np.float32),
                       np.asarray(ex["sdf/values"], np.float16))  # fmt: skip
    import trimesh
    from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid

    tm = trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), process=False)
    grid, _info = build_sdf_grid(tm, SdfConfig(resolution=resolution, thin_fraction=0.0))
    return grid


def save_grid(path, grid) -> None:
    """Write an SdfGrid to ``path`` (.npz) atomically."""
    from interprior.atomic import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, origin=np.asarray(grid.origin), spacing=np.asarray(grid.spacing), values=np.asarray(grid.values))


def load_grid(path):
    """Read an SdfGrid written by :func:`save_grid`."""
    from interprior.geometry.sdf import SdfGrid

    with np.load(path) as z:
        return SdfGrid(z["origin"], z["spacing"], z["values"])


def sdf_function(grid):
    """Solver-side distance callable: object-frame points ``(M,3)`` torch (and, unused here, their frame
    indices ``(M,)``) -> ``(sd (M,), grad (M,3))`` in the points' dtype (the lookup itself is float32),
    with ``grad`` the unit outward gradient (from the nearest-surface vector: ``-sign(sd) vec/|vec|``)."""
    from interprior.geometry.sdf import query_sdf

    g = grid.to("cpu")

    def fn(points: torch.Tensor, frames: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            sd, vec = query_sdf(g, points.to(torch.float32))
        n = vec / (vec * vec).sum(-1, keepdim=True).sqrt().clamp(min=1e-9)
        dt = points.dtype if points.is_floating_point() else torch.float64
        return sd.to(dt), (-torch.sign(sd)[:, None] * n).to(dt)

    return fn

