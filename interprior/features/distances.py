"""Per-body signed distances and nearest-surface vectors, batched over frames x bodies.

The kernel (:func:`body_object_distances`) moves every body sample into the **object frame** with one fused
rigid transform per (frame, body), asks a *distance backend* for the signed distance of every sample, takes
``sdf - radius`` (swept-sphere samples, see ``body_surface``) and reduces per body with a segment minimum;
only the B minimising samples are queried again for their nearest-surface vector:

* ``signed_distance (T, B)`` metres: min over the body's samples (negative = penetration depth);
* ``nearest (T, B, 3)`` metres, **world** frame: from the body's closest (when penetrating, deepest) point to
  the nearest object-surface point; its length is ``|signed_distance|``.

Backends are callables ``backend(points (N, 3) float32 object frame m, with_vector) -> (sd (N,), vec (N, 3)
or None)``:

* :class:`GridBackend` — trilinear lookup in the object's precomputed SDF grid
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
    """Torch kernel of :func:`points_in_object_frame`, result in the (3, T, P) layout.

    One small batched matmul per body, ``(T, 3, 3) @ (3, K_b)`` (measured 2x faster than gathering the
    per-sample rotations, and than one padded matmul over all bodies).
    """
    import torch

    r_o = torch.from_numpy(R.quat_to_matrix(np.asarray(obj_quat, np.float32)))  # (T, 3, 3)
    r_b = torch.from_numpy(R.quat_to_matrix(np.asarray(body_quat, np.float32)))  # (T, B, 3, 3)
    r_oi = r_o.transpose(-1, -2).unsqueeze(1)  # (T, 1, 3, 3) = R_o^T
    rel = r_oi @ r_b  # (T, B, 3, 3)
    d = torch.from_numpy(np.asarray(body_pos, np.float32) - np.asarray(obj_pos, np.float32)[:, None])
    off = (r_oi @ d.unsqueeze(-1)).squeeze(-1)  # (T, B, 3)
    pts = torch.from_numpy(np.ascontiguousarray(surface.points.T))  # (3, P)
    out = torch.empty((3, rel.shape[0], pts.shape[1]), dtype=torch.float32)
    offsets = surface.offsets
    for b in range(surface.num_bodies):
        s, e = int(offsets[b]), int(offsets[b + 1])
        out[:, :, s:e] = (torch.matmul(rel[:, b], pts[:, s:e]) + off[:, b, :, None]).permute(1, 0, 2)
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
    with_heights: bool = False,
):
    """Signed distance ``(T, B)`` m and nearest vector ``(T, B, 3)`` m (world) of every body to the object
    (plus, with ``with_heights``, each body's lowest-point height ``(T, B)`` m, as
    :func:`lowest_point_height`, from the same transformed samples).

    Inputs as in :func:`points_in_object_frame`; ``backend(points (N, 3), with_vector)`` maps object-frame
    points to (sd, vector).  Two passes per chunk of ``chunk_frames`` frames: distances only at every
    sample (minus the sample's swept radius), a per-body segment minimum, then the nearest-surface vector
    only at the B minimising samples (from the body's closest, or when penetrating deepest, point).
    """
    import torch

    body_pos = np.asarray(body_pos, np.float32)
    t_total = body_pos.shape[0]
    nb = surface.num_bodies
    if body_pos.ndim != 3 or body_pos.shape[1] != nb:
        raise ValueError(f"body_pos has shape {body_pos.shape}, the surface has {nb} bodies")
    sd_out = np.empty((t_total, nb), np.float32)
    vec_out = np.empty((t_total, nb, 3), np.float32)
    low_out = np.empty((t_total, nb), np.float32) if with_heights else None
    p_total = len(surface.points)
    swept = bool(np.any(surface.radius > 0))
    for s in range(0, t_total, chunk_frames):
        e = min(s + chunk_frames, t_total)
        pts = _points_object_frame_t(surface, body_pos[s:e], body_quat[s:e], obj_pos[s:e], obj_quat[s:e])
        if with_heights:  # world z = (R_o p_obj)_z + p_o,z: one row of R_o
            rz = torch.from_numpy(R.quat_to_matrix(np.asarray(obj_quat[s:e], np.float32))[:, 2, :])  # (T, 3)
            z = (rz.T[:, :, None] * pts).sum(0).numpy() + np.asarray(obj_pos[s:e, 2:3], np.float32) - surface.radius
            low_out[s:e] = np.minimum.reduceat(z, surface.offsets[:-1], axis=-1)
        sd, _ = backend(pts.reshape(3, -1).T, with_vector=False)
        sd = np.asarray(sd).reshape(e - s, p_total)
        if swept:
            sd = sd - surface.radius
        mins, arg = segment_min(sd, surface.offsets)
        flat = torch.from_numpy((arg + p_total * np.arange(e - s)[:, None]).reshape(-1))
        best = pts.reshape(3, -1).index_select(1, flat).T  # (T*B, 3) minimising sample centres
        sd_c, vec = backend(best, with_vector=True)
        vec = np.asarray(vec).reshape(e - s, nb, 3)
        if swept:
            # centre -> its nearest surface point is vec (|vec| = |sd_c|); the swept sphere's closest (or
            # deepest) point is radius further along it: scale by sd_body / sd_centre.
            sd_c = np.asarray(sd_c).reshape(e - s, nb)
            safe = np.abs(sd_c) > 1e-7
            vec = vec * np.where(safe, mins / np.where(safe, sd_c, 1.0), 0.0)[..., None]
        sd_out[s:e] = mins
        # object-frame vector -> world
        vec_out[s:e] = R.quat_rotate(np.asarray(obj_quat[s:e], np.float32)[:, None], vec.astype(np.float32))
    return (sd_out, vec_out, low_out) if with_heights else (sd_out, vec_out)


def lowest_point_height(surface: BodySurface, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Height above the floor (world z, metres) of each body's lowest point, ``(T, B)`` (a swept sample's
    lowest point is its centre minus its radius).

    ``body_pos (T, B, 3)`` m, ``body_quat (T, B, 4)`` wxyz world.  Only the z row of each rotation is needed.
    """
    r = R.quat_to_matrix(np.asarray(body_quat, np.float32))[..., 2, :]  # (T, B, 3): world z of body axes
    z = np.einsum("tpj,pj->tp", r[:, surface.body_index], surface.points)
    z += np.asarray(body_pos, np.float32)[:, surface.body_index, 2] - surface.radius
    return np.minimum.reduceat(z, surface.offsets[:-1], axis=-1)


def object_lowest_height(vertices: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray) -> np.ndarray:
    """World z (metres) of the posed object's lowest vertex per frame, ``(T,)``.

    ``vertices (V, 3)`` m in the object frame (the convex-hull vertices suffice: the lowest point of a
    mesh is a hull vertex); ``obj_pos (T, 3)`` m and ``obj_quat (T, 4)`` wxyz world.
    """
    rz = R.quat_to_matrix(np.asarray(obj_quat, np.float64))[:, 2, :]  # (T, 3)
    return (rz @ np.asarray(vertices, np.float64).T).min(axis=1) + np.asarray(obj_pos, np.float64)[:, 2]
