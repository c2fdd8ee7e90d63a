"""Early-termination kernels (paper Sec. 3.2, following InterMimic's ``_compute_reset``).

InterMimic ends an episode when (``docs/field-notes.md`` §1.2): the mean key-body position error exceeds
0.5 m, the object position error exceeds 0.5 m, the interaction-graph ratio exceeds 2, a hand contact the
reference asks for is missing for more than 10 frames (judged per hand), or the human falls (root height below
0.15 m).  All thresholds live in :class:`TerminationConfig`; every kernel is batched over envs ``(N,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from interprior.sim.state import HoiState, vec_norm


@dataclass(frozen=True)
class TerminationConfig:
    fall_height: float = 0.15  # m, root (pelvis) height below which the human has fallen
    max_body_error: float = 0.5  # m, mean key-body position error
    max_object_error: float = 0.5  # m, object position error
    max_interaction_ratio: float = 2.0  # mean |D_sim| / mean |D_ref| while the reference is in contact
    max_missing_hand_contact: int = 10  # frames a reference hand contact may be missing
    enabled: tuple[str, ...] = ("fall", "body", "object", "interaction", "hand_contact")


def missing_hand_contact(sim_contact: torch.Tensor, ref_contact_labels: torch.Tensor, hands: torch.Tensor) -> torch.Tensor:
    """(N,) bool: some hand that the reference has in contact (any of its bodies labelled 1) touches the object with
    none of its bodies in simulation.  Judged per hand, not per body: which finger segment touches depends on the
    collision geometry (primitives here, the SMPL-X mesh for the labels), the grasp does not.

    sim_contact: (N, B) {0, 1} body-object contact flags. ref_contact_labels: (N, B) in {-1, 0, 1}. hands: (H, B)
    bool, the bodies of each hand (a (B,) mask is one hand)."""
    hands = hands.reshape(-1, hands.shape[-1])
    want = ((ref_contact_labels > 0).unsqueeze(-2) & hands).any(-1)  # (N, H)
    have = ((sim_contact > 0.5).unsqueeze(-2) & hands).any(-1)
    return (want & ~have).any(-1)


def _fused_errors(sim: HoiState, ref: HoiState, key_body_mask: torch.Tensor, labels: torch.Tensor | None = None,
                  hands: torch.Tensor | None = None, ref_index: torch.Tensor | None = None) -> torch.Tensor | None:
    """(6, N) rows of :data:`interprior.sim._fused_reward.TERM_KEYS` (key-body error, object error, mean |D_sim|,
    mean |D_ref|, missing hand contact, reference in contact) from one numba pass
    (:func:`interprior.sim._fused_reward.termination_kernel`), or None where it does not apply.  Without ``labels``
    (reference labels (N or F, B)) and ``hands`` ((H, B) bool) the last two rows are 0."""
    from interprior.sim.observations import fused_state_pair

    pair = fused_state_pair(sim, ref, ref_index)
    if pair is None:
        return None
    sa, ra, ridx = pair
    nb = sa[0].shape[1]
    if labels is None:
        labels, hands = torch.zeros(ra[0].shape[0], nb), torch.zeros(0, nb, dtype=torch.bool)
    hands = hands.reshape(-1, hands.shape[-1])
    if (key_body_mask.shape != (nb,) or labels.dtype != torch.float32 or labels.device.type != "cpu"
            or labels.shape != (ra[0].shape[0], nb) or hands.shape[1] != nb):
        return None
    from interprior.sim import _fused_reward as RK

    out = torch.empty(len(RK.TERM_KEYS), sa[0].shape[0], dtype=torch.float32)
    RK.termination_kernel(*sa, *ra, ridx, labels.numpy(), key_body_mask.to(torch.float32).contiguous().numpy(),
                          hands.to(torch.bool).contiguous().numpy(), out.numpy())
    return out


def compute_terminations(sim: HoiState, ref: HoiState, ref_contact_labels: torch.Tensor, hand_mask: torch.Tensor,
                         key_body_mask: torch.Tensor, missing_counter: torch.Tensor,
                         cfg: TerminationConfig = TerminationConfig(), fused: bool = True,
                         ref_index: torch.Tensor | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Evaluate every criterion for a batch.

    Args:
      sim, ref: world-frame states (N,). ref_contact_labels: (N, B) in {-1, 0, 1}. hand_mask: (H, B) bool, the
      bodies of each hand (see :func:`missing_hand_contact`; (B,) = one hand). key_body_mask: (B,) bool.
      missing_counter: (N,) int, consecutive frames with a reference hand contact missing in simulation.
      fused: the distances and contact criteria from one numba pass where it applies (float32 CPU, no grad, one
      leading dim, numba); else, and as the reference, the torch code below (tested equal).
      ref_index: (N,) int64: ``ref`` and the labels (F, B) are a reference library and env n's reference is frame
      ``ref_index[n]`` (read in place by the fused kernel).
    Returns:
      (dict of (N,) bool: fall, body, object, interaction, hand_contact and ``any`` over the enabled ones;
       the updated missing_counter (N,) int).
    """
    fe = _fused_errors(sim, ref, key_body_mask, ref_contact_labels, hand_mask, ref_index) if fused else None
    if fe is not None:
        body_err, obj_err, d_sim, d_ref = fe[0], fe[1], fe[2], fe[3].clamp_min(1e-3)
        ref_in_contact, missing = fe[5] > 0.5, fe[4] > 0.5
    else:
        if ref_index is not None:
            ref, ref_contact_labels = ref.index(ref_index), ref_contact_labels[ref_index]
        kb = key_body_mask.to(sim.body_pos.dtype)
        body_err = (vec_norm(sim.body_pos - ref.body_pos) * kb).sum(-1) / kb.sum().clamp_min(1.0)
        obj_err = vec_norm(sim.obj_pos - ref.obj_pos)
        d_sim = vec_norm(sim.body_obj_vec).mean(-1)
        d_ref = vec_norm(ref.body_obj_vec).mean(-1).clamp_min(1e-3)
        ref_in_contact = (ref_contact_labels > 0).any(-1)
        missing = missing_hand_contact(sim.contact, ref_contact_labels, hand_mask)
    counter = torch.where(missing, missing_counter + 1, torch.zeros_like(missing_counter))
    out = {
        "fall": sim.body_pos[..., 0, 2] < cfg.fall_height,
        "body": body_err > cfg.max_body_error,
        "object": obj_err > cfg.max_object_error,
        "interaction": ref_in_contact & (d_sim / d_ref > cfg.max_interaction_ratio),
        "hand_contact": counter > cfg.max_missing_hand_contact,
    }
    any_ = torch.zeros_like(out["fall"])
    for name in cfg.enabled:
        any_ = any_ | out[name]
    out["any"] = any_
    return out, counter


def fallen(root_height: torch.Tensor, fall_height: float = TerminationConfig.fall_height) -> torch.Tensor:
    """Reference-free fall test for post-training / get-up: root height (N,) m below ``fall_height``."""
    return root_height < fall_height
