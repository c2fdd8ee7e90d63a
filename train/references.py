"""From a reference corpus to the pieces of a training run: sequences, scene, motion library, action map.

One scene holds one rigid object (``interprior.sim.scene``), so a run trains on the sequences that share the object
of the first selected sequence; the others are reported and skipped (a multi-object run needs one env group per
object, not built yet).  The object becomes an exact box (:class:`interprior.sim.scene.BoxObject`) when its mesh
is an axis-aligned box centred at the object origin, otherwise a :class:`interprior.sim.mesh_object.MeshObject`.

Joint coordinates: the SMPL-X humanoid derives its 153 hinge angles from the reference body rotations
(``dof_format="body_quat"``); the G1 reads ``human.dof_pos`` (29 hinge angles, rad, ``"hinge"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.errors import InputError


@dataclass
class RunReferences:
    sequences: list  # interprior.reference.schema.Sequence
    mesh: object  # interprior.reference.schema.ObjectMesh | None
    embodiment: str  # the registered embodiment the scene is built from
    dof_format: str
    skipped: list[str]


def _box_half_extents(mesh) -> np.ndarray | None:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) != 8:
        return None
    lo, hi = v.min(0), v.max(0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if np.abs(lo + hi).max() > 1e-4 or np.abs(np.sort(v, axis=0) - np.sort(corners, axis=0)).max() > 1e-5:
        return None
    return (hi - lo) / 2


def scene_object(mesh):
    """The simulated stand-in for a reference :class:`ObjectMesh` (see module doc)."""
    from interprior.sim.mesh_object import MeshObject
    from interprior.sim.scene import BoxObject

    h = _box_half_extents(mesh)
    if h is not None:
        return BoxObject(tuple(float(x) for x in h), name=mesh.object_id)
    return MeshObject.from_reference(mesh)


def resolve_embodiment(name: str, num_bodies: int) -> str:
    """``g1`` means the 39-body G1 of the paper when the references have 39 bodies (else the 30-body one)."""
    if name == "g1" and num_bodies == 39:
        return "g1_39"
    return name


def load_run_references(corpus: str, embodiment: str, sequence_ids: list[str] | None = None) -> RunReferences:
    """Read the run's sequences and object mesh from reference file ``corpus``."""
    from interprior.reference.io import open_reference

    if embodiment not in ("smplx_humanoid", "g1", "g1_39"):
        raise InputError(corpus, "embodiment", f"expected smplx_humanoid | g1, got {embodiment!r}")
    with open_reference(corpus) as ref:
        ids = list(sequence_ids) if sequence_ids else list(ref.sequence_ids)
        missing = [s for s in ids if s not in ref]
        if missing:
            raise InputError(corpus, "sequences", f"not in the file: {missing[:5]}")
        if not ids:
            raise InputError(corpus, "sequences", "the file holds no sequence")
        first = ref.meta(ids[0])
        keep = [s for s in ids if ref.meta(s).object_id == first.object_id]
        skipped = [s for s in ids if s not in keep]
        seqs = [ref.read_sequence(s) for s in keep]
        mesh = ref.object(first.object_id) if first.object_id else None
    nb = seqs[0].human.body_pos.shape[1]
    emb = resolve_embodiment(embodiment, nb)
    for s in seqs:
        if s.meta.embodiment and resolve_embodiment(s.meta.embodiment, nb) != emb and not (
                s.meta.embodiment.startswith("g1") and emb.startswith("g1")):
            raise InputError(corpus, f"sequences/{s.sequence_id}/embodiment",
                             f"sequence is for {s.meta.embodiment!r}, the run trains {embodiment!r}")
    if mesh is None:
        raise InputError(corpus, f"sequences/{keep[0]}/object_id", "the expert needs an object mesh in the file")
    if emb.startswith("g1"):
        if any(s.human.dof_pos is None for s in seqs):
            raise InputError(corpus, "human/dof_pos", "G1 references need joint angles (retarget them first)")
        fmt = "hinge"
    else:
        fmt = "body_quat"
    return RunReferences(seqs, mesh, emb, fmt, skipped)


SKELETONS = ("reference", "mean_shape")


def run_skeleton(refs: RunReferences, source: str = "corpus", spread_warn: float = 0.02):
    """The SMPL-X humanoid's rest skeleton fitted to the run's references (``skeleton="reference"``).

    Each sequence's body offsets are read back from its body poses
    (:func:`interprior.embodiments.smplx_humanoid.skeleton_from_body_poses`); the run uses the per-joint median
    over sequences, and warns when subjects differ by more than ``spread_warn`` m (one MuJoCo model serves every
    env, so a many-subject run tracks the median subject).  The foot boxes are thickened so the feet stand on the
    references' floor (:func:`interprior.embodiments.smplx_humanoid.fit_soles_to_floor`).  Without the fit, the
    mean-shape humanoid is 6 cm shorter than e.g. the InterMimic OMOMO subject and the untrained policy starts 4 cm
    off its reference on average."""
    import warnings

    from interprior.embodiments import smplx_humanoid as H

    fits = []
    for s in refs.sequences:
        try:
            fits.append(H.skeleton_from_body_poses(s.human.body_pos, s.human.body_quat, f"{source}:{s.sequence_id}"))
        except ValueError as exc:
            raise InputError(source, f"sequences/{s.sequence_id}/human/body_quat",
                             f"{exc}; train with skeleton='mean_shape' instead") from exc
    joints = np.stack([f.joints for f in fits])
    med = np.median(joints, axis=0)
    spread = float(np.linalg.norm(joints - med, axis=-1).max())
    if spread > spread_warn:
        warnings.warn(f"{source}: the run's {len(fits)} sequences come from different body shapes (joints differ "
                      f"by up to {spread * 100:.1f} cm); the simulated humanoid uses the median skeleton", stacklevel=2)
    sk = H.HumanoidSkeleton(joints=med, kind="reference")
    pos = np.concatenate([s.human.body_pos for s in refs.sequences])
    quat = np.concatenate([s.human.body_quat for s in refs.sequences])
    sk, _ = H.fit_soles_to_floor(sk, pos, quat)
    return sk


def build_run_scene(refs: RunReferences, skeleton: str = "reference", shapes=None):
    """Scene + motion library of a run.  ``skeleton`` (SMPL-X humanoid only): ``"reference"`` fits the humanoid's
    rest skeleton to the references (:func:`run_skeleton`), ``"mean_shape"`` uses the built-in β = 0 one.
    ``shapes``: :class:`interprior.sim.object_variants.ShapeRandomization` (scaled object variants) or None.
    The motion library's interaction terms are the original object's either way."""
    from interprior.sim.reset import MotionLibrary
    from interprior.sim.scene import build_embodiment_scene

    if skeleton not in SKELETONS:
        raise InputError("config", "skeleton", f"expected one of {SKELETONS}, got {skeleton!r}")
    sk = run_skeleton(refs) if skeleton == "reference" and refs.embodiment == "smplx_humanoid" else None
    obj = scene_object(refs.mesh)
    if getattr(obj, "hulls", None) == ():
        import warnings

        warnings.warn(f"object {refs.mesh.object_id!r} has no convex decomposition in the corpus, so it is simulated "
                      "as its single convex hull (a concave object gets the wrong shape and mass); run "
                      "`interprior assets build --corpus CORPUS` first", stacklevel=2)
    scene = build_embodiment_scene(refs.embodiment, obj, skeleton=sk, shapes=shapes)
    lib = MotionLibrary.from_sequences(refs.sequences, scene, refs.dof_format)
    return scene, lib


HUMANOID_ACTION_SCALE = 1.5  # rad per unit: with the bounds loss at |a| <= 1.1, targets up to ~1.65 rad per joint


def make_action_map(scene, embodiment: str, action_scale: float | None = None):
    """Policy actions -> PD targets.  Humanoid: one exp-map per joint, ``action_scale`` rad per unit (default 1.5;
    targets about the rest pose, as InterMimic's absolute exp-map targets).  G1: ``stand + action_scale * 0.25 *
    effort / kp * a`` rad per joint (mjlab/BeyondMimic; default x 1)."""
    from interprior.sim.control import action_map_for

    if not embodiment.startswith("g1"):
        return action_map_for(scene, "expmap", scale=HUMANOID_ACTION_SCALE if action_scale is None else action_scale)
    action_scale = 1.0 if action_scale is None else action_scale
    from interprior.embodiments import g1_constants as C

    m = scene.model
    kp = m.actuator_gainprm[:, 0]
    effort = m.jnt_actfrcrange[m.actuator_trnid[:, 0], 1]
    names = [m.joint(int(j)).name for j in m.actuator_trnid[:, 0]]
    stand = np.array([C.STAND_JOINT_POS.get(n, 0.0) for n in names])
    return action_map_for(scene, "joint", scale=action_scale * 0.25 * effort / np.maximum(kp, 1e-6), offset=stand)


class ResidualActionMap:
    """Reference-relative PD targets: ``ctrl = q_ref(t + 1) + scale * a`` (hinge angles, rad, clipped to the
    actuator ranges), where ``q_ref`` is the reference's joint configuration one control step ahead of each env.

    The same policy class as absolute targets (the expert sees the full future reference either way), but the
    untrained policy already holds the reference pose, which shortens Stage I on small compute.  ``bind(env)``
    gives it the env's (sequence, frame) counters; call it before ``env.step`` (the env does).
    """

    def __init__(self, lib, scene, scale):
        m = scene.model
        self.lib, self.adr = lib, scene.actuator_qpos_adr
        self.scale = torch.as_tensor(np.broadcast_to(scale, (m.nu,)).copy(), dtype=torch.float32)
        lim = m.actuator_ctrllimited.astype(bool)
        self.lo = torch.as_tensor(np.where(lim, m.actuator_ctrlrange[:, 0], -np.inf), dtype=torch.float32)
        self.hi = torch.as_tensor(np.where(lim, m.actuator_ctrlrange[:, 1], np.inf), dtype=torch.float32)
        self.env = None

    @property
    def action_dim(self) -> int:
        return int(len(self.scale))

    def bind(self, env) -> ResidualActionMap:
        self.env = env
        return self

    def __call__(self, action) -> torch.Tensor:
        a = torch.as_tensor(action, dtype=torch.float32).reshape(len(self.env.seq), -1)
        idx = self.lib.global_index(self.env.seq, self.env.t + 1).numpy()
        ref = torch.as_tensor(self.lib.qpos[idx][:, self.adr], dtype=torch.float32)
        return torch.minimum(torch.maximum(ref + self.scale * a, self.lo), self.hi)


def make_residual_action_map(scene, lib, embodiment: str, residual_scale: float = 0.5) -> ResidualActionMap:
    """Humanoid: ``residual_scale`` rad per unit on every hinge; G1: ``residual_scale`` x 0.25 effort / kp."""
    m = scene.model
    if embodiment.startswith("g1"):
        kp = m.actuator_gainprm[:, 0]
        effort = m.jnt_actfrcrange[m.actuator_trnid[:, 0], 1]
        return ResidualActionMap(lib, scene, residual_scale * 0.25 * effort / np.maximum(kp, 1e-6))
    return ResidualActionMap(lib, scene, residual_scale)
