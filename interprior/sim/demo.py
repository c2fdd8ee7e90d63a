"""Demo stage of the simulator: kinematic playback of the demo reference in MuJoCo, scored with the tracking reward."""

from __future__ import annotations

import json

import numpy as np


def stage_sim_playback(ctx) -> str:
    """Play the demo reference kinematically in MuJoCo (SMPL-X humanoid + box) and report its tracking reward."""
    from interprior.atomic import atomic_write_text
    from interprior.reference.io import open_reference
    from interprior.sim.playback import kinematic_playback
    from interprior.sim.scene import BoxObject, build_embodiment_scene, default_scene_config

    with open_reference(ctx.artifacts["reference"]) as ref:
        sid = ref.sequence_ids[0]
        seq = ref.read_sequence(sid)
        mesh = ref.objects.get(seq.meta.object_id)
    # the demo object is a box: its collision stand-in is the mesh's axis-aligned bounding box (object frame)
    v = np.asarray(mesh.vertices) if mesh is not None else np.array([[-0.2] * 3, [0.2] * 3])
    box = BoxObject(tuple(float(x) for x in (v.max(0) - v.min(0)) / 2), name=seq.meta.object_id or "box")
    emb = seq.meta.embodiment or "smplx_humanoid"
    cfg = default_scene_config(emb)
    scene = build_embodiment_scene(emb, box, cfg)
    res = kinematic_playback(scene, seq, dof_format="body_quat")
    out = ctx.out / "sim_playback.json"
    summary = {"sequence": sid, **res.summary(), "scene": cfg.to_dict(), "object_half_extents": list(box.half_extents)}
    atomic_write_text(out, json.dumps(summary, indent=1))
    ctx.artifacts["sim_playback"] = out
    ctx.results["sim_playback"] = summary
    return (f"{sid}: {res.summary()['frames']} frames in MuJoCo, tracking reward mean {res.reward.mean():.3f} "
            f"(min {res.reward.min():.3f}), body error {100 * res.body_pos_error_m:.1f} cm -> {out.name}")
