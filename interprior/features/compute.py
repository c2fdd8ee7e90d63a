"""Per-sequence feature pipeline: body poses + object pose + geometry -> :class:`ContactTrack`.

:func:`compute_contacts` is pure (arrays in, arrays out).  The geometry it needs is resolved once per
corpus by :func:`surface_for_embodiment` (body surface samples) and :func:`backend_for_object` (SDF grid
when one exists, the exact mesh otherwise); ``interprior.features.corpus`` drives whole files.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interprior.errors import InputError
from interprior.features.body_surface import BodySurface
from interprior.features.distances import (
    DistanceBackend,
    body_object_distances,
    object_lowest_height,
)
from interprior.features.labels import (
    ContactConfig,
    body_contact_labels,
    ground_contact_labels,
    object_held_labels,
)
from interprior.reference.schema import ContactTrack, Sequence

FEATURES_VERSION = 1


@dataclass
class ObjectGeometry:
    """What the features need of one object: a distance backend (object frame) and its convex-hull
    vertices ``(V, 3)`` m (object frame) for the object's lowest point; ``kind`` is "sdf_grid" or "mesh"."""

    backend: DistanceBackend
    hull_vertices: np.ndarray
    kind: str
    attrs: dict = field(default_factory=dict)


def compute_contacts(
    seq: Sequence,
    surface: BodySurface,
    geometry: ObjectGeometry,
    cfg: ContactConfig | None = None,
    chunk_frames: int = 128,
    vertices: tuple | None = None,
) -> ContactTrack:
    """All ``contact/*`` arrays of one sequence (see ``interprior.features.labels`` for the definitions).

    Uses ``seq.human.body_pos (T, B, 3)`` m / ``body_quat (T, B, 4)`` wxyz / ``body_lin_vel`` m/s and
    ``seq.object`` (pos m, quat wxyz, velocities), all world frame; ``surface`` must list the sequence's
    bodies in the same order.  ``vertices = (world_vertices (T, V, 3) m, vertex_ids (P,), offsets (B + 1,))``
    switches the distances to posed body-model vertices (``interprior.features.mesh_vertices``).
    """
    cfg = cfg or ContactConfig()
    h, o = seq.human, seq.object
    if h.body_pos.shape[1] != surface.num_bodies:
        raise ValueError(
            f"sequence {seq.sequence_id!r} has {h.body_pos.shape[1]} bodies, the body surface "
            f"has {surface.num_bodies} ({surface.source})"
        )
    for name, arr in (("human/body_pos", h.body_pos), ("human/body_quat", h.body_quat), ("object/pos", o.pos),
                      ("object/quat", o.quat)):
        if not np.all(np.isfinite(arr)):
            raise InputError(seq.meta.source_file or None, f"sequences/{seq.sequence_id}/{name}",
                             "non-finite values: contact features need a complete human and object track")
    if vertices is not None:
        from interprior.features.mesh_vertices import vertex_object_distances

        verts, ids, offsets = vertices
        if len(offsets) - 1 != surface.num_bodies or verts.shape[0] != seq.num_frames:
            raise ValueError(f"vertices: {len(offsets) - 1} bodies / {verts.shape[0]} frames, expected "
                             f"{surface.num_bodies} / {seq.num_frames}")
        sd, nearest, low = vertex_object_distances(verts, ids, offsets, o.pos, o.quat, geometry.backend, chunk_frames)
    else:
        sd, nearest, low = body_object_distances(surface, h.body_pos, h.body_quat, o.pos, o.quat, geometry.backend,
                                                 chunk_frames=chunk_frames, with_heights=True)
    body = body_contact_labels(sd, cfg.contact_distance, cfg.no_contact_distance)
    speed_xy = np.linalg.norm(np.asarray(h.body_lin_vel, np.float32)[..., :2], axis=-1)
    ground = ground_contact_labels(low, speed_xy, cfg.ground_height, cfg.ground_speed, cfg.ground_clear_height)
    obj_low = object_lowest_height(geometry.hull_vertices, o.pos, o.quat)
    held = object_held_labels(sd.min(axis=1), obj_low, o.lin_vel, o.ang_vel, seq.fps, cfg)
    attrs = {
        **{f"cfg_{k}": v for k, v in cfg.as_attrs().items()},
        "features_version": FEATURES_VERSION,
        "body_surface": "mesh_vertices" if vertices is not None else surface.source,
        "body_surface_points": int(len(vertices[1]) if vertices is not None else len(surface.points)),
        "distance_backend": geometry.kind,
        "signed_distance_units": "m, negative inside the object",
        "nearest_frame": "world",
        "body_labels": "1 contact (< contact_distance), 0 unknown, -1 no contact (> no_contact_distance)",
        "object_labels": "1 held or moved by the human: touched and not resting on the floor and not falling",
        "ground_labels": "1 planted (low and slow), 0 unknown, -1 off the floor (> ground_clear_height)",
    }
    return ContactTrack(body=body, object=held, signed_distance=sd.astype(np.float32),
                        nearest=nearest.astype(np.float32), ground=ground, attrs=attrs)


def hull_vertices(vertices: np.ndarray) -> np.ndarray:
    """Convex-hull vertices ``(H, 3)`` of a point set ``(V, 3)`` (trimesh/qhull); the points themselves if
    the hull is degenerate."""
    import trimesh

    v = np.asarray(vertices, np.float64)
    try:
        return np.asarray(trimesh.convex.convex_hull(v).vertices)
    except Exception:  # noqa: BLE001 - flat or tiny point sets: every point is a candidate
        return v


def mesh_geometry(vertices: np.ndarray, faces: np.ndarray) -> ObjectGeometry:
    """Exact-mesh geometry (libigl) of an object mesh in its object frame (metres)."""
    from interprior.features.distances import MeshBackend

    return ObjectGeometry(MeshBackend(vertices, faces), hull_vertices(vertices), "mesh")


def grid_geometry(grid, vertices: np.ndarray) -> ObjectGeometry:
    """SDF-grid geometry: ``grid`` an ``interprior.geometry.sdf.SdfGrid`` in the object frame, ``vertices
    (V, 3)`` m the object's mesh vertices (for its lowest point)."""
    from interprior.features.distances import grid_backend

    spacing = np.asarray(grid.spacing, np.float64).reshape(-1)
    return ObjectGeometry(grid_backend(grid), hull_vertices(vertices), "sdf_grid",
                          {"sdf_spacing": float(spacing.max())})
