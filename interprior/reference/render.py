"""Pictures of a reference sequence: skeleton (bones from the embodiment's parents) + object mesh, world z-up.

* ``.png`` — a filmstrip: one 3D panel per key frame (skeleton, posed object mesh, floor grid) and a top-view
  panel with the root and object trajectories.  matplotlib with the Agg backend (no display needed).
* ``.mp4`` — every frame through imageio's ffmpeg plugin (needs ``imageio-ffmpeg``); ``.gif`` through Pillow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference import schema as S

MAX_FACES = 4000  # faces drawn per object (uniformly subsampled beyond)


def _posed_vertices(mesh: S.ObjectMesh, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World vertices (V, 3) m of the object mesh at pose ``pos`` (3,) m, ``quat`` (4,) wxyz."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    return R.quat_rotate(np.broadcast_to(quat, (len(v), 4)), v) + pos


def _faces(mesh: S.ObjectMesh) -> np.ndarray:
    f = np.asarray(mesh.faces)
    return f[:: max(1, len(f) // MAX_FACES)]


def _view(seq: S.Sequence, t: int, half: float = 1.1) -> tuple[np.ndarray, float]:
    """A cube of half-size ``half`` m centred between the root and the object at frame t (floor at the bottom)."""
    c = (seq.human.root_pos[t] + seq.object.pos[t]) / 2
    if not np.all(np.isfinite(c)):
        c = np.zeros(3)
    span = float(np.linalg.norm((seq.human.root_pos[t] - seq.object.pos[t])[:2]))
    return np.array([c[0], c[1], 0.0]), max(half, span / 2 + 0.4)


class _Frame:
    """The artists of one 3D panel; :meth:`update` re-poses them (much faster than redrawing the axes)."""

    def __init__(self, ax, seq: S.Sequence, parents: np.ndarray, mesh: S.ObjectMesh | None, contact: bool = False):
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.ax, self.seq, self.mesh = ax, seq, mesh
        self.pairs = [(int(p), j) for j, p in enumerate(parents) if p >= 0]
        self.bones = [ax.plot([], [], [], color="tab:blue", lw=2)[0] for _ in self.pairs]
        self.joints = ax.plot([], [], [], ".", color="navy", ms=2)[0]
        # contact colouring (contact/*): red = body touches the object, green = foot on the ground, box green = held
        self.contact = seq.contact if contact and seq.contact is not None else None
        if self.contact is not None:
            self.hits = ax.plot([], [], [], "o", color="red", ms=4)[0]
            self.planted = ax.plot([], [], [], "s", color="limegreen", ms=3)[0]
        self.faces = _faces(mesh) if mesh is not None else None
        self.poly = None
        if mesh is not None:
            self.poly = Poly3DCollection([], facecolor="tab:orange", edgecolor="saddlebrown", linewidths=0.3,
                                         alpha=0.6)
            ax.add_collection3d(self.poly)
        self.floor = []
        ax.set_xlabel("x [m]", fontsize=6), ax.set_ylabel("y [m]", fontsize=6), ax.set_zlabel("z [m]", fontsize=6)
        ax.tick_params(labelsize=5)
        ax.view_init(elev=15, azim=-70)
        ax.set_box_aspect((1, 1, 1))

    def update(self, t: int, centre: np.ndarray | None = None, half: float | None = None) -> None:
        seq, ax = self.seq, self.ax
        if centre is None:
            centre, half = _view(seq, t)
        p = seq.human.body_pos[t]
        for line, (a, b) in zip(self.bones, self.pairs, strict=True):
            line.set_data_3d(*np.stack([p[a], p[b]], axis=1))
        self.joints.set_data_3d(*p.T)
        if self.contact is not None:
            c = self.contact
            self.hits.set_data_3d(*p[c.body[t] == 1].T)
            if c.ground is not None:
                self.planted.set_data_3d(*p[c.ground[t] == 1].T)
            if self.poly is not None:
                self.poly.set_facecolor("tab:green" if c.object[t] == 1 else "tab:orange")
        if self.poly is not None:
            v = _posed_vertices(self.mesh, seq.object.pos[t], seq.object.quat[t])
            self.poly.set_verts(v[self.faces])
        for ln in self.floor:
            ln.remove()
        g = np.linspace(-half, half, 7)
        self.floor = [ax.plot([centre[0] + x] * 2, [centre[1] - half, centre[1] + half], [0, 0], color="0.8",
                              lw=0.5)[0] for x in g]
        self.floor += [ax.plot([centre[0] - half, centre[0] + half], [centre[1] + y] * 2, [0, 0], color="0.8",
                               lw=0.5)[0] for y in g]
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(0, 2 * half)
        ax.set_title(f"frame {t}  ({t / seq.fps:.2f} s)", fontsize=8)


def render_png(seq: S.Sequence, parents: np.ndarray, out: str | Path, mesh: S.ObjectMesh | None = None,
               num_panels: int = 5, dpi: int = 110, contact: bool = False) -> Path:
    """Filmstrip PNG of ``num_panels`` evenly spaced frames plus a top view; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from interprior.atomic import atomic_path

    T = seq.num_frames
    frames = np.unique(np.linspace(0, T - 1, num_panels).round().astype(int))
    fig = plt.figure(figsize=(3.3 * (len(frames) + 1), 3.6))
    for k, t in enumerate(frames):
        _Frame(fig.add_subplot(1, len(frames) + 1, k + 1, projection="3d"), seq, parents, mesh, contact).update(int(t))
    ax = fig.add_subplot(1, len(frames) + 1, len(frames) + 1)
    ax.plot(*seq.human.root_pos[:, :2].T, color="tab:blue", label="root")
    ax.plot(*seq.object.pos[:, :2].T, color="tab:orange", label="object")
    ax.scatter(*seq.human.root_pos[frames, :2].T, color="tab:blue", s=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("top view (x-y, m)", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6)
    fig.suptitle(f"{seq.sequence_id}  [{seq.meta.dataset}]  {T} frames @ {seq.fps:g} fps", fontsize=9)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.08, top=0.85, wspace=0.15)
    out = Path(out)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return out


def render_video(seq: S.Sequence, parents: np.ndarray, out: str | Path, mesh: S.ObjectMesh | None = None,
                 max_frames: int = 600, dpi: int = 80, progress: bool = False) -> Path:
    """MP4 (ffmpeg via imageio-ffmpeg) or GIF (Pillow) of the sequence, one image per frame."""
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from interprior.atomic import atomic_path

    out = Path(out)
    ext = out.suffix.lower()
    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as exc:
            raise InputError(out, None, "writing .mp4 needs the ffmpeg plugin: pip install imageio-ffmpeg "
                                        "(or ask for .gif or .png)") from exc
    elif ext != ".gif":
        raise InputError(out, None, "video output must end in .mp4 or .gif")
    T = seq.num_frames
    step = max(1, int(np.ceil(T / max_frames)))
    frames = range(0, T, step)
    fig = plt.figure(figsize=(5, 5), dpi=dpi)
    panel = _Frame(fig.add_subplot(projection="3d"), seq, parents, mesh)
    centre, half = _view(seq, 0)
    half = max(half, float(np.ptp(seq.human.root_pos[:, :2], axis=0).max()) / 2 + 0.6)
    centre[:2] = (seq.human.root_pos[:, :2].max(0) + seq.human.root_pos[:, :2].min(0)) / 2
    images = []
    it = frames
    if progress:
        from rich.progress import track

        it = track(frames, description="render", transient=True)
    for t in it:
        panel.update(t, centre, half)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    with atomic_path(out, suffix=ext) as tmp:
        if ext == ".mp4":
            imageio.mimwrite(tmp, images, fps=seq.fps / step, format="FFMPEG", macro_block_size=1)
        else:
            imageio.mimwrite(tmp, images, duration=1000 * step / seq.fps, format="GIF", loop=0)
    return out


def render_sequence(path: str | Path, sequence_id: str, out: str | Path, num_panels: int = 5,
                    progress: bool = False, contact: bool = False) -> Path:
    """Render sequence ``sequence_id`` of reference file ``path`` to ``out`` (.png, .mp4 or .gif); ``contact``
    colours the PNG by ``contact/*`` when the sequence has it."""
    from interprior.reference.io import open_reference

    with open_reference(path) as ref:
        seq = ref.read_sequence(sequence_id)
        emb = ref.embodiments.get(seq.meta.embodiment)
        if emb is None:
            raise InputError(path, f"sequences/{sequence_id}/embodiment",
                             f"embodiment {seq.meta.embodiment!r} is not in the file")
        mesh = ref.object(seq.meta.object_id)
    ext = Path(out).suffix.lower()
    if ext == ".png":
        return render_png(seq, emb.parents, out, mesh, num_panels=num_panels, contact=contact)
    if ext in (".mp4", ".gif"):
        return render_video(seq, emb.parents, out, mesh, progress=progress)
    raise InputError(out, None, "output must end in .png, .mp4 or .gif")
