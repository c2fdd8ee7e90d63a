"""Batched forward kinematics and analytic point Jacobians of a floating-base hinge robot, in torch.

The tree is read once from a compiled ``mujoco.MjModel`` (built from the embodiment's ``MjSpec``) so it is the
same model MuJoCo simulates; the hot path then runs over all frames at once without MuJoCo calls.

Conventions: world frame z-up, metres, radians, wxyz quaternions (converted to rotation matrices inside).
The configuration of one frame is ``x = [root_pos (3), root_rotvec (3), dof_pos (D)]`` where the root
orientation is ``R_root = R_ref @ exp(root_rotvec)`` about a per-frame reference ``R_ref`` (the source pelvis
orientation), so every decision variable is Euclidean and temporal smoothness is a plain quadratic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.geometry import rotations as R


@dataclass(frozen=True)
class KinematicTree:
    """Static tree of robot bodies (world excluded), each attached to its parent by at most one hinge.

    ``parent (B,)`` index of the parent body (-1 = world, only for the root); ``pos (B,3)`` m and
    ``rot (B,3,3)`` body frame in the parent frame; ``axis (B,3)`` hinge axis in the body frame and
    ``anchor (B,3)`` m hinge position in the body frame; ``dof (B,)`` index into ``dof_pos`` or -1;
    ``lower/upper (D,)`` rad joint ranges; ``ancestors (B, D)`` bool, dof j moves body b.
    """

    body_names: tuple[str, ...]
    dof_names: tuple[str, ...]
    parent: np.ndarray
    pos: torch.Tensor
    rot: torch.Tensor
    axis: torch.Tensor
    anchor: torch.Tensor
    dof: np.ndarray
    lower: torch.Tensor
    upper: torch.Tensor
    ancestors: torch.Tensor

    @property
    def num_dofs(self) -> int:
        return len(self.dof_names)

    @property
    def num_vars(self) -> int:
        """Decision variables per frame: root position, root rotation vector, hinge angles."""
        return 6 + self.num_dofs

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"robot has no body {name!r}; bodies: {', '.join(self.body_names)}") from None


def tree_from_model(model, dtype: torch.dtype = torch.float64) -> KinematicTree:
    """Extract a :class:`KinematicTree` from a compiled ``mujoco.MjModel`` with one free root joint followed
    by hinge joints (qpos order = dof order)."""
    import mujoco

    nb = model.nbody - 1
    names = tuple(model.body(i + 1).name for i in range(nb))
    parent = np.array([model.body_parentid[i + 1] - 1 for i in range(nb)], dtype=np.int64)
    if parent[0] != -1 or np.any(parent[1:] < 0) or np.any(parent[1:] >= np.arange(1, nb)):
        raise ValueError("expected one floating root body followed by its descendants in tree order")
    dof = np.full(nb, -1, dtype=np.int64)
    axis = np.zeros((nb, 3))
    anchor = np.zeros((nb, 3))
    dof_names: list[str] = []
    lower, upper = [], []
    for j in range(model.njnt):
        b = model.jnt_bodyid[j] - 1
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            if b != 0:
                raise ValueError("the free joint must sit on the root body")
            continue
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"joint {model.joint(j).name!r}: only hinge joints are supported")
        if dof[b] >= 0:
            raise ValueError(f"body {names[b]!r} has more than one hinge")
        dof[b] = len(dof_names)
        dof_names.append(model.joint(j).name)
        axis[b] = model.jnt_axis[j]
        anchor[b] = model.jnt_pos[j]
        lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
        lower.append(lo)
        upper.append(hi)
    nd = len(dof_names)
    anc = np.zeros((nb, nd), dtype=bool)
    for b in range(nb):
        c = b
        while c >= 0:
            if dof[c] >= 0:
                anc[b, dof[c]] = True
            c = parent[c]
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    return KinematicTree(
        body_names=names, dof_names=tuple(dof_names), parent=parent,
        pos=t(model.body_pos[1:]), rot=t(R.quat_to_matrix(model.body_quat[1:].astype(np.float64))),
        axis=t(axis), anchor=t(anchor), dof=dof, lower=t(lower), upper=t(upper), ancestors=torch.as_tensor(anc),
    )  # fmt: skip


def tree_as(tree: KinematicTree, dtype: torch.dtype) -> KinematicTree:
    """``tree`` with its floating tensors in ``dtype`` (the same object when it already is)."""
    import dataclasses

    if tree.pos.dtype == dtype:
        return tree
    return dataclasses.replace(tree, **{f: getattr(tree, f).to(dtype) for f in ("pos", "rot", "axis", "anchor",
                                                                                 "lower", "upper")})  # fmt: skip


def _hinge(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (N,3,3) about a fixed unit ``axis (3,)`` by ``angle (N,)`` rad (Rodrigues)."""
    k = axis
    K = torch.zeros(3, 3, dtype=k.dtype)
    K[0, 1], K[0, 2], K[1, 2] = -k[2], k[1], -k[0]
    K = K - K.T
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=k.dtype) + s * K + (1 - c) * (K @ K)


def so3_exp(v: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (...,3,3) of rotation vectors ``v (...,3)`` rad."""
    return R.axis_angle_to_matrix(v)


def right_jacobian(v: torch.Tensor) -> torch.Tensor:
    """SO(3) right Jacobian (...,3,3) of rotation vectors ``v``: ``exp(v + dv) ~ exp(v) exp(J_r(v) dv)``."""
    th = (v * v).sum(-1, keepdim=True).sqrt()[..., None]
    K = torch.zeros(v.shape[:-1] + (3, 3), dtype=v.dtype)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K = K - K.transpose(-1, -2)
    small = th < 1e-6
    ths = torch.where(small, torch.ones_like(th), th)
    a = torch.where(small, 0.5 - th**2 / 24, (1 - torch.cos(ths)) / ths**2)
    b = torch.where(small, 1.0 / 6 - th**2 / 120, (ths - torch.sin(ths)) / ths**3)
    return torch.eye(3, dtype=v.dtype) - a * K + b * (K @ K)


@dataclass
class FkResult:
    """World poses of all bodies for N frames: ``pos (N,B,3)`` m, ``rot (N,B,3,3)``; hinge ``axis_w (N,D,3)``
    and ``anchor_w (N,D,3)`` m in world; ``root_jr (N,3,3)`` right Jacobian of the root rotation vector."""

    pos: torch.Tensor
    rot: torch.Tensor
    axis_w: torch.Tensor
    anchor_w: torch.Tensor
    root_jr: torch.Tensor


def compiled_kernels():
    """:mod:`interprior.retarget._kin_numba`, or None when numba is unavailable or disabled
    (``INTERPRIOR_NO_NUMBA=1``)."""
    from interprior._numba import optional_module

    return optional_module("interprior.retarget._kin_numba")


def _np(a, dtype) -> np.ndarray:
    return np.ascontiguousarray(a.numpy() if isinstance(a, torch.Tensor) else a, dtype=dtype)


def forward(tree: KinematicTree, x: torch.Tensor, root_ref: torch.Tensor, compiled: bool = False) -> FkResult:
    """Forward kinematics of ``x (N, 6+D)`` (see module docstring) with reference root rotations
    ``root_ref (N,3,3)``.  Loops over the B bodies (tree depth), vectorised over the N frames; ``compiled``: the
    numba kernel (:mod:`interprior.retarget._kin_numba`, one pass per frame in ``x``'s dtype, as the torch loop;
    the torch loop when numba is unavailable)."""
    kern = compiled_kernels() if compiled and not x.requires_grad else None
    n, nb, nd = x.shape[0], len(tree.body_names), tree.num_dofs
    if kern is not None:
        # the kernel does not bounds-check: full-size root_ref, parents before children (tree_from_model's order)
        if tuple(root_ref.shape) != (n, 3, 3):
            root_ref = torch.broadcast_to(root_ref, (n, 3, 3))
        if not bool(np.all(np.asarray(tree.parent)[1:] < np.arange(1, nb))):
            raise ValueError("compiled FK needs every body's parent listed before it (tree_from_model's order)")
        dt = np.float32 if x.dtype == torch.float32 else np.float64
        out = [torch.empty(s, dtype=x.dtype) for s in ((n, nb, 3), (n, nb, 3, 3), (n, nd, 3), (n, nd, 3), (n, 3, 3))]
        kern.forward_kernel(_np(x, dt), _np(root_ref, dt), tree.parent, _np(tree.pos, dt), _np(tree.rot, dt),
                            _np(tree.axis, dt), _np(tree.anchor, dt), tree.dof, *(o.numpy() for o in out))  # fmt: skip
        return FkResult(*out)
    rotvec = x[:, 3:6]
    pos = [None] * nb
    rot = [None] * nb
    axis_w = [None] * nd
    anchor_w = [None] * nd
    for b in range(nb):
        p = tree.parent[b]
        if p < 0:
            rb = root_ref @ so3_exp(rotvec)
            pb = x[:, 0:3]
        else:
            pb = pos[p] + rot[p] @ tree.pos[b]
            rb = rot[p] @ tree.rot[b]
        d = tree.dof[b]
        if d >= 0:
            axis_w[d] = rb @ tree.axis[b]
            anchor_w[d] = pb + rb @ tree.anchor[b]
            rb = rb @ _hinge(tree.axis[b], x[:, 6 + d])
        pos[b], rot[b] = pb, rb
    del n
    return FkResult(torch.stack(pos, 1), torch.stack(rot, 1), torch.stack(axis_w, 1), torch.stack(anchor_w, 1),
                    right_jacobian(rotvec))  # fmt: skip


def points_world(fk: FkResult, body: torch.Tensor, local: torch.Tensor, compiled: bool = False) -> torch.Tensor:
    """World positions (N,K,3) m of K points given by ``body (K,)`` indices and ``local (K,3)`` m offsets.

    Many points sorted by body (the collision samples) go body by body, one batched matmul each, instead of
    gathering an (N,K,3,3) rotation array (measured 3x faster for 468 samples x 1,981 frames); ``compiled``: one
    numba pass (:func:`interprior.retarget._kin_numba.points_kernel`), the torch path without numba."""
    kern = compiled_kernels() if compiled and not fk.pos.requires_grad else None
    if kern is not None:
        dt = np.float32 if fk.pos.dtype == torch.float32 else np.float64
        out = torch.empty(fk.pos.shape[0], len(body), 3, dtype=fk.pos.dtype)
        kern.points_kernel(_np(fk.pos, dt), _np(fk.rot, dt), _np(body, np.int64), _np(local.to(fk.pos.dtype), dt),
                           out.numpy())  # fmt: skip
        return out
    if len(body) >= 64 and bool((body[1:] >= body[:-1]).all()):
        ub, cnt = torch.unique_consecutive(body, return_counts=True)
        n = fk.pos.shape[0]
        parts = [torch.baddbmm(fk.pos[:, b, :, None], fk.rot[:, b], loc.T.expand(n, 3, len(loc)))
                 for b, loc in zip(ub.tolist(), torch.split(local, cnt.tolist()), strict=True)]  # fmt: skip
        return torch.cat(parts, 2).transpose(1, 2)
    return fk.pos[:, body] + (fk.rot[:, body] @ local[:, :, None])[..., 0]


def point_jacobian(tree: KinematicTree, fk: FkResult, body: torch.Tensor, pw: torch.Tensor) -> torch.Tensor:
    """d(point)/dx (N,K,3,6+D) of K world points ``pw (N,K,3)`` rigidly attached to bodies ``body (K,)``.

    Root translation gives the identity; the root rotation vector gives ``-[p - p_root]_x R_root J_r``;
    hinge d gives ``a_d x (p - anchor_d)`` where dof d is an ancestor of the point's body, else 0.
    """
    n, k = pw.shape[:2]
    nd = tree.num_dofs
    jac = pw.new_zeros(n, k, 3, 6 + nd)
    jac[:, :, :, 0:3] = torch.eye(3, dtype=pw.dtype)
    rel = pw - fk.pos[:, :1]  # (N,K,3) from the root origin
    w = fk.rot[:, 0] @ fk.root_jr  # (N,3,3): columns = world rotation axes of the rotation vector
    jac[:, :, :, 3:6] = torch.cross(w.transpose(1, 2)[:, None], rel[:, :, None].expand(-1, -1, 3, -1), dim=-1
                                    ).transpose(-1, -2)  # fmt: skip
    mask = tree.ancestors[body].to(pw.dtype)  # (K,D)
    # a_d x (p_k - c_d) = [a_d]_x p_k - a_d x c_d: one batched matmul (N, 3D, 3) @ (N, 3, K) instead of a
    # (N, K, D, 3) cross product (measured 3x faster)
    a = fk.axis_w
    skew = torch.zeros(n, nd, 3, 3, dtype=pw.dtype)
    skew[..., 0, 1], skew[..., 0, 2], skew[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    skew = skew - skew.transpose(-1, -2)
    ap = (skew.reshape(n, 3 * nd, 3) @ pw.transpose(1, 2)).reshape(n, nd, 3, k)  # (N,D,3,K)
    ac = torch.cross(a, fk.anchor_w, dim=-1)  # (N,D,3)
    cols = (ap - ac[..., None]).permute(0, 3, 2, 1)  # (N,K,3,D)
    jac[:, :, :, 6:] = cols * mask[None, :, None, :]
    return jac


def take_frames(fk: FkResult, t: torch.Tensor) -> FkResult:
    """The rows ``t (M,)`` of every field (frames gathered, e.g. for sparse active-set Jacobians)."""
    return FkResult(fk.pos[t], fk.rot[t], fk.axis_w[t], fk.anchor_w[t], fk.root_jr[t])


def point_jacobian_rows(tree: KinematicTree, fk_rows: FkResult, body: torch.Tensor, pw: torch.Tensor) -> torch.Tensor:
    """Sparse form of :func:`point_jacobian`: one point per row, ``body (M,)``, ``pw (M,3)`` with ``fk_rows`` from
    :func:`take_frames`; returns ``(M, 3, 6+D)``."""
    m, nd = pw.shape[0], tree.num_dofs
    jac = pw.new_zeros(m, 3, 6 + nd)
    jac[:, :, 0:3] = torch.eye(3, dtype=pw.dtype)
    rel = pw - fk_rows.pos[:, 0]
    w = fk_rows.rot[:, 0] @ fk_rows.root_jr
    jac[:, :, 3:6] = torch.cross(w.transpose(1, 2), rel[:, None].expand(-1, 3, -1), dim=-1).transpose(-1, -2)
    mask = tree.ancestors[body].to(pw.dtype)  # (M,D)
    cols = torch.cross(fk_rows.axis_w, pw[:, None] - fk_rows.anchor_w, dim=-1) * mask[..., None]
    jac[:, :, 6:] = cols.transpose(-1, -2)
    return jac


def normal_jacobian_rows(tree: KinematicTree, fk: FkResult, t: torch.Tensor, body: torch.Tensor, pw: torch.Tensor,
                         nrm: torch.Tensor, ac: torch.Tensor | None = None) -> torch.Tensor:
    """``nrm . d(point)/dx`` (M, 6+D): the Jacobian of one scalar per row (a point's motion along a world
    direction) without forming the (M, 3, 6+D) point Jacobian.  Row m: frame ``t[m]`` of ``fk`` (the full FK, not
    gathered), point ``pw (M,3)`` m on body ``body (M,)``, direction ``nrm (M,3)``.  ``ac (N,D,3)`` optional
    :func:`axis_cross_anchor` of ``fk`` (reused across calls).

    Root translation: ``nrm``; root rotation vector: ``W' ((p - p_root) x nrm)`` with ``W = R_root J_r``;
    hinge d: ``a_d . (p x nrm) - nrm . (a_d x c_d)`` (= ``nrm . a_d x (p - c_d)``) where d moves the body.
    """
    m, nd = pw.shape[0], tree.num_dofs
    out = pw.new_empty(m, 6 + nd)
    out[:, 0:3] = nrm
    w = fk.rot[t, 0] @ fk.root_jr[t]  # (M,3,3)
    rel = pw - fk.pos[t, 0]
    out[:, 3:6] = (w * torch.cross(rel, nrm, dim=-1)[:, :, None]).sum(1)
    if ac is None:
        ac = axis_cross_anchor(fk)
    pn = torch.cross(pw, nrm, dim=-1)
    dof = torch.einsum("mdk,mk->md", fk.axis_w[t], pn) - torch.einsum("mdk,mk->md", ac[t], nrm)
    out[:, 6:] = dof * tree.ancestors[body].to(pw.dtype)
    return out


def axis_cross_anchor(fk: FkResult) -> torch.Tensor:
    """``a_d x c_d`` (N, D, 3) of the world hinge axes and anchors (for :func:`normal_jacobian_rows`)."""
    return torch.cross(fk.axis_w, fk.anchor_w, dim=-1)
