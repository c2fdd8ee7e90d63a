"""Reference motions in simulator layout, and reference state initialisation (RSI) with noise (paper Sec. 3.2).

:class:`MotionLibrary` concatenates the frames of all reference sequences once (``F`` frames in total, index
table ``seq_start``/``seq_len``) as

  * ``state``: a world-frame :class:`HoiState` with leading dim (F,), interaction terms computed from the same
    SDF grid the simulator uses, so reference and simulation share one definition of D_t;
  * ``qpos (F, nq)`` / ``qvel (F, nv)`` float64 in the scene's MuJoCo layout (free-joint angular velocities in the
    body frame, as MuJoCo stores them);
  * ``labels (F, B)`` reference contact labels in {-1, 0, 1}.

Human joint coordinates: ``HumanTrack.dof_pos (T, D)`` is taken in actuator order; ``dof_format="expmap"`` means
one exponential map per joint (InterMimic ``.pt``; converted to intrinsic XYZ hinge angles), ``"hinge"`` means
hinge angles already (G1), and ``"body_quat"`` derives the hinge triplets of a 3-hinge-per-body embodiment (the
SMPL-X humanoid: bodies 1..B-1 in order, hinges x, y, z) from the world body rotations: local rotation
``q_parent^-1 q_body`` -> intrinsic XYZ Euler angles (what converted InterMimic sequences need, as they store
poses but no dof).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.geometry.sdf import query_sdf
from interprior.sim.control import expmap_to_hinge_angles
from interprior.sim.state import HoiState, contact_labels, state_from_sequence


@dataclass(frozen=True)
class ResetNoise:
    """Gaussian RSI noise (standard deviations): metres, radians."""

    root_pos: float = 0.02
    root_rot: float = 0.05
    joint_pos: float = 0.05
    obj_pos: float = 0.02
    obj_rot: float = 0.05


def interaction_from_sdf(state: HoiState, sdf, object_index: torch.Tensor | None = None) -> HoiState:
    """Fill ``body_obj_vec`` (world, m) and ``body_obj_dist`` (m) of ``state`` (any leading dims) from an object-frame
    SDF grid: body origins are moved into the object frame, queried, and the nearest vectors rotated back.
    ``object_index``: with a stacked grid (K objects), each state's object (state's leading shape, int64)."""
    oq = state.obj_quat.unsqueeze(-2)
    local = R.quat_rotate_inverse(oq, state.body_pos - state.obj_pos.unsqueeze(-2))
    if object_index is not None:
        object_index = torch.as_tensor(object_index).unsqueeze(-1).expand(local.shape[:-1])
    dist, vec = query_sdf(sdf, local, object_index)
    state.body_obj_dist = dist.to(state.body_pos.dtype)
    state.body_obj_vec = R.quat_rotate(oq, vec.to(state.body_pos.dtype))
    return state


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def local_hinge_angles(body_quat: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Hinge triplets (T, 3 (B-1)) rad from world body rotations (T, B, 4) wxyz and parent indices (B,)."""
    q = np.asarray(body_quat, dtype=np.float64)
    local = R.quat_mul(R.quat_conjugate(q[:, parents[1:]]), q[:, 1:])
    return expmap_to_hinge_angles(R.quat_to_axis_angle(local))


def sequence_qpos_qvel(seq, scene, dof_format: str = "hinge") -> tuple[np.ndarray, np.ndarray]:
    """A sequence's frames in the scene's MuJoCo layout: qpos (T, nq), qvel (T, nv), float64."""
    m = scene.model
    h, o = seq.human, seq.object
    T = h.root_pos.shape[0]
    fps = float(seq.meta.fps)
    qpos = np.tile(m.qpos0, (T, 1))
    qvel = np.zeros((T, m.nv))
    ra, rd = scene.root_qpos_adr, scene.root_dof_adr
    root_quat = np.asarray(h.root_quat, dtype=np.float64)
    qpos[:, ra:ra + 3] = h.root_pos
    qpos[:, ra + 3:ra + 7] = root_quat
    qvel[:, rd:rd + 3] = h.body_lin_vel[:, 0]
    qvel[:, rd + 3:rd + 6] = R.quat_rotate_inverse(root_quat, np.asarray(h.body_ang_vel[:, 0], dtype=np.float64))
    if dof_format == "body_quat" and m.nu:
        parents = scene.meta.get("parents")
        if parents is None:
            raise ValueError("dof_format='body_quat' needs scene.meta['parents'] (build_embodiment_scene sets it)")
        dof = local_hinge_angles(h.body_quat, np.asarray(parents))
    elif h.dof_pos is not None and m.nu:
        dof = np.asarray(h.dof_pos, dtype=np.float64)
    else:
        dof = None
    if dof is not None:
        if dof_format == "expmap":
            dof = expmap_to_hinge_angles(dof.reshape(T, -1, 3))
        elif dof_format not in ("hinge", "body_quat"):
            raise ValueError(f"dof_format must be 'expmap' or 'hinge', got {dof_format!r}")
        if dof.shape[1] != m.nu:
            raise ValueError(f"sequence {seq.sequence_id}: human.dof_pos has {dof.shape[1]} hinge values, "
                             f"the scene has {m.nu} actuated joints")
        qpos[:, scene.actuator_qpos_adr] = dof
        if T > 1:
            dv = _wrap(np.diff(dof, axis=0)) * fps
            qvel[:, scene.actuator_dof_adr] = np.concatenate([dv[:1], dv], axis=0)
    if scene.object_body_id >= 0:
        oa, od = scene.object_qpos_adr, scene.object_dof_adr
        oquat = np.asarray(o.quat, dtype=np.float64)
        qpos[:, oa:oa + 3] = o.pos
        qpos[:, oa + 3:oa + 7] = oquat
        qvel[:, od:od + 3] = o.lin_vel
        qvel[:, od + 3:od + 6] = R.quat_rotate_inverse(oquat, np.asarray(o.ang_vel, dtype=np.float64))
    return qpos, qvel


@dataclass
class MotionLibrary:
    """All reference frames, concatenated (see module doc)."""

    state: HoiState
    qpos: np.ndarray
    qvel: np.ndarray
    labels: torch.Tensor
    seq_start: torch.Tensor  # (S,) int64
    seq_len: torch.Tensor  # (S,) int64
    sequence_ids: list[str]
    fps: float

    @classmethod
    def from_sequences(cls, sequences, scene, dof_format: str = "hinge") -> MotionLibrary:
        if not sequences:
            raise ValueError("MotionLibrary needs at least one sequence")
        states, qp, qv, lab, lens = [], [], [], [], []
        for s in sequences:
            st = state_from_sequence(s)
            if st.num_bodies != scene.num_bodies:
                raise ValueError(f"sequence {s.sequence_id}: {st.num_bodies} bodies, scene has {scene.num_bodies}")
            states.append(st)
            q, v = sequence_qpos_qvel(s, scene, dof_format)
            qp.append(q)
            qv.append(v)
            lab.append(contact_labels(s))
            lens.append(q.shape[0])
        state = HoiState(**{k: torch.cat([getattr(x, k) for x in states]) for k in states[0].__dataclass_fields__})
        if scene.sdf is not None:
            state = interaction_from_sdf(state, scene.sdf)
        state = state.map(torch.Tensor.contiguous)  # C order: the fused kernels' specialisation reads it
        lens_t = torch.as_tensor(lens, dtype=torch.long)
        start = torch.cumsum(lens_t, 0) - lens_t
        return cls(state, np.concatenate(qp), np.concatenate(qv), torch.cat(lab), start, lens_t,
                   [s.sequence_id for s in sequences], float(sequences[0].meta.fps))

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    def sample_starts(self, n: int, generator=None, min_remaining: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
        """Uniform (sequence, frame) starts: sequences with probability proportional to their usable length,
        frames uniform in [0, len - min_remaining]. Returns (seq (n,), frame (n,)) int64."""
        usable = (self.seq_len - min_remaining + 1).clamp_min(1)
        g = torch.randint(0, int(usable.sum()), (n,), generator=generator)
        ends = torch.cumsum(usable, 0)
        seq = torch.searchsorted(ends, g, right=True)
        frame = g - (ends[seq] - usable[seq])
        return seq, frame

    def global_index(self, seq: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
        """Index into the concatenated frames, with ``frame`` clipped to each sequence's last frame."""
        frame = torch.minimum(frame, self.seq_len[seq] - 1)
        return self.seq_start[seq] + frame


def noisy_reset_state(lib: MotionLibrary, scene, index: torch.Tensor, noise: ResetNoise = ResetNoise(),
                      generator=None) -> tuple[np.ndarray, np.ndarray]:
    """RSI: qpos/qvel (n, nq)/(n, nv) of reference frames ``index`` with Gaussian noise on the human root pose,
    joint angles and object pose (rotation noise = a random rotation vector of std ``*_rot`` rad, world frame)."""
    idx = np.asarray(index)
    qpos, qvel = lib.qpos[idx].copy(), lib.qvel[idx].copy()
    n = len(idx)
    rnd = lambda *s: torch.randn(*s, generator=generator, dtype=torch.float64).numpy()  # noqa: E731

    def jitter(adr: int, sp: float, sr: float) -> None:
        qpos[:, adr:adr + 3] += sp * rnd(n, 3)
        dq = R.axis_angle_to_quat(sr * rnd(n, 3))
        qpos[:, adr + 3:adr + 7] = R.quat_normalize(R.quat_mul(dq, qpos[:, adr + 3:adr + 7]))

    jitter(scene.root_qpos_adr, noise.root_pos, noise.root_rot)
    if len(scene.actuator_qpos_adr):
        qpos[:, scene.actuator_qpos_adr] += noise.joint_pos * rnd(n, len(scene.actuator_qpos_adr))
    if scene.object_body_id >= 0:
        jitter(scene.object_qpos_adr, noise.obj_pos, noise.obj_rot)
    return qpos, qvel
