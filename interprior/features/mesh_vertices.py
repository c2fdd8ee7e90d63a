"""Body surface from SMPL-family mesh vertices (when the licensed model files exist).

The geometry InterMimic's upstream labels are computed on: each vertex belongs to the body of the joint
with its largest skinning weight (joints the embodiment lacks, e.g. SMPL-X jaw/eyes, go to their nearest
ancestor that it has: the head).  Vertices are posed per frame by the body model (``BodyModel.vertices``),
so this path takes world vertices ``(T, V, 3)`` rather than rigid body-frame samples.
"""

from __future__ import annotations

import numpy as np

from interprior.features.body_surface import segment_min
from interprior.geometry import rotations as R


def joint_to_body(model_type: str, body_names: list[str]) -> np.ndarray:
    """For each joint of ``model_type`` (smpl, smplh, smplx), the index in ``body_names`` (the InterMimic 52)
    of its body, or of its nearest ancestor's; ``(J,)`` int64."""
    from interprior.body_models import skeleton as sk

    if list(body_names) != list(sk.INTERMIMIC_BODY_NAMES):
        raise ValueError("the vertex path maps SMPL-family joints onto the InterMimic 52-body order only")
    table = {"smplx": sk.SMPLX_TO_INTERMIMIC, "smplh": sk.SMPLH_TO_INTERMIMIC,
             "smpl": sk.SMPLH_TO_INTERMIMIC}[model_type]  # fmt: skip
    parents = sk.PARENTS[model_type]
    direct = np.full(len(parents), -1, np.int64)
    for body, joint in enumerate(table):
        if joint < len(parents):
            direct[joint] = body
    out = direct.copy()
    for j in range(len(parents)):
        a = j
        while out[j] < 0 and a >= 0:
            out[j] = direct[a]
            a = parents[a]
    return out


def vertex_segmentation(weights: np.ndarray, joint_body: np.ndarray, num_bodies: int, max_per_body: int = 128,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Vertex ids ``(P,)`` grouped by body and their ``offsets (B + 1,)``: vertex v goes to
    ``joint_body[argmax_j weights[v, j]]``; bodies with more than ``max_per_body`` vertices keep a seeded
    random subset (uniform over the body's vertices, i.e. about uniform over its skin).  A body with no
    vertex (e.g. SMPL's fingers) raises ValueError."""
    body = np.asarray(joint_body)[np.argmax(np.asarray(weights), axis=1)]
    rng = np.random.default_rng(seed)
    ids, counts = [], []
    for b in range(num_bodies):
        own = np.flatnonzero(body == b)
        if len(own) == 0:
            raise ValueError(f"no mesh vertex belongs to body {b}")
        if len(own) > max_per_body:
            own = np.sort(rng.choice(own, max_per_body, replace=False))
        ids.append(own)
        counts.append(len(own))
    return np.concatenate(ids), np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def vertex_object_distances(
    vertices: np.ndarray,
    vertex_ids: np.ndarray,
    offsets: np.ndarray,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    backend,
    chunk_frames: int = 128,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-body signed distance ``(T, B)`` m, nearest vector ``(T, B, 3)`` m (world) and lowest-vertex
    height ``(T, B)`` m from posed world vertices ``(T, V, 3)`` m (only ``vertex_ids`` are used), object
    pose ``obj_pos (T, 3)`` m / ``obj_quat (T, 4)`` wxyz; ``backend`` as in ``distances``."""
    t_total = vertices.shape[0]
    nb = len(offsets) - 1
    sd_out = np.empty((t_total, nb), np.float32)
    vec_out = np.empty((t_total, nb, 3), np.float32)
    low_out = np.empty((t_total, nb), np.float32)
    for s in range(0, t_total, chunk_frames):
        e = min(s + chunk_frames, t_total)
        w = np.asarray(vertices[s:e], np.float32)[:, vertex_ids]  # (t, P, 3) world
        low_out[s:e] = np.minimum.reduceat(w[..., 2], offsets[:-1], axis=-1)
        q = np.asarray(obj_quat[s:e], np.float32)[:, None]
        local = R.quat_rotate_inverse(q, w - np.asarray(obj_pos[s:e], np.float32)[:, None])
        sd, _ = backend(np.ascontiguousarray(local.reshape(-1, 3)), with_vector=False)
        mins, arg = segment_min(np.asarray(sd).reshape(e - s, -1), offsets)
        best = np.take_along_axis(local, arg[..., None], axis=1).reshape(-1, 3)
        _, vec = backend(np.ascontiguousarray(best), with_vector=True)
        sd_out[s:e] = mins
        vec_out[s:e] = R.quat_rotate(q, np.asarray(vec, np.float32).reshape(e - s, nb, 3))
    return sd_out, vec_out, low_out
