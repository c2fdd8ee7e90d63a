"""Per-body signed distances and nearest-surface vectors, batched over frames x bodies.

The kernel (:func:`body_object_distances`) moves every body surface sample into the **object frame** with
one fused rigid transform per (frame, body), asks a *distance backend* for the signed distance and the
vector to the nearest object-surface point of each sample, and reduces per body with a segment minimum:

* ``signed_distance (T, B)`` metres: min over the body's samples of the object's signed distance
  (negative = the sample is inside the object, i.e. penetration);
* ``nearest (T, B, 3)`` metres, **world** frame: from the arg-min sample to its nearest object-surface
  point (``p + nearest`` is on the surface).

Backends are callables ``points (N, 3) float32, object frame, metres -> (sd (N,), vec (N, 3))``:

* :func:`grid_backend` — trilinear lookup in the object's precomputed SDF grid
  (``interprior.geometry.sdf.query_sdf``), the fast path;
* :class:`MeshBackend` — exact point-to-triangle distance with libigl (AABB tree), sign from the fast
  winding number (robust for the non-watertight scans these datasets ship); the fallback when no grid
  exists and the test oracle for the grid path.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from interprior.features.body_surface import BodySurface, segment_min
from interprior.geometry import rotations as R

DistanceBackend = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


class MeshBackend:
    """Exact signed distance to a triangle mesh (object frame, metres) with libigl.

    ``igl.signed_distance`` with the fast-winding-number sign: |sd| is the exact distance to the nearest
    triangle (taken from the closest point), the sign is negative where the generalised winding number
    exceeds 1/2 (inside), which stays meaningful for meshes with small holes.  The AABB tree is built once per backend.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ValueError(f"faces must be (F, 3) with F > 0, got {self.faces.shape}")

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import igl

        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            return np.zeros(0, np.float32), np.zeros((0, 3), np.float32)
        s, _, closest = igl.signed_distance(p, self.vertices, self.faces,
                                            sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)[:3]
        vec = closest - p
        # libigl returns (1 - 2w) * |d| for winding-number signs: on open meshes (w strictly between 0 and
        # 1) the magnitude shrinks (measured: 0.327 instead of 0.4 inside a box missing one triangle).
        # Keep only its sign; the magnitude is the exact distance to the closest point.
        sd = np.where(s < 0, -1.0, 1.0) * np.linalg.norm(vec, axis=1)
        return sd.astype(np.float32), vec.astype(np.float32)


def grid_backend(grid) -> DistanceBackend:
    """Backend over an ``interprior.geometry.sdf.SdfGrid`` (object frame) using ``query_sdf`` on CPU."""
    import torch

    from interprior.geometry.sdf import query_sdf

    grid = grid.to("cpu")  # once: torch tensors, float16 values

    def query(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            sd, vec = query_sdf(grid, torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)))
        return sd.numpy(), vec.numpy()

    return query


def points_in_object_frame(
    surface: BodySurface,
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
) -> np.ndarray:
    """Surface samples ``(T, P, 3)`` in the object frame, metres.

    ``body_pos (T, B, 3)`` m, ``body_quat (T, B, 4)`` wxyz world; ``obj_pos (T, 3)`` m, ``obj_quat (T, 4)``
    wxyz world.  One fused transform per (frame, body): ``R_o^T R_b x + R_o^T (p_b - p_o)``.
    """
    r_o = R.quat_to_matrix(np.asarray(obj_quat, np.float32))  # (T, 3, 3)
    r_b = R.quat_to_matrix(np.asarray(body_quat, np.float32))  # (T, B, 3, 3)
    rel = np.einsum("tji,tbjk->tbik", r_o, r_b)  # R_o^T R_b
    off = np.einsum("tji,tbj->tbi", r_o, np.asarray(body_pos, np.float32) - np.asarray(obj_pos, np.float32)[:, None])
    counts = surface.counts
    out = np.empty((rel.shape[0], len(surface.points), 3), np.float32)
    # loop over bodies (B ~ 30-52), vectorised over frames and samples
    for b in range(surface.num_bodies):
        s, e = surface.offsets[b], surface.offsets[b + 1]
        if counts[b]:
            out[:, s:e] = np.einsum("tij,pj->tpi", rel[:, b], surface.points[s:e]) + off[:, b, None]
    return out


def reduce_per_body(
    sd: np.ndarray, vec: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-body minimum of per-sample signed distances ``sd (T, P)`` with the vectors ``vec (T, P, 3)`` of
    the minimising samples: returns ``(sd (T, B), vec (T, B, 3), argmin (T, B) flat sample index)``."""
    mins, arg = segment_min(sd, offsets)
    v = np.take_along_axis(vec, arg[..., None], axis=1)
    return mins, v, arg


def body_object_distances(
    surface: BodySurface,
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    backend: DistanceBackend,
    chunk_frames: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``(T, B)`` m and nearest vector ``(T, B, 3)`` m (world) of every body to the object.

    Inputs as in :func:`points_in_object_frame`; ``backend`` maps object-frame points to (sd, vector).
    Frames are processed in chunks of ``chunk_frames`` to bound memory.
    """
    body_pos = np.asarray(body_pos, np.float32)
    t_total = body_pos.shape[0]
    if body_pos.shape[1] != surface.num_bodies:
        raise ValueError(f"body_pos has {body_pos.shape[1]} bodies, surface has {surface.num_bodies}")
    sd_out = np.empty((t_total, surface.num_bodies), np.float32)
    vec_out = np.empty((t_total, surface.num_bodies, 3), np.float32)
    for s in range(0, t_total, chunk_frames):
        e = min(s + chunk_frames, t_total)
        pts = points_in_object_frame(surface, body_pos[s:e], body_quat[s:e], obj_pos[s:e], obj_quat[s:e])
        sd, vec = backend(pts.reshape(-1, 3))
        sd = sd.reshape(e - s, -1)
        vec = vec.reshape(e - s, -1, 3)
        mins, v, _ = reduce_per_body(sd, vec, surface.offsets)
        sd_out[s:e] = mins
        # object-frame vector -> world
        vec_out[s:e] = R.quat_rotate(np.asarray(obj_quat[s:e], np.float32)[:, None], v)
    return sd_out, vec_out


def lowest_point_height(surface: BodySurface, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Height above the floor (world z, metres) of each body's lowest surface sample, ``(T, B)``.

    ``body_pos (T, B, 3)`` m, ``body_quat (T, B, 4)`` wxyz world.  Only the z row of each rotation is needed.
    """
    r = R.quat_to_matrix(np.asarray(body_quat, np.float32))[..., 2, :]  # (T, B, 3): world z of body axes
    z = np.einsum("tpj,pj->tp", r[:, surface.body_index], surface.points)
    z += np.asarray(body_pos, np.float32)[:, surface.body_index, 2]
    return np.minimum.reduceat(z, surface.offsets[:-1], axis=-1)


def object_lowest_height(vertices: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray) -> np.ndarray:
    """World z (metres) of the posed object's lowest vertex per frame, ``(T,)``.

    ``vertices (V, 3)`` m in the object frame (the convex-hull vertices suffice: the lowest point of a
    mesh is a hull vertex); ``obj_pos (T, 3)`` m and ``obj_quat (T, 4)`` wxyz world.
    """
    rz = R.quat_to_matrix(np.asarray(obj_quat, np.float64))[:, 2, :]  # (T, 3)
    return (rz @ np.asarray(vertices, np.float64).T).min(axis=1) + np.asarray(obj_pos, np.float64)[:, 2]
