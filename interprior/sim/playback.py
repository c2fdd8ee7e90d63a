"""Kinematic playback: put every reference frame into the simulator and score it with the tracking reward.

All frames of a sequence are evaluated at once as the simulations of one ``mujoco.batch.Batch`` (one frame per
simulation, ``mj_forward`` only, no stepping), so a 300-frame clip costs one batched forward pass.  The result
checks the whole chain reference -> qpos -> MuJoCo kinematics -> observation/reward kernels: a reference that the
embodiment can represent exactly scores ``r_track`` = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.sim import rewards as RW
from interprior.sim.backend import MujocoCBackend
from interprior.sim.observations import compute_observation
from interprior.sim.reset import MotionLibrary, interaction_from_sdf
from interprior.sim.state import HoiState


@dataclass
class PlaybackResult:
    """Per-frame tracking reward (T,) and its factors, plus summary errors (mean over frames)."""

    reward: np.ndarray
    terms: dict[str, np.ndarray]
    body_pos_error_m: float
    body_rot_error_rad: float
    obj_pos_error_m: float
    obs_shape: tuple[int, ...]

    def summary(self) -> dict:
        return {"frames": int(len(self.reward)), "mean_reward": float(self.reward.mean()),
                "min_reward": float(self.reward.min()), "body_pos_error_m": self.body_pos_error_m,
                "body_rot_error_rad": self.body_rot_error_rad, "obj_pos_error_m": self.obj_pos_error_m}


def simulated_states(scene, qpos: np.ndarray, qvel: np.ndarray, nthread: int = 0) -> HoiState:
    """World-frame :class:`HoiState` (T,) of configurations ``qpos (T, nq)`` / ``qvel (T, nv)`` via MuJoCo."""
    be = MujocoCBackend(scene, len(qpos), nthread=nthread)
    be.set_state(np.arange(len(qpos)), qpos, qvel)
    f = be.fields()
    lin, ang = be.body_velocities(f)
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    ids, ob = scene.body_ids, scene.object_body_id
    st = HoiState.zeros((len(qpos),), scene.num_bodies)
    st.body_pos, st.body_quat, st.body_lin_vel, st.body_ang_vel = (t(f["xpos"][:, ids]), t(f["xquat"][:, ids]),
                                                                   t(lin[:, ids]), t(ang[:, ids]))
    if ob >= 0:
        st.obj_pos, st.obj_quat, st.obj_lin_vel, st.obj_ang_vel = (t(f["xpos"][:, ob]), t(f["xquat"][:, ob]),
                                                                   t(lin[:, ob]), t(ang[:, ob]))
        if scene.contact_adr is not None:
            st.contact = (t(f["sensordata"][:, scene.contact_adr]) > 0).float()
        if scene.sdf is not None:
            st = interaction_from_sdf(st, scene.sdf)
    return st


def kinematic_playback(scene, sequence, dof_format: str = "hinge", weights: RW.TrackingWeights | None = None,
                       use_reference_contacts: bool = True) -> PlaybackResult:
    """Play ``sequence`` kinematically in ``scene`` and score every frame with :func:`rewards.tracking_reward`.

    Args:
      dof_format: how to get joint coordinates, see :mod:`interprior.sim.reset` ("hinge", "expmap", "body_quat").
      use_reference_contacts: kinematic playback interpenetrates freely, so simulated contacts are not meaningful;
        by default the contact-graph term compares the reference labels with themselves (factor 1) and the score
        measures kinematic fidelity.  Pass False to score simulated contacts too.
    """
    lib = MotionLibrary.from_sequences([sequence], scene, dof_format)
    sim = simulated_states(scene, lib.qpos, lib.qvel)
    ref = lib.state
    labels = lib.labels
    if use_reference_contacts:
        sim.contact = (labels > 0).float()
    hand = torch.tensor([("Index" in b or "Thumb" in b or "Middle" in b or "Ring" in b or "Pinky" in b
                          or "Wrist" in b or "hand" in b) for b in scene.body_names])
    tr = RW.tracking_reward(sim, ref, labels, hand, weights or RW.TrackingWeights())
    err = RW.tracking_errors(sim, ref)
    obs = compute_observation(sim)
    return PlaybackResult(
        reward=tr["track"].numpy(), terms={k: v.numpy() for k, v in tr.items()},
        body_pos_error_m=float(err["key_body_pos"].mean()), body_rot_error_rad=float(err["body_rot"].sqrt().mean()),
        obj_pos_error_m=float(err["obj_pos"].sqrt().mean()), obs_shape=tuple(obs["body_pos"].shape),
    )


def sequence_from_states(sequence_id: str, state: HoiState, fps: float, dof_pos: np.ndarray | None = None,
                         embodiment: str = ""):
    """A reference :class:`~interprior.reference.schema.Sequence` from simulated states (T,) (e.g. a recorded
    rollout), velocities re-derived by finite differences; contacts from ``state.contact`` (1 / -1)."""
    from interprior.reference import schema as S

    n = lambda x: x.detach().cpu().numpy()  # noqa: E731
    human = S.human_from_poses(n(state.body_pos), n(state.body_quat), fps,
                               dof_pos=None if dof_pos is None else np.asarray(dof_pos, dtype=np.float32))
    obj = S.object_from_poses(n(state.obj_pos), n(state.obj_quat), fps)
    labels = np.where(n(state.contact) > 0.5, 1, -1).astype(np.int8)
    contact = S.ContactTrack(body=labels, object=labels.max(axis=1))
    meta = S.SequenceMeta(dataset="simulated", embodiment=embodiment, fps=fps)
    return S.Sequence(sequence_id, meta, human, obj, contact)


def record_rollout(scene, qpos0: np.ndarray, ctrl: np.ndarray, frames: int, sequence_id: str = "rollout",
                   embodiment: str = ""):
    """Simulate one env from ``qpos0 (nq,)`` holding PD targets ``ctrl (nu,)`` for ``frames`` control steps and
    return the physically recorded motion as a reference Sequence (joint coordinates in ``dof_pos``, "hinge")."""
    be = MujocoCBackend(scene, 1, nthread=1)
    be.set_state([0], qpos0[None], np.zeros((1, scene.model.nv)))
    qs, vs = [], []
    for _ in range(frames):
        be.step(ctrl[None])
        qs.append(be.fields()["qpos"][0].copy())
        vs.append(be.fields()["qvel"][0].copy())
    qs, vs = np.array(qs), np.array(vs)
    st = simulated_states(scene, qs, vs, nthread=1)
    fps = 1.0 / scene.config.control_dt
    return sequence_from_states(sequence_id, st, fps, dof_pos=qs[:, scene.actuator_qpos_adr], embodiment=embodiment)
