"""Demo stage: the demo's procedural clip written in a real source layout (InterAct unified npz) and converted back
with the real converter — the round trip shows that the converter reproduces the clip it was given."""

from __future__ import annotations

import numpy as np


def procedural_as_ground_truth(seq, mesh):
    """The demo's canonical humanoid clip as SMPL-H parameters (mean shape) + object, a fixtures GroundTruth."""
    from interprior.body_models import humanoid_pose_from_bodies, mean_shape_rest_joints

    from .fixtures.motion import GroundTruth

    pose = humanoid_pose_from_bodies(np.asarray(seq.human.body_quat, dtype=np.float64))
    trans = np.asarray(seq.human.root_pos, dtype=np.float64) - mean_shape_rest_joints("smplh")[0]
    return GroundTruth(
        model_type="smplh", gender="neutral", betas=np.zeros(10), pose=pose, trans=trans,
        object_name=mesh.object_id, mesh_vertices=np.asarray(mesh.vertices, dtype=np.float64),
        mesh_faces=np.asarray(mesh.faces), obj_pos=np.asarray(seq.object.pos, dtype=np.float64),
        obj_quat=np.asarray(seq.object.quat, dtype=np.float64), fps=seq.fps,
    )  # fmt: skip


def stage_convert(ctx) -> str:
    """Write the procedural clip in the InterAct npz layout (y-up) and convert it with ``interprior convert``."""
    from interprior.procedural import demo_corpus

    from .cli import convert_dataset
    from .fixtures.interact import write_sequence

    corpus = demo_corpus(1, seed=ctx.config.seed)
    seq = next(iter(corpus.sequences.values()))
    gt = procedural_as_ground_truth(seq, corpus.objects[seq.meta.object_id])
    src = ctx.out / "interact_source" / "behave"
    write_sequence(src, "Date01_Sub01_demo_lift", gt, text=seq.meta.text)
    out = ctx.out / "converted_interact.h5"
    report = convert_dataset("interact", src, out, jobs=1, progress=False)
    if not report.ok:
        raise RuntimeError(f"conversion failed: {report.to_dict()['failures']}")
    from interprior.reference.io import open_reference

    with open_reference(out) as ref:
        back = ref.read_sequence(ref.sequence_ids[0])
    err = float(np.abs(back.human.body_pos - seq.human.body_pos).max())
    obj_err = float(np.abs(back.object.pos - seq.object.pos).max())
    ctx.artifacts["converted_interact"] = out
    ctx.results["convert"] = {"frames": back.num_frames, "max_body_error_m": err, "max_object_error_m": obj_err}
    if err > 1e-4 or obj_err > 1e-4:
        raise RuntimeError(f"round trip through the InterAct layout is off by {max(err, obj_err):.2e} m")
    return f"InterAct npz -> {out.name}: {back.num_frames} frames, body error {err:.1e} m, object {obj_err:.1e} m"
