"""Per-body surface samples: the points whose distance to the object defines a body's signed distance.

Two sources, in order of preference:

* SMPL-family mesh vertices segmented per body (when body-model files exist; see
  ``interprior.features.mesh_vertices``), the geometry InterMimic's upstream labels were computed on;
* the embodiment's **collision primitives** (capsules, boxes, spheres, cylinders, meshes of the simulated
  humanoid or the G1) in each body's frame (:func:`surface_from_primitives`).

Samples are **swept spheres**: a sample is a point with a radius, and the body's signed distance is
``min_p (sdf(p) - radius_p)``.  Spheres are one sample (their centre, exact); capsules are samples along
their axis with the capsule radius — exact for a flat object face at any tilt (the minimum lies on a
sampled end point or the axis is parallel to the face), and within ``0.12 r`` for an object edge across the
axis (axis spacing <= r).  This needs ~5x fewer lookups than surface points and is more accurate.  Boxes,
cylinders, ellipsoids and meshes are sampled on their surface (radius 0, boxes with their corners).

A :class:`BodySurface` stores the samples *flat*, sorted by body: ``points (P, 3)`` metres in the frame of
body ``body_index[p]``, ``radius (P,)`` metres, and ``offsets (B + 1,)`` so that body ``b`` owns
``points[offsets[b]:offsets[b+1]]``.
Flat storage lets small finger bodies carry few points and the torso many without padding waste; per-body
reductions use :func:`segment_min` (``numpy.minimum.reduceat``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interprior.geometry import rotations as R

#: Primitive kinds understood here (MuJoCo names).
PRIMITIVE_KINDS = ("sphere", "capsule", "cylinder", "box", "ellipsoid", "mesh")


@dataclass
class Primitive:
    """One collision shape rigidly attached to body ``body``.

    ``size`` follows MuJoCo: sphere ``(r, -, -)``, capsule/cylinder ``(r, half_length, -)`` along the local z
    axis, box ``(hx, hy, hz)`` half extents, ellipsoid ``(rx, ry, rz)``; metres.  ``pos (3,)`` m and ``quat
    (4,)`` wxyz place the shape in the body frame.  ``vertices (V, 3)`` / ``faces (F, 3)`` only for meshes
    (in the shape's own frame).
    """

    body: int
    kind: str
    size: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


@dataclass
class BodySurface:
    """Surface samples of every body, flat and sorted by body (see the module docstring)."""

    body_names: list[str]
    points: np.ndarray  # (P, 3) float32, metres, each in its own body's frame
    body_index: np.ndarray  # (P,) int32, non-decreasing
    offsets: np.ndarray  # (B + 1,) int64
    source: str = "collision_primitives"  # or "mesh_vertices"
    attrs: dict = field(default_factory=dict)
    radius: np.ndarray | None = None  # (P,) float32 metres (swept spheres); None = all zero

    def __post_init__(self) -> None:
        if self.radius is None:
            self.radius = np.zeros(len(self.points), np.float32)
        self.radius = np.asarray(self.radius, np.float32)
        if self.radius.shape != (len(self.points),):
            raise ValueError(f"radius must be ({len(self.points)},), got {self.radius.shape}")

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.offsets)

    def to_world(self, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
        """World positions ``(T, P, 3)`` m of the sample centres for body poses ``body_pos (T, B, 3)`` m and
        ``body_quat (T, B, 4)`` wxyz (world)."""
        rot = R.quat_to_matrix(np.asarray(body_quat, np.float32))[:, self.body_index]  # (T, P, 3, 3)
        return np.einsum("tpij,pj->tpi", rot, self.points) + np.asarray(body_pos, np.float32)[:, self.body_index]


def segment_min(values: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and its flat index over contiguous segments of the last axis.

    ``values (..., P)``; segment ``b`` is ``[offsets[b], offsets[b+1])`` (every segment non-empty).  Returns
    ``(min (..., B), argmin (..., B))`` where argmin is the first index into P attaining the minimum.
    """
    starts = np.asarray(offsets[:-1], dtype=np.int64)
    if np.any(np.diff(offsets) <= 0):
        raise ValueError("segment_min: every segment needs at least one value")
    mins = np.minimum.reduceat(values, starts, axis=-1)
    p = values.shape[-1]
    seg = np.repeat(np.arange(len(starts)), np.diff(offsets))
    hit = values == mins[..., seg]
    # first hit per segment: maximise (P - index) over hits.
    score = np.where(hit, p - np.arange(p), 0)
    first = p - np.maximum.reduceat(score, starts, axis=-1)
    return mins, first


# ------------------------------------------------------------------------------------------- sampling
def _fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors (Fibonacci lattice), deterministic."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def primitive_area(p: Primitive) -> float:
    """Surface area (m^2) of a primitive (ellipsoid: Knud Thomsen's approximation; mesh: triangle sum)."""
    s = np.asarray(p.size, dtype=np.float64)
    if p.kind == "sphere":
        return 4 * np.pi * s[0] ** 2
    if p.kind == "capsule":
        return 4 * np.pi * s[0] ** 2 + 2 * np.pi * s[0] * 2 * s[1]
    if p.kind == "cylinder":
        return 2 * np.pi * s[0] ** 2 + 2 * np.pi * s[0] * 2 * s[1]
    if p.kind == "box":
        a, b, c = 2 * s
        return 2 * (a * b + b * c + a * c)
    if p.kind == "ellipsoid":
        k = 1.6075
        a, b, c = s**k
        return 4 * np.pi * ((a * b + a * c + b * c) / 3) ** (1 / k)
    if p.kind == "mesh":
        v, f = p.vertices, p.faces
        return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
    raise ValueError(f"unknown primitive kind {p.kind!r}; expected one of {PRIMITIVE_KINDS}")


def sample_primitive(p: Primitive, n: int, seed: int = 0) -> np.ndarray:
    """``n`` (about) evenly spread surface points of ``p`` in the **body** frame, ``(n, 3)`` metres.

    Spheres/ellipsoids use a Fibonacci lattice; capsules put points on the cylinder wall (rings) and the
    two hemispheres in proportion to area; boxes include the 8 corners (the lowest point of a foot box
    is a corner) plus area-weighted face samples; meshes use ``trimesh.sample.sample_surface_even``.
    """
    n = max(int(n), 1)
    s = np.asarray(p.size, dtype=np.float64)
    if p.kind == "sphere":
        local = _fibonacci_sphere(n) * s[0]
    elif p.kind == "ellipsoid":
        local = _fibonacci_sphere(n) * s[:3]
    elif p.kind in ("capsule", "cylinder"):
        r, h = s[0], s[1]
        cap_area = 4 * np.pi * r * r if p.kind == "capsule" else 2 * np.pi * r * r
        wall_area = 4 * np.pi * r * h
        n_cap = int(round(n * cap_area / (cap_area + wall_area)))
        n_cap = min(max(n_cap, 2), n)
        n_wall = n - n_cap
        parts = []
        if n_wall > 0:
            # rings x angles with roughly square cells
            n_ang = max(3, int(round(np.sqrt(n_wall * 2 * np.pi * r / max(2 * h, 1e-9)))))
            n_ang = min(n_ang, n_wall)
            n_ring = max(1, n_wall // n_ang)
            ang = 2 * np.pi * (np.arange(n_ang) + 0.5) / n_ang
            zs = -h + 2 * h * (np.arange(n_ring) + 0.5) / n_ring
            a, z = np.meshgrid(ang, zs, indexing="ij")
            a = a + (np.arange(n_ring)[None, :] % 2) * (np.pi / n_ang)  # staggered rings
            parts.append(np.stack([r * np.cos(a).ravel(), r * np.sin(a).ravel(), z.ravel()], axis=-1))
        dirs = _fibonacci_sphere(max(n_cap, 2))
        if p.kind == "capsule":
            caps = dirs * r + np.where(dirs[:, 2:3] >= 0, h, -h) * np.array([0.0, 0.0, 1.0])
        else:  # flat discs: project the lattice onto the end caps
            rad = r * np.sqrt(np.clip(1 - dirs[:, 2] ** 2, 0, 1))
            phi = np.arctan2(dirs[:, 1], dirs[:, 0])
            caps = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.where(dirs[:, 2] >= 0, h, -h)], axis=-1)
        parts.append(caps)
        local = np.concatenate(parts, axis=0)
    elif p.kind == "box":
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T * s
        rest = max(n - 8, 0)
        faces = []
        areas = np.array([s[1] * s[2], s[0] * s[2], s[0] * s[1]]) * 4  # faces normal to x, y, z
        per = np.maximum(1, np.round(rest * areas / max(2 * areas.sum(), 1e-12))).astype(int)
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            k = per[axis]
            nu = max(1, int(round(np.sqrt(k * s[u] / max(s[v], 1e-9)))))
            nv = max(1, int(np.ceil(k / nu)))
            gu = (-1 + 2 * (np.arange(nu) + 0.5) / nu) * s[u]
            gv = (-1 + 2 * (np.arange(nv) + 0.5) / nv) * s[v]
            uu, vv = np.meshgrid(gu, gv, indexing="ij")
            for sign in (-1, 1):
                pts = np.zeros((uu.size, 3))
                pts[:, axis] = sign * s[axis]
                pts[:, u], pts[:, v] = uu.ravel(), vv.ravel()
                faces.append(pts)
        local = np.concatenate([corners] + faces, axis=0)
    elif p.kind == "mesh":
        import trimesh

        mesh = trimesh.Trimesh(p.vertices, p.faces, process=False)
        local, _ = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
        if len(local) == 0:
            local = np.asarray(p.vertices[:n])
    else:
        raise ValueError(f"unknown primitive kind {p.kind!r}; expected one of {PRIMITIVE_KINDS}")
    rot = R.quat_to_matrix(np.asarray(p.quat, dtype=np.float64))
    return np.asarray(local) @ rot.T + np.asarray(p.pos, dtype=np.float64)


def sweep_primitive(p: Primitive, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Swept-sphere samples of a sphere or capsule: ``(centres (n, 3) body frame m, radii (n,) m)``;
    None for other kinds.  Capsule axis samples include both end points, spaced <= ``min(spacing, r)``."""
    s = np.asarray(p.size, dtype=np.float64)
    if p.kind == "sphere":
        local = np.zeros((1, 3))
    elif p.kind == "capsule":
        r, h = s[0], s[1]
        n = max(2, int(np.ceil(2 * h / max(min(spacing, r), 1e-6))) + 1) if h > 0 else 1
        local = np.zeros((n, 3))
        local[:, 2] = np.linspace(-h, h, n) if n > 1 else 0.0
    else:
        return None
    rot = R.quat_to_matrix(np.asarray(p.quat, dtype=np.float64))
    return local @ rot.T + np.asarray(p.pos, dtype=np.float64), np.full(len(local), s[0])


def surface_from_primitives(
    primitives: list[Primitive],
    body_names: list[str],
    spacing: float = 0.03,
    min_points: int = 8,
    max_points: int = 96,
    swept: bool = True,
) -> BodySurface:
    """Samples of every body's primitives: spheres and capsules as swept spheres (``swept``, see the module
    docstring), the other kinds at about one surface point per ``spacing**2`` m^2, clipped to
    ``[min_points, max_points]`` per body.  A body without primitives gets its origin as its one sample
    (so every body has a distance)."""
    per_body: list[list[Primitive]] = [[] for _ in body_names]
    for p in primitives:
        if not 0 <= p.body < len(body_names):
            raise ValueError(f"primitive on body index {p.body}, but only {len(body_names)} bodies")
        per_body[p.body].append(p)
    pts, rad, idx = [], [], []
    for b, prims in enumerate(per_body):
        chunks, radii = [], []
        surface_prims = []
        for p in prims:
            sw = sweep_primitive(p, spacing) if swept else None
            if sw is None:
                surface_prims.append(p)
            else:
                chunks.append(sw[0])
                radii.append(sw[1])
        if surface_prims:
            areas = np.array([primitive_area(p) for p in surface_prims])
            total = int(np.clip(np.ceil(areas.sum() / spacing**2), min_points, max_points))
            share = np.maximum(1, np.round(total * areas / max(areas.sum(), 1e-12))).astype(int)
            for p, k in zip(surface_prims, share, strict=True):
                chunks.append(sample_primitive(p, k, seed=b))
                radii.append(np.zeros(len(chunks[-1])))
        if not chunks:
            chunks, radii = [np.zeros((1, 3))], [np.zeros(1)]
        chunk = np.concatenate(chunks, axis=0)
        pts.append(chunk)
        rad.append(np.concatenate(radii))
        idx.append(np.full(len(chunk), b, dtype=np.int32))
    counts = np.array([len(c) for c in pts])
    return BodySurface(
        body_names=list(body_names),
        points=np.concatenate(pts).astype(np.float32),
        body_index=np.concatenate(idx),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        source="collision_primitives",
        attrs={"spacing": spacing, "min_points": min_points, "max_points": max_points, "swept": swept},
        radius=np.concatenate(rad).astype(np.float32),
    )


_MJ_KIND = {2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box", 7: "mesh"}


def primitives_from_mjmodel(model, body_names: list[str], collision_only: bool = True) -> list[Primitive]:
    """Collision shapes of a compiled ``mujoco.MjModel``, mapped onto ``body_names`` (by body name).

    ``collision_only`` keeps geoms with ``contype | conaffinity`` non-zero (visual geoms are skipped).
    Geom pose ``geom_pos``/``geom_quat`` (wxyz, MuJoCo's own order) is already in the body frame.
    """
    import mujoco

    index = {n: i for i, n in enumerate(body_names)}
    out: list[Primitive] = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g]))
        kind = _MJ_KIND.get(int(model.geom_type[g]))
        if name not in index or kind is None:
            continue
        if collision_only and (model.geom_contype[g] | model.geom_conaffinity[g]) == 0:
            continue
        verts = faces = None
        if kind == "mesh":
            m = int(model.geom_dataid[g])
            va, vn = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, fn = model.mesh_faceadr[m], model.mesh_facenum[m]
            verts = np.array(model.mesh_vert[va : va + vn], dtype=np.float64)
            faces = np.array(model.mesh_face[fa : fa + fn], dtype=np.int64)
        out.append(Primitive(index[name], kind, np.array(model.geom_size[g]), np.array(model.geom_pos[g]),
                             np.array(model.geom_quat[g]), verts, faces))
    return out


def surface_from_mjmodel(model, body_names: list[str], **kw) -> BodySurface:
    """:func:`surface_from_primitives` over a compiled MuJoCo model's collision geoms."""
    return surface_from_primitives(primitives_from_mjmodel(model, body_names), body_names, **kw)
