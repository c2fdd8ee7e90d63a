"""Geometry of the synthetic body models: a capsule-per-bone human around the β = 0 mean-shape skeleton.

Everything is in the SMPL canonical frame (y-up, z-forward, +x left), metres. The surface is one capsule per bone
(plus a tip capsule past every leaf joint: head top, toes, finger tips), with exactly the official vertex count.
Capsules are joined into one closed, consistently oriented, genus-0 surface by "bridges" (two facing triangles
replaced by a triangular tube: +4 faces, one component less), so F = 2V − 4 — exactly SMPL's 6890 / 13776.
SMPL-X keeps its two eyeballs separate and opens 30 faces of eye sockets, giving exactly 10475 / 20908.

Each joint's regressor row averages one regular vertex ring centred exactly on the joint, so
``J_regressor @ v_template`` reproduces the mean-shape skeleton to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from interprior.body_models import skeleton as sk

# capsule radius (m) of the bone that ENDS at the named joint (substring match, first hit wins)
_RADII = (("eye", 0.012), ("jaw", 0.03), ("thumb", 0.010), ("index", 0.009), ("middle", 0.009), ("ring", 0.0085),
          ("pinky", 0.008), ("hip", 0.085), ("knee", 0.075), ("ankle", 0.05), ("foot", 0.045), ("spine1", 0.12),
          ("spine2", 0.125), ("spine3", 0.125), ("neck", 0.055), ("collar", 0.05), ("head", 0.055),
          ("shoulder", 0.05), ("elbow", 0.045), ("wrist", 0.035), ("hand", 0.03))  # fmt: skip
# tip capsule past a leaf joint: (length m, radius m)
_TIPS = (("head", 0.13, 0.09), ("foot", 0.05, 0.035), ("hand", 0.07, 0.025), ("3", 0.02, 0.0075),
         ("jaw", 0.05, 0.025))  # fmt: skip


def _radius(name: str) -> float:
    for key, r in _RADII:
        if key in name:
            return r
    return 0.03


def _tip(name: str) -> tuple[float, float] | None:
    if "eye" in name:
        return None
    for key, length, r in _TIPS:
        if name.endswith(key) or key in name:
            return length, r
    return None


@dataclass
class Capsule:
    a: np.ndarray  # start point (m)
    b: np.ndarray  # end point (m)
    r: float
    joint: int  # the joint whose rotation moves this bone (parent of the bone)
    child: int  # the joint at b (-1 for a tip capsule)
    blend_from: int  # joint blended in near a (the grand-parent rotation), -1 for none


def _frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(d, h)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _zip(r0: np.ndarray, r1: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate the band between two loops (vertex ids, same winding): len(r0) + len(r1) triangles."""
    m, n = len(r0), len(r1)
    i = j = 0
    out = []
    while i < m or j < n:
        if j >= n or (i < m and (i + 1) / m <= (j + 1) / n):
            out.append((r0[i % m], r0[(i + 1) % m], r1[j % n]))
            i += 1
        else:
            out.append((r0[i % m], r1[(j + 1) % n], r1[j % n]))
            j += 1
    return out


def _capsule_mesh(c: Capsule, ring_sizes: list[int], n_cyl: int, n_cap: int, start: int):
    """Vertices, faces (global ids), axial parameter t per vertex and the two joint rings of one capsule."""
    d = c.b - c.a
    L = float(np.linalg.norm(d))
    d = d / L if L > 1e-9 else np.array([0.0, 1.0, 0.0])
    u, w = _frame(d)
    # axial stations: cap at a (n_cap rings), cylinder (n_cyl rings incl. both joint rings), cap at b
    stations = []  # (centre, radius, t)
    for k in range(n_cap, 0, -1):
        phi = 0.5 * np.pi * k / (n_cap + 1)
        stations.append((c.a - d * c.r * np.sin(phi), c.r * np.cos(phi), -c.r * np.sin(phi) / max(L, 1e-9)))
    for k in range(n_cyl):
        t = k / (n_cyl - 1)
        stations.append((c.a + d * L * t, c.r, t))
    for k in range(1, n_cap + 1):
        phi = 0.5 * np.pi * k / (n_cap + 1)
        stations.append((c.b + d * c.r * np.sin(phi), c.r * np.cos(phi), 1 + c.r * np.sin(phi) / max(L, 1e-9)))
    verts, ts, rings = [c.a - d * c.r], [-c.r / max(L, 1e-9)], []
    nid = start + 1
    for (ctr, rad, t), n in zip(stations, ring_sizes, strict=True):
        ang = 2 * np.pi * np.arange(n) / n
        verts += list(ctr + rad * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w))
        ts += [t] * n
        rings.append(np.arange(nid, nid + n))
        nid += n
    verts.append(c.b + d * c.r)
    ts.append(1 + c.r / max(L, 1e-9))
    tip = nid
    faces = [(start, rings[0][(i + 1) % len(rings[0])], rings[0][i]) for i in range(len(rings[0]))]
    for r0, r1 in zip(rings[:-1], rings[1:], strict=True):
        faces += _zip(r0, r1)
    faces += [(tip, rings[-1][i], rings[-1][(i + 1) % len(rings[-1])]) for i in range(len(rings[-1]))]
    return np.array(verts), faces, np.array(ts), (rings[n_cap], rings[n_cap + n_cyl - 1])


def _capsules(model_type: str) -> list[Capsule]:
    names, par = sk.JOINT_NAMES[model_type], sk.PARENTS[model_type]
    J = sk.MEAN_SHAPE_REST_JOINTS[model_type]
    caps = []
    for j in range(1, len(names)):
        p = par[j]
        caps.append(Capsule(J[p], J[j], _radius(names[j]), p, j, int(par[p])))
    has_child = set(int(p) for p in par[1:])
    for j in range(1, len(names)):
        tip = _tip(names[j])
        if j in has_child or tip is None:
            continue
        length, r = tip
        d = J[j] - J[par[j]]
        if "head" in names[j]:
            d = np.array([0.0, 1.0, 0.25])
        d = d / np.linalg.norm(d)
        caps.append(Capsule(J[j], J[j] + d * max(length, 1e-3), r, j, -1, int(par[j])))
    return caps


def build_mesh(model_type: str, num_vertices: int, num_faces: int, seed: int = 0):
    """The synthetic template: v (V,3) m, f (F,3) int64, weights (V,J), J_regressor (J,V), axis point (V,3) m.

    The axis point is each vertex's foot on its capsule's axis (``v - axis_point`` is the outward radial).

    Exactly ``num_vertices`` / ``num_faces``; raises ValueError when the face budget cannot be met.
    """
    names = sk.JOINT_NAMES[model_type]
    nj = len(names)
    caps = _capsules(model_type)
    area = np.array([2 * np.pi * c.r * np.linalg.norm(c.b - c.a) + 4 * np.pi * c.r**2 for c in caps])
    spacing = np.sqrt(area.sum() / num_vertices)

    def plan(spacing):
        out = []
        for c in caps:
            n_seg = max(6, int(round(2 * np.pi * c.r / spacing)))
            n_cyl = max(2, int(round(np.linalg.norm(c.b - c.a) / spacing)) + 1)
            n_cap = max(1, int(round(0.5 * np.pi * c.r / spacing)))
            out.append([n_seg, n_cyl, n_cap])
        return out

    count = lambda: sum(p[0] * (p[1] + 2 * p[2]) + 2 for p in plans)  # noqa: E731
    for _ in range(30):  # fit the spacing so the planned count is just below the budget
        plans = plan(spacing)
        ratio = count() / num_vertices
        if 0.97 < ratio <= 1.0:
            break
        spacing *= np.sqrt(ratio) * (1.0 if ratio <= 1.0 else 1.01)
    delta = num_vertices - count()
    torso = [k for k, c in enumerate(caps) if names[c.child] == "spine2"][0]
    if plans[torso][1] < 4:
        plans[torso][1] = 4
        delta = num_vertices - count()
    verts, faces, ts, bone_of, joint_rings = [], [], [], [], {}
    start = 0
    for k, (c, (n_seg, n_cyl, n_cap)) in enumerate(zip(caps, plans, strict=True)):
        sizes = [n_seg] * (n_cyl + 2 * n_cap)
        if k == torso:  # absorb the vertex-count remainder in the middle cylinder rings (not joint rings)
            mids = list(range(n_cap + 1, n_cap + n_cyl - 1))
            for i in range(abs(delta)):
                sizes[mids[i % len(mids)]] += int(np.sign(delta))
            if min(sizes) < 3:
                raise ValueError("vertex budget too small for the synthetic mesh")
        v, f, t, (ring_a, ring_b) = _capsule_mesh(c, sizes, n_cyl, n_cap, start)
        verts.append(v), faces.extend(f), ts.append(t), bone_of.append(np.full(len(v), k))
        if c.child >= 0:
            joint_rings.setdefault(c.child, ring_b)
            joint_rings.setdefault(c.joint, ring_a)
        start += len(v)
    v = np.concatenate(verts)
    assert len(v) == num_vertices, (len(v), num_vertices)
    faces = np.array(faces, dtype=np.int64)
    faces = _bridge(caps, v, faces, np.concatenate(bone_of), names, num_faces)
    # regressor: each joint = mean of a regular ring centred on it
    Jr = np.zeros((nj, len(v)))
    for j in range(nj):
        ring = joint_rings[j]
        Jr[j, ring] = 1.0 / len(ring)
    bone = np.concatenate(bone_of)
    t = np.concatenate(ts)
    w = _weights(caps, t, bone, nj)
    a = np.array([c.a for c in caps])[bone]
    b = np.array([c.b for c in caps])[bone]
    axis_point = a + np.clip(t, 0, 1)[:, None] * (b - a)  # nearest point on the own bone's axis
    return v, faces, w, Jr, axis_point


def _bridge(caps, v, faces, bone_of, names, num_faces):
    """Join every capsule to the capsule of its parent bone by a triangular tube; open eye sockets if needed."""
    fb = bone_of[faces[:, 0]]
    centroid = v[faces].mean(axis=1)
    used = np.zeros(len(faces), dtype=bool)
    remove, add = [], []
    child_cap = {c.child: k for k, c in enumerate(caps) if c.child >= 0}
    for k, c in enumerate(caps):
        if "eye" in names[c.child if c.child >= 0 else c.joint]:
            continue  # eyeballs stay separate components (as in SMPL-X)
        if c.child < 0:
            target = child_cap.get(c.joint)
        else:
            target = child_cap.get(c.joint) if c.joint in child_cap else None
            if target is None and c.joint == 0 and names[c.child] != "spine1":
                target = child_cap[3]  # hips attach to the spine1 bone at the pelvis
        if target is None or target == k:
            continue
        mine = np.nonzero((fb == k) & ~used)[0]
        near = c.a
        fa = mine[np.argmin(np.linalg.norm(centroid[mine] - near, axis=1))]
        theirs = np.nonzero((fb == target) & ~used)[0]
        fbid = theirs[np.argmin(np.linalg.norm(centroid[theirs] - centroid[fa], axis=1))]
        used[[fa, fbid]] = True
        remove += [fa, fbid]
        a, b = faces[fa], faces[fbid]
        sig = (b[0], b[2], b[1])
        for i in range(3):
            i1 = (i + 1) % 3
            add += [(a[i], a[i1], sig[i1]), (a[i], sig[i1], sig[i])]
    keep = np.ones(len(faces), dtype=bool)
    keep[remove] = False
    faces = np.concatenate([faces[keep], np.array(add, dtype=np.int64).reshape(-1, 3)])
    excess = len(faces) - num_faces
    if excess < 0:
        raise ValueError(f"cannot reach {num_faces} faces (have {len(faces)})")
    if excess:  # open eye sockets on the front of the head capsule
        head = [k for k, c in enumerate(caps) if c.child >= 0 and names[c.child] == "head"][0]
        fb = bone_of[faces[:, 0]]
        same = np.all(bone_of[faces] == head, axis=1) & (fb == head)
        cand = np.nonzero(same)[0]
        fwd = v[faces[cand]].mean(axis=1)[:, 2]
        faces = np.delete(faces, cand[np.argsort(-fwd)[:excess]], axis=0)
    return faces


def _weights(caps, t, bone_of, nj):
    """Skinning weights: the bone's own joint, blended with the grand-parent joint near the bone start and with
    the child joint near its end (rows sum to 1)."""
    w = np.zeros((len(t), nj))
    rows = np.arange(len(t))
    own = np.array([c.joint for c in caps])[bone_of]
    gp = np.array([c.blend_from for c in caps])[bone_of]
    ch = np.array([c.child for c in caps])[bone_of]
    tc = np.clip(t, 0.0, 1.0)
    a_gp = np.where(gp >= 0, 0.5 * np.clip(1 - tc / 0.2, 0, 1), 0.0)
    a_ch = np.where(ch >= 0, 0.5 * np.clip((tc - 0.8) / 0.2, 0, 1), 0.0)
    np.add.at(w, (rows, own), 1 - a_gp - a_ch)
    np.add.at(w, (rows[gp >= 0], gp[gp >= 0]), a_gp[gp >= 0])
    np.add.at(w, (rows[ch >= 0], ch[ch >= 0]), a_ch[ch >= 0])
    return w
