"""Object-shape augmentation in training (paper Sec. 3.2: "we augment object shapes"; supplementary E).

One compiled scene serves every simulation (``mujoco.batch``), so the K shapes of the run's object all live in the
object body as K sets of collision geoms.  Each simulation enables one set through its per-simulation
``geom_contype`` / ``geom_conaffinity`` and takes that shape's mass, centre of mass and inertia (``Batch.expand``;
:meth:`interprior.sim.backend.MujocoCBackend.apply_object_variants`).  Shape 0 is the original object; the compiled
model's own values (what a backend without per-simulation fields sees) are shape 0's.  The reference is not changed
("without altering the reference"): the motion library keeps the original shape's interaction terms, while the
simulated state's signed distances come from each simulation's own shape (a stacked SDF grid, ``object_index`` =
the simulation's shape).

Variants are affine scalings about the object origin (uniform and per-axis, :func:`sample_variants` of the asset
pipeline, the same sampler as ``interprior assets build --augment``): an affine map keeps convex hulls convex, so
each variant reuses the corpus' decomposition, and its mass properties follow exactly (below).  Thickness variants
need a new decomposition and are left to the asset pipeline.  The ranges are ours (the paper gives none):
+-10 % overall and +-5 % per axis, small enough that the reference hand placements still meet the surface.

Frames and units: object frame (the frame of the reference ``object.pos/quat``), metres, kg.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from interprior.geometry.sdf import SdfGrid


@dataclass(frozen=True)
class ShapeRandomization:
    """``count`` scaled variants of the run's object besides the original (0: off)."""

    count: int = 0
    uniform_scale: tuple[float, float] = (0.9, 1.1)  # overall factor
    axis_scale: tuple[float, float] = (0.95, 1.05)  # extra per-axis factor of "nonuniform" variants
    kinds: tuple[str, ...] = ("uniform", "nonuniform")
    seed: int = 0  # fixed by default: runs with different seeds train on the same shapes (set it to vary them)
    sdf_resolution: int = 128  # samples along the longest axis of a rebuilt (per-axis scaled mesh) SDF grid, with
    # the asset pipeline's thin-part rule (its defaults: shape 0's grid comes from the same builder)


def variant_scales(cfg: ShapeRandomization) -> np.ndarray:
    """(K, 3) per-axis scale factors, row 0 = (1, 1, 1) the original, then ``cfg.count`` seeded variants."""
    from interprior.assets_pipeline.augment import AugmentConfig, sample_variants

    if "thickness" in cfg.kinds:
        raise ValueError("ShapeRandomization: thickness variants need a new convex decomposition; build them with "
                         "`interprior assets build --augment` instead")
    aug = AugmentConfig(count=int(cfg.count), seed=int(cfg.seed), uniform_scale=tuple(cfg.uniform_scale),
                        axis_scale=tuple(cfg.axis_scale), kinds=tuple(cfg.kinds))
    return np.array([[1.0, 1.0, 1.0]] + [p.scale for p in sample_variants(aug)], dtype=np.float64)


def scaled_inertia(inertia: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) about the COM of a body of uniform density after the map ``r -> S r`` (S = diag(scale)).

    With the second moment ``M = int r r^T dV = tr(I)/2 * 1 - I``, the mapped body has ``M' = det(S) S M S`` and
    ``I' = tr(M') 1 - M'`` (same density, so mass scales by det(S) as well)."""
    inertia = np.asarray(inertia, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    m2 = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    m2s = np.prod(s) * (s[:, None] * m2 * s[None, :])
    return np.trace(m2s) * np.eye(3) - m2s


def scaled_object(obj, scale, sdf_resolution: int = 128, base_sdf: SdfGrid | None = None):
    """The object scaled per axis by ``scale`` (3,) about its origin: a :class:`~interprior.sim.scene.BoxObject`
    or :class:`~interprior.sim.mesh_object.MeshObject` of the same kind, with vertices, hulls, mass properties and
    SDF grid of the scaled shape (uniform: ``base_sdf`` -- default the object's own grid -- rescaled exactly;
    per-axis: rebuilt from the scaled mesh by the asset pipeline's builder at ``sdf_resolution``)."""
    from interprior.sim.mesh_object import MeshObject
    from interprior.sim.scene import BoxObject

    s = np.asarray(scale, dtype=np.float64).reshape(3)
    if np.any(s <= 0):
        raise ValueError(f"scale factors must be positive, got {s}")
    if isinstance(obj, BoxObject):
        return BoxObject(tuple(float(h * f) for h, f in zip(obj.half_extents, s, strict=True)), name=obj.name)
    if not isinstance(obj, MeshObject):
        raise TypeError(f"shape randomisation supports BoxObject and MeshObject, got {type(obj).__name__}")
    uniform = bool(np.allclose(s, s[0], rtol=0, atol=1e-12))
    if uniform:
        sdf = (base_sdf if base_sdf is not None else obj.sdf_grid()).scaled(float(s[0]))
    else:
        import trimesh

        from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid

        mesh = trimesh.Trimesh(np.asarray(obj.vertices) * s, np.asarray(obj.faces), process=False)
        sdf, _ = build_sdf_grid(mesh, SdfConfig(resolution=int(sdf_resolution)))
    det = float(np.prod(s))
    return dataclasses.replace(
        obj, vertices=np.asarray(obj.vertices) * s, hulls=tuple(np.asarray(h) * s for h in obj.hulls),
        volume_m3=None if obj.volume_m3 is None else obj.volume_m3 * det,
        com=None if obj.com is None else np.asarray(obj.com) * s,
        inertia_unit_density=None if obj.inertia_unit_density is None
        else scaled_inertia(obj.inertia_unit_density, s), sdf=sdf)


def support_points(obj) -> np.ndarray:
    """(P, 3) m object frame: the vertices of the convex hull of the object's collision shapes (the lowest point
    of the object in any pose is one of them)."""
    from scipy.spatial import ConvexHull

    from interprior.sim.scene import BoxObject

    if isinstance(obj, BoxObject):
        h = np.asarray(obj.half_extents, dtype=np.float64)
        return np.array([[x, y, z] for x in (-h[0], h[0]) for y in (-h[1], h[1]) for z in (-h[2], h[2])])
    v = obj.collision_vertices()
    return v[ConvexHull(v).vertices]


def add_geoms(spec, body, obj, cfg, prefix: str) -> list:
    """The collision geoms of ``obj`` on ``body`` (names start with ``prefix``)."""
    from interprior.sim.scene import BoxObject, add_box_geoms

    if isinstance(obj, BoxObject):
        return add_box_geoms(spec, body, obj, cfg, prefix)
    return obj.add_geoms(spec, body, cfg, prefix)


def mass_properties(obj, cfg) -> dict:
    """MuJoCo's compiled mass, ``ipos`` (3,) m, ``iquat`` (4,) wxyz and principal ``inertia`` (3,) kg m^2 of
    ``obj`` alone as a free body (what the scene would give it without variants)."""
    import mujoco

    spec = mujoco.MjSpec()
    if hasattr(obj, "add_to_spec"):
        obj.add_to_spec(spec, "object", cfg)
    else:
        from interprior.sim.scene import add_box_object

        add_box_object(spec, obj, cfg)
    m = spec.compile()
    b = m.body("object").id
    return {"mass": float(m.body_mass[b]), "ipos": m.body_ipos[b].copy(), "iquat": m.body_iquat[b].copy(),
            "inertia": m.body_inertia[b].copy()}


@dataclass
class ObjectVariants:
    """The K shapes of a scene's object body (shape 0 = the original); arrays indexed by shape."""

    scales: np.ndarray  # (K, 3) per-axis factors
    geom_ids: list  # K int arrays: each shape's collision geoms in the compiled model
    mass: np.ndarray  # (K,) kg
    ipos: np.ndarray  # (K, 3) m, centre of mass in the body frame
    iquat: np.ndarray  # (K, 4) wxyz, principal axes in the body frame
    inertia: np.ndarray  # (K, 3) kg m^2, principal moments
    support: np.ndarray  # (K, P, 3) m, convex-hull vertices (padded by repeating a vertex)
    sdf: SdfGrid  # stacked (K) grids, object frame

    @property
    def count(self) -> int:
        return int(len(self.mass))


def add_object_variants(spec, obj, cfg, shapes: ShapeRandomization, body_name: str,
                        base_sdf: SdfGrid | None = None) -> tuple[list, list, np.ndarray]:
    """Add the ``shapes.count`` scaled variants' geoms to the object body ``body_name`` already holding ``obj``.

    Returns (the K objects, ``obj`` first; each one's collision geom names; scales (K, 3)).  Sets the body's
    explicit inertial to shape 0's, so the model's own values are the original object's."""
    scales = variant_scales(shapes)
    if base_sdf is None:  # computed once (a bare mesh's grid is built here, not once per variant)
        base_sdf = obj.sdf_grid()
    objs = [obj] + [scaled_object(obj, s, shapes.sdf_resolution, base_sdf) for s in scales[1:]]
    body = spec.body(body_name)
    names = [[g.name for g in body.geoms if g.contype != 0 or g.conaffinity != 0]]
    for k, v in enumerate(objs[1:], start=1):
        names.append([g.name for g in add_geoms(spec, body, v, cfg, prefix=f"{body_name}_v{k}_")])
    base = mass_properties(obj, cfg)
    body.explicitinertial = True
    body.fullinertia = [float("nan")] * 6
    body.mass, body.ipos, body.iquat = base["mass"], base["ipos"].tolist(), base["iquat"].tolist()
    body.inertia = base["inertia"].tolist()
    return objs, names, scales


def collect_variants(model, objs: list, names: list, scales: np.ndarray, cfg,
                     base_sdf: SdfGrid | None) -> ObjectVariants:
    """:class:`ObjectVariants` from the compiled ``model`` and what :func:`add_object_variants` returned."""
    from interprior.geometry.sdf import stack_grids

    props = [mass_properties(o, cfg) for o in objs]
    sup = [support_points(o) for o in objs]
    p = max(len(s) for s in sup)
    support = np.stack([np.concatenate([s, np.repeat(s[:1], p - len(s), axis=0)]) for s in sup])
    grids = [base_sdf if base_sdf is not None else objs[0].sdf_grid()] + [o.sdf_grid() for o in objs[1:]]
    return ObjectVariants(
        scales=np.asarray(scales, dtype=np.float64),
        geom_ids=[np.array([model.geom(n).id for n in ns], dtype=np.int64) for ns in names],
        mass=np.array([q["mass"] for q in props]), ipos=np.stack([q["ipos"] for q in props]),
        iquat=np.stack([q["iquat"] for q in props]), inertia=np.stack([q["inertia"] for q in props]),
        support=support, sdf=stack_grids([g.numpy() for g in grids]))


def assign_variants(n: int, k: int, generator=None):
    """(n,) int64 shape per simulation: every shape equally often (``arange(n) % k``), in a seeded random order."""
    import torch

    perm = torch.randperm(n, generator=generator)
    return (perm % k).to(torch.int64)


def floor_lift(support: np.ndarray, variant: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray,
               touch: float = 0.01) -> np.ndarray:
    """(n,) m to add to the object's z at a reset so a scaled shape starts where the original would.

    ``support`` (K, P, 3) object-frame hull vertices, ``variant`` (n,) shapes, ``obj_pos`` (n, 3) m world and
    ``obj_quat`` (n, 4) wxyz world of the reset pose (chosen for shape 0).  Where the original's lowest point is
    within ``touch`` m of the floor (z = 0) or below it, the variant's lowest point is put at the original's (a
    resting object keeps resting); elsewhere the variant is only lifted out of the floor if it reaches into it."""
    from interprior.geometry import rotations as R

    q = np.asarray(obj_quat, dtype=np.float64)[:, None]
    z = lambda pts: (R.quat_rotate(np.broadcast_to(q, pts.shape[:-1] + (4,)), pts)[..., 2]).min(-1)  # noqa: E731
    z0 = z(np.broadcast_to(support[0], (len(q),) + support.shape[1:])) + obj_pos[:, 2]
    zk = z(support[np.asarray(variant)]) + obj_pos[:, 2]
    return np.where(z0 < touch, z0 - zk, np.maximum(0.0, -zk))
