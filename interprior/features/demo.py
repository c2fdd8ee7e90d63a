"""Demo stage: interaction features for the demo corpus, and a picture with the contacts coloured."""

from __future__ import annotations


def stage_features(ctx) -> str:
    """interprior features on the demo reference (in place) -> demo_out/features.png with contacts coloured.

    Uses the SDF grids of ``demo_out/assets/`` when the assets stage ran first, else the exact mesh."""
    import numpy as np

    from interprior.features.corpus import compute_corpus_features
    from interprior.reference.io import open_reference
    from interprior.reference.render import render_sequence

    path = ctx.artifacts["reference"]
    assets = ctx.out / "assets"  # SDF grids of the assets stage, when it ran before this one
    rep = compute_corpus_features(path, assets_dir=assets if assets.is_dir() else None, progress=False)
    if not rep.ok:
        raise RuntimeError(f"features failed: {rep.failed[:2]}")
    with open_reference(path) as ref:
        first = ref.sequence_ids[0]
        seq = ref.read_sequence(first)
        names = ref.embodiments[seq.meta.embodiment].body_names
    c = seq.contact
    hands = [i for i, n in enumerate(names) if n.endswith("Wrist")]
    stats = {
        "frames": seq.num_frames,
        "hand_contact_frames": int((c.body[:, hands] == 1).any(axis=1).sum()),
        "object_held_frames": int(c.object.sum()),
        "first_held_frame": int(np.argmax(c.object)) if c.object.any() else -1,
        "ground_contact_frames": int((c.ground == 1).any(axis=1).sum()),
        "min_signed_distance_m": float(c.signed_distance.min()),
        "backends": rep.backends,
    }
    ctx.results["features"] = stats
    png = render_sequence(path, first, ctx.out / "features.png", contact=True)
    ctx.artifacts["features_png"] = png
    return (f"contact/* for {len(rep.done)} sequence(s) ({rep.frames} frames); object held in "
            f"{stats['object_held_frames']}/{seq.num_frames} frames (from frame {stats['first_held_frame']}) -> {png}")
