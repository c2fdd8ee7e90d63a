"""Compare contact labels with labels from elsewhere (e.g. InterMimic's ``contact_human``, formats.md §5.3).

The upstream labels (``wzyabcas/InterAct: simulation/interact2mimic.py``) come from SMPL(-X) mesh vertices
segmented per body against 1,024 *sampled* object surface points (unsigned point-to-point distances), with a
frame-adaptive contact threshold: in frames where the object counts as held, a body is "1" when one of its
vertices is within 5 mm of the frame's closest vertex (else within 1 cm); "-1" when every vertex is more than
10 cm away; feet on the ground are never "-1".  Ours are exact signed distances of collision geometry with
fixed thresholds, so the two agree where the labels are decisive and differ near the thresholds.
"""

from __future__ import annotations

import numpy as np


def label_agreement(ours: np.ndarray, theirs: np.ndarray) -> dict:
    """Agreement of three-way labels ``(T, B)`` on the frames x bodies where ``theirs`` is decisive (+-1).

    Returns ``{"agreement", "agreement_pos", "agreement_neg", "n", "n_pos", "n_neg"}`` (fractions in [0, 1];
    NaN where a count is zero).
    """
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    if ours.shape != theirs.shape:
        raise ValueError(f"label shapes differ: {ours.shape} vs {theirs.shape}")
    pos, neg = theirs == 1, theirs == -1
    dec = pos | neg

    def frac(mask):
        return float((ours[mask] == theirs[mask]).mean()) if mask.any() else float("nan")

    return {"agreement": frac(dec), "agreement_pos": frac(pos), "agreement_neg": frac(neg),
            "n": int(dec.sum()), "n_pos": int(pos.sum()), "n_neg": int(neg.sum())}


def disagreement_summary(signed_distance: np.ndarray, ours: np.ndarray, theirs: np.ndarray,
                         body_names: list[str]) -> dict:
    """Where and by how much the labels differ: for upstream "1" that we do not call contact, the quantiles
    (10/50/90 %) of our signed distance (m) and the bodies involved; the same for upstream "-1"."""
    out = {}
    for value, key in ((1, "missed_contact"), (-1, "missed_no_contact")):
        bad = (theirs == value) & (ours != value)
        if not bad.any():
            out[key] = {"n": 0}
            continue
        d = signed_distance[bad]
        bodies, counts = np.unique(np.nonzero(bad)[1], return_counts=True)
        top = bodies[np.argsort(-counts)][:6]
        out[key] = {"n": int(bad.sum()), "sd_q10_q50_q90_m": [round(float(x), 4) for x in np.quantile(d, [0.1, 0.5, 0.9])],
                    "top_bodies": [body_names[b] for b in top]}
    return out
