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

#: ``backend(points (N, 3) object frame m, with_vector: bool) -> (sd (N,), vec (N, 3) | None)``
DistanceBackend = Callable[..., tuple[np.ndarray, np.ndarray | None]]


class MeshBackend:
    """Exact signed distance to a triangle mesh (object frame, metres) with libigl.

    ``igl.signed_distance`` with the fast-winding-number sign: |sd| is the exact distance to the nearest
    triangle (taken from the closest point), the sign is negative where the generalised winding number
    exceeds 1/2 (inside), which stays meaningful for meshes with small holes.
    """

    kind = "mesh"

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ValueError(f"faces must be (F, 3) with F > 0, got {self.faces.shape}")

    def __call__(self, points, with_vector: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """``points (N, 3)`` object frame, metres (numpy or torch) -> ``sd (N,)``, ``vec (N, 3)`` float32."""
        import igl

        p = np.ascontiguousarray(np.asarray(points), dtype=np.float64).reshape(-1, 3)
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


class GridBackend:
    """Trilinear lookup in an object's ``interprior.geometry.sdf.SdfGrid`` (object frame) on CPU.

    Accepts strided torch views, so the kernel hands over its (3, N) point layout without a copy.
    """

    kind = "sdf_grid"

    def __init__(self, grid):
        self.grid = grid.to("cpu")  # once: torch tensors, float16 values

    def __call__(self, points, with_vector: bool = True):
        import torch

        from interprior.geometry.sdf import query_sdf

        p = points if isinstance(points, torch.Tensor) else torch.from_numpy(np.asarray(points, np.float32))
        with torch.no_grad():
            if not with_vector:
                return query_sdf(self.grid, p, return_vector=False).numpy(), None
            sd, vec = query_sdf(self.grid, p)
        return sd.numpy(), vec.numpy()


def grid_backend(grid) -> GridBackend:
    """Backend over an ``SdfGrid`` (object frame)."""
    return GridBackend(grid)


def _points_object_frame_t(surface: BodySurface, body_pos, body_quat, obj_pos, obj_quat):
    """Torch kernel of :func:`points_in_object_frame`, result in the (3, T, P) layout."""
    import torch

    r_o = torch.from_numpy(R.quat_to_matrix(np.asarray(obj_quat, np.float32)))  # (T, 3, 3)
    r_b = torch.from_numpy(R.quat_to_matrix(np.asarray(body_quat, np.float32)))  # (T, B, 3, 3)
    rel = torch.einsum("tji,tbjk->iktb", r_o, r_b)  # (R_o^T R_b)[i, k] as (3, 3, T, B)
    d = torch.from_numpy(np.asarray(body_pos, np.float32) - np.asarray(obj_pos, np.float32)[:, None])
    off = torch.einsum("tji,tbj->itb", r_o, d)  # (3, T, B)
    bi = torch.from_numpy(surface.body_index.astype(np.int64))
    pts = torch.from_numpy(surface.points.T.copy())  # (3, P)
    g = rel.index_select(3, bi)  # (3, 3, T, P)
    out = off.index_select(2, bi)  # (3, T, P)
    for k in range(3):
        out += g[:, k] * pts[k]
    return out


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
    return _points_object_frame_t(surface, body_pos, body_quat, obj_pos, obj_quat).permute(1, 2, 0).numpy()


def body_object_distances(
    surface: BodySurface,
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    backend: DistanceBackend,
    chunk_frames: int = 128,
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``(T, B)`` m and nearest vector ``(T, B, 3)`` m (world) of every body to the object.

    Inputs as in :func:`points_in_object_frame`; ``backend(points (N, 3), with_vector)`` maps object-frame
    points to (sd, vector).  Two passes per chunk of ``chunk_frames`` frames: distances only at every
    sample, a per-body segment minimum, then the nearest-surface vector only at the B minimising samples.
    """
    import torch

    body_pos = np.asarray(body_pos, np.float32)
    t_total = body_pos.shape[0]
    nb = surface.num_bodies
    if body_pos.ndim != 3 or body_pos.shape[1] != nb:
        raise ValueError(f"body_pos has shape {body_pos.shape}, the surface has {nb} bodies")
    sd_out = np.empty((t_total, nb), np.float32)
    vec_out = np.empty((t_total, nb, 3), np.float32)
    p_total = len(surface.points)
    for s in range(0, t_total, chunk_frames):
        e = min(s + chunk_frames, t_total)
        pts = _points_object_frame_t(surface, body_pos[s:e], body_quat[s:e], obj_pos[s:e], obj_quat[s:e])
        sd, _ = backend(pts.reshape(3, -1).T, with_vector=False)
        mins, arg = segment_min(np.asarray(sd).reshape(e - s, p_total), surface.offsets)
        flat = torch.from_numpy((arg + p_total * np.arange(e - s)[:, None]).reshape(-1))
        best = pts.reshape(3, -1).index_select(1, flat).T  # (T*B, 3) minimising samples
        _, vec = backend(best, with_vector=True)
        sd_out[s:e] = mins
        # object-frame vector -> world
        vec_out[s:e] = R.quat_rotate(np.asarray(obj_quat[s:e], np.float32)[:, None], np.asarray(vec).reshape(e - s, nb, 3))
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
