"""Reward kernels (paper Sec. 3.2, 3.4, supplementary D.1, D.3), pure batched torch functions.

* Expert (Stage I): ``r = r_track * r_energy * r_h + r_ter`` where ``r_track`` is InterMimic's product of
  exponentials (body, object, interaction graph, contact graph; weights from InterMimic's
  ``omomo_train.yaml: rewardWeights`` as recorded in ``docs/field-notes.md`` §1.2), ``r_energy`` penalises
  mechanical power, ``r_h`` is the reference-free hand reward of D.1 and ``r_ter = -w_ter * c_ter``.
* Post-training (Stage III): ``r_PT = r_energy * r_h + r_goal + r_ter`` with the sparse goal reward.
* Get-up (D.3): ``w_height * sigma(h - h_target) + w_upright * sigma(n . up)`` with clipped linear sigma.

Every function takes tensors with a leading env dim ``(N,)`` and returns ``(N,)`` (or a dict of ``(N,)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.sim.state import HoiState, vec_norm


@dataclass(frozen=True)
class TrackingWeights:
    """Exponent weights of the tracking reward (InterMimic ``rewardWeights``; velocities off by default)."""

    body_pos: float = 30.0  # 1/m^2, mean squared body position error
    body_rot: float = 2.5  # 1/rad^2, mean squared body rotation angle
    body_lin_vel: float = 0.0
    body_ang_vel: float = 0.0
    obj_pos: float = 5.0  # 1/m^2
    obj_rot: float = 0.1  # 1/rad^2
    interaction: float = 5.0  # 1/m^2, mean squared error of body -> object vectors (interaction graph)
    contact_hand: float = 5.0  # mean |contact - reference| over hand bodies
    contact_other: float = 5.0  # ... over the other bodies
    contact_all: float = 3.0  # ... over all bodies
    energy: float = 2e-5  # 1/W, summed |tau * qdot|


def tracking_errors(sim: HoiState, ref: HoiState, fused: bool = True,
                    ref_index: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Per-env tracking errors between simulated and reference states (leading dim N), world frame.

    Returns (N,) tensors: body_pos (mean over bodies of squared distance, m^2), body_rot (mean squared
    geodesic angle, rad^2), body_lin_vel (m^2/s^2), body_ang_vel (rad^2/s^2), obj_pos (m^2), obj_rot (rad^2),
    interaction (mean squared body->object vector difference, m^2) and key_body_pos (mean distance, m).
    ``ref_index`` (N,) int64: ``ref`` is a reference library (F,) and env n is compared with its frame
    ``ref_index[n]`` (the fused kernel reads it in place).
    ``fused``: one numba pass (:func:`interprior.sim._fused_reward.tracking_kernel`) where it applies (float32 CPU
    tensors without grad, one leading dim, numba); else, and as the reference, the torch code below (tested equal).
    """
    out = _fused_tracking(sim, ref, ref_index) if fused else None
    if out is not None:
        return out
    if ref_index is not None:
        ref = ref.index(ref_index)
    dp = vec_norm(sim.body_pos - ref.body_pos)
    return {
        "body_pos": (dp**2).mean(-1),
        "key_body_pos": dp.mean(-1),
        "body_rot": (R.quat_angle_between(sim.body_quat, ref.body_quat) ** 2).mean(-1),
        "body_lin_vel": ((sim.body_lin_vel - ref.body_lin_vel) ** 2).sum(-1).mean(-1),
        "body_ang_vel": ((sim.body_ang_vel - ref.body_ang_vel) ** 2).sum(-1).mean(-1),
        "obj_pos": ((sim.obj_pos - ref.obj_pos) ** 2).sum(-1),
        "obj_rot": R.quat_angle_between(sim.obj_quat, ref.obj_quat) ** 2,
        "interaction": ((sim.body_obj_vec - ref.body_obj_vec) ** 2).sum(-1).mean(-1),
    }


def _fused_tracking(sim: HoiState, ref: HoiState, ref_index=None, labels=None, hand_mask=None):
    """The tracking errors (and, with ``labels`` (F or N, B) and ``hand_mask`` (B,), the contact errors as
    ``contact_hand`` / ``contact_other`` / ``contact_all``) from one :func:`_fused_reward.tracking_kernel` pass, or
    None where it does not apply."""
    from interprior.sim.observations import fused_state_pair

    pair = fused_state_pair(sim, ref, ref_index)
    if pair is None:
        return None
    sa, ra, ridx = pair
    from interprior.sim import _fused_reward as RK

    n, nb = sa[0].shape[:2]
    keys = RK.TRACK_KEYS
    lab, hand = np.zeros((1, 1), np.float32), np.zeros(nb, np.float32)
    if labels is not None:
        if (labels.dtype != torch.float32 or labels.device.type != "cpu" or labels.shape != (ra[0].shape[0], nb)
                or hand_mask.shape != (nb,)):
            return None
        lab, hand = labels.numpy(), hand_mask.to(torch.float32).contiguous().numpy()
        keys = keys + RK.CONTACT_KEYS
    out = torch.empty(len(RK.TRACK_KEYS) + len(RK.CONTACT_KEYS), n, dtype=torch.float32)
    RK.tracking_kernel(*sa, *ra, ridx, lab, labels is not None, hand, out.numpy())
    return dict(zip(keys, out, strict=False))


def contact_errors(sim_contact: torch.Tensor, ref_labels: torch.Tensor, hand_mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mean |c_sim - c_ref| over bodies whose reference label is known.

    Args:
      sim_contact: (N, B) {0, 1} simulated body-object contacts.
      ref_labels: (N, B) reference labels in {-1 no contact, 0 unknown, 1 contact}; 0 is ignored.
      hand_mask: (B,) bool, the hand bodies.
    Returns: hand, other, all: (N,) errors in [0, 1] (0 when no body of the group is labelled).
    """
    known = (ref_labels != 0).to(sim_contact.dtype)
    err = (sim_contact - (ref_labels > 0).to(sim_contact.dtype)).abs() * known
    hm = hand_mask.to(sim_contact.dtype)

    def mean(w):
        return (err * w).sum(-1) / (known * w).sum(-1).clamp_min(1.0)

    return {"hand": mean(hm), "other": mean(1.0 - hm), "all": mean(torch.ones_like(hm))}


def energy_reward(torque: torch.Tensor, joint_vel: torch.Tensor, weight: float = TrackingWeights.energy) -> torch.Tensor:
    """``exp(-w * sum_j |tau_j * qdot_j|)``: torque (N, J) N m, joint_vel (N, J) rad/s, w in 1/W -> (N,)."""
    return torch.exp(-weight * (torque * joint_vel).abs().sum(-1))


def tracking_reward(sim: HoiState, ref: HoiState, ref_contact_labels: torch.Tensor, hand_mask: torch.Tensor,
                    w: TrackingWeights = TrackingWeights(), ref_index: torch.Tensor | None = None,
                    fused: bool = True) -> dict[str, torch.Tensor]:
    """InterMimic's ``r_track = r_body * r_obj * r_ig * r_cg``, each a product of exponentials of the errors.

    Args: world-frame ``sim`` / ``ref`` states (N,), reference contact labels (N, B) in {-1, 0, 1}, hand_mask (B,);
    or, with ``ref_index`` (N,) int64, ``ref`` and the labels (F, B) of a reference library and each env's frame.
    ``fused``: the errors and contact errors from one numba pass where it applies (:func:`tracking_errors`).
    Returns (N,) tensors: track and its factors body, object, interaction, contact.
    """
    e = _fused_tracking(sim, ref, ref_index, ref_contact_labels, hand_mask) if fused else None
    if e is not None:
        c = {"hand": e["contact_hand"], "other": e["contact_other"], "all": e["contact_all"]}
    else:
        if ref_index is not None:
            ref, ref_contact_labels = ref.index(ref_index), ref_contact_labels[ref_index]
        e = tracking_errors(sim, ref, fused=False)
        c = contact_errors(sim.contact, ref_contact_labels, hand_mask)
    r_body = torch.exp(-w.body_pos * e["body_pos"] - w.body_rot * e["body_rot"]
                       - w.body_lin_vel * e["body_lin_vel"] - w.body_ang_vel * e["body_ang_vel"])
    r_obj = torch.exp(-w.obj_pos * e["obj_pos"] - w.obj_rot * e["obj_rot"])
    r_ig = torch.exp(-w.interaction * e["interaction"])
    r_cg = torch.exp(-w.contact_hand * c["hand"] - w.contact_other * c["other"] - w.contact_all * c["all"])
    return {"track": r_body * r_obj * r_ig * r_cg, "body": r_body, "object": r_obj, "interaction": r_ig,
            "contact": r_cg}


def hand_reward(thumb_vec: torch.Tensor, finger_vec: torch.Tensor, active: torch.Tensor, w_max: float = 5.0,
                sigma: float = 0.1) -> torch.Tensor:
    """Reference-free hand reward of supplementary D.1, multiplied over hands -> (N,).

    Args:
      thumb_vec: (N, H, 3) m, from each hand's thumb tip to its nearest object surface point (world frame).
      finger_vec: (N, H, S, 3) m, the same for the other fingertips S.
      active: (N, H) bool, the reference shows an upcoming interaction for that hand.
      w_max: weight at zero hand-object distance; sigma: m, the weight decays as
        ``w_h = w_max * exp(-d / sigma)`` with d the thumb-object distance.
    Bearing vectors point from the surface to the tip, ``u = -vec/|vec|``; ``e_h = 1 - mean_j (1 - u_T.u_j)/2``
    is 0 when every finger is opposite the thumb (a wrap) and 1 when all are on the thumb's side;
    ``r_h = exp(-w_h e_h)`` where active, 1 elsewhere.
    """
    u_t = -thumb_vec / vec_norm(thumb_vec).unsqueeze(-1).clamp_min(1e-6)
    u_j = -finger_vec / vec_norm(finger_vec).unsqueeze(-1).clamp_min(1e-6)
    e_h = 1.0 - ((1.0 - (u_t[..., None, :] * u_j).sum(-1)) / 2.0).mean(-1)
    w_h = w_max * torch.exp(-vec_norm(thumb_vec) / sigma) * active.to(e_h.dtype)
    return torch.exp(-w_h * e_h).prod(-1)


def library_hand_reward(body_obj_vec: torch.Tensor, tips: torch.Tensor, frames: torch.Tensor, labels: torch.Tensor,
                        w_max: float = 5.0, sigma: float = 0.1, fused: bool = True) -> torch.Tensor:
    """:func:`hand_reward` of each hand's fingertips, a hand active where the reference labels any of its tips in
    contact at any of the library frames ``frames`` -> (N,).

    Args:
      body_obj_vec: (N, B, 3) m, body -> nearest object surface point (world frame).
      tips: (H, T) int64 body indices of each hand's fingertips, thumb first.
      frames: (N, K) int64 reference-library frames (the short-horizon goal frames).
      labels: (F, B) reference contact labels of the library in {-1, 0, 1}.
    ``fused``: one numba pass (:func:`interprior.sim._fused_reward.hand_kernel`, no gathered (N, K, H, T) labels)
    where it applies (float32 CPU tensors without grad, numba); else, and as the reference, the torch code.
    """
    from interprior.sim.observations import fused_kernels

    ok = (fused and fused_kernels() is not None and body_obj_vec.dtype == labels.dtype == torch.float32
          and not body_obj_vec.requires_grad and body_obj_vec.device.type == labels.device.type == "cpu"
          and frames.device.type == "cpu" and body_obj_vec.ndim == 3 and frames.ndim == 2)
    if ok:
        from interprior.sim import _fused_reward as RK

        n, f = body_obj_vec.shape[0], labels.shape[0]
        if frames.shape[0] != n or labels.shape[1] != body_obj_vec.shape[1]:
            raise ValueError(f"library_hand_reward: body_obj_vec {tuple(body_obj_vec.shape)}, frames "
                             f"{tuple(frames.shape)}, labels {tuple(labels.shape)}")
        # the kernel does not bounds-check
        if frames.numel() and (int(frames.min()) < 0 or int(frames.max()) >= f):
            raise IndexError(f"library_hand_reward: frame index out of range [0, {f})")
        if tips.numel() and (int(tips.min()) < 0 or int(tips.max()) >= labels.shape[1]):
            raise IndexError(f"library_hand_reward: tip body index out of range [0, {labels.shape[1]})")
        out = torch.empty(n, dtype=torch.float32)
        RK.hand_kernel(body_obj_vec.numpy(), np.ascontiguousarray(tips.numpy(), dtype=np.int64),
                       frames.numpy().astype(np.int64, copy=False), labels.numpy(), np.float32(w_max),
                       np.float32(sigma), out.numpy())
        return out
    vec = body_obj_vec[:, tips]  # (N, H, T, 3)
    active = labels[frames[:, :, None, None], tips].amax(dim=(1, 3)) > 0  # (N, K, H, T) -> (N, H)
    return hand_reward(vec[:, :, 0], vec[:, :, 1:], active, w_max, sigma)


def termination_penalty(terminated: torch.Tensor, weight: float = 30.0) -> torch.Tensor:
    """``r_ter = -w_ter * c_ter``: terminated (N,) bool -> (N,)."""
    return -weight * terminated.to(torch.float32)


def expert_reward(r_track: torch.Tensor, r_energy: torch.Tensor, r_hand: torch.Tensor, terminated: torch.Tensor,
                  w_ter: float = 30.0) -> torch.Tensor:
    """Stage I: ``r = r_track * r_energy * r_h + r_ter`` (all (N,))."""
    return r_track * r_energy * r_hand + termination_penalty(terminated, w_ter)


def sparse_goal_reward(masked_distance: torch.Tensor, threshold: float, r_succ: float = 1.0) -> torch.Tensor:
    """Sec. 3.4: ``r_succ`` where the masked L1 goal distance (N,) (see ``goals.masked_goal_distance``) < tau."""
    return torch.where(masked_distance < threshold, r_succ, 0.0).to(masked_distance.dtype)


def post_training_reward(r_energy: torch.Tensor, r_hand: torch.Tensor, r_goal: torch.Tensor, terminated: torch.Tensor,
                         w_ter: float = 30.0) -> torch.Tensor:
    """Stage III: ``r_PT = r_energy * r_h + r_goal + r_ter``."""
    return r_energy * r_hand + r_goal + termination_penalty(terminated, w_ter)


def clipped_linear(x: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """sigma(x) = clip((x - lo) / (hi - lo), 0, 1): 0 at or below lo, 1 at or above hi."""
    return ((x - lo) / (hi - lo)).clamp(0.0, 1.0)


def getup_reward(pelvis_height: torch.Tensor, torso_up: torch.Tensor, h_target: float = 0.7, w_height: float = 0.5,
                 w_upright: float = 0.5, height_band: float = 0.7) -> torch.Tensor:
    """Get-up reward of D.3 -> (N,).

    Args:
      pelvis_height: (N,) m above the floor.  torso_up: (N, 3) unit up axis of the torso, world frame.
      h_target: m; the height term ``sigma(h - h_target)`` rises linearly from 0 at ``h_target - height_band`` to
        1 at ``h_target``.  The upright term ``sigma(n . up)`` rises from 0 (torso horizontal or worse) to 1
        (upright).
    """
    up = torso_up[..., 2]  # n_t . (0, 0, 1)
    return (w_height * clipped_linear(pelvis_height - h_target, -height_band, 0.0)
            + w_upright * clipped_linear(up, 0.0, 1.0))
