"""Demo stage: the demo reference retargeted to the G1 and drawn beside the human."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def render_side_by_side(human, human_parents, robot, robot_parents, mesh, out: str | Path, num_panels: int = 5,
                        offset_y: float = 1.2, dpi: int = 100) -> Path:
    """Filmstrip PNG: the human (blue) and the robot (red, shifted by ``offset_y`` m along world y, with its own
    copy of the object) at ``num_panels`` evenly spaced frames; written atomically.  Positions are world metres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from interprior.atomic import atomic_path
    from interprior.geometry import rotations as R

    T = human.num_frames
    frames = np.unique(np.linspace(0, T - 1, num_panels).round().astype(int))
    fig = plt.figure(figsize=(3.4 * len(frames), 3.6))
    verts = np.asarray(mesh.vertices, np.float64)[:: max(1, len(mesh.vertices) // 400)] if mesh is not None else None
    shift = np.array([0.0, offset_y, 0.0])
    for k, t in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), k + 1, projection="3d")
        for seq, parents, color, d in ((human, human_parents, "tab:blue", 0 * shift), (robot, robot_parents, "tab:red", shift)):
            p = np.asarray(seq.human.body_pos[t], np.float64) + d
            for b, a in enumerate(parents):
                if a >= 0:
                    ax.plot(*np.stack([p[a], p[b]]).T, color=color, lw=1.5)
            if verts is not None:
                v = R.quat_rotate(np.asarray(seq.object.quat[t], np.float64)[None], verts) + seq.object.pos[t] + d
                ax.scatter(*v.T, s=2, color="tab:orange", alpha=0.6)
        c = np.asarray(human.human.root_pos[t], np.float64) + 0.5 * shift
        ax.set_xlim(c[0] - 1.1, c[0] + 1.1)
        ax.set_ylim(c[1] - 1.1, c[1] + 1.1)
        ax.set_zlim(0, 2.2)
        ax.set_title(f"frame {t}: human | G1", fontsize=8)
        ax.tick_params(labelsize=5)
    fig.suptitle(f"{human.sequence_id}: human (blue) and retargeted Unitree G1 (red)", fontsize=9)
    out = Path(out)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return out


def stage_retarget(ctx) -> str:
    """interprior retarget on the demo reference -> demo_out/g1_reference.h5 (+ report) and g1_retarget.png."""
    from interprior.retarget.pipeline import retarget_file

    from interprior.embodiments import get_embodiment
    from interprior.reference.io import open_reference

    src = ctx.artifacts["reference"]
    out = ctx.out / "g1_reference.h5"
    rep = retarget_file(src, out, jobs=1, report=ctx.out / "g1_retarget.json", progress=False)
    if rep["job"]["failures"]:
        raise RuntimeError(f"retarget failed: {rep['job']['failures'][:2]}")
    with open_reference(src) as ref, open_reference(out) as rob:
        sid = rob.sequence_ids[0]
        human = ref.read_sequence(sid)
        robot = rob.read_sequence(sid)
        hp = ref.embodiments[human.meta.embodiment].parents
        mesh = ref.object(human.meta.object_id) if human.meta.object_id else None
    png = render_side_by_side(human, hp, robot, get_embodiment("g1").parents, mesh, ctx.out / "g1_retarget.png")
    ctx.artifacts["g1_reference"] = out
    ctx.artifacts["g1_png"] = png
    s = rep["summary"]
    ctx.results["retarget"] = s
    return (f"{s.get('frames', 0)} frames -> {out.name}: contact error {s.get('contact_error_m', 0) * 100:.1f} cm, "
            f"foot sliding {s.get('foot_sliding_frac', 0):.3f}, floor penetration {s.get('pen_floor_frac', 0):.3f}"
            f" -> {png.name}")
