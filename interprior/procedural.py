"""A procedural human-object sequence: the 52-body humanoid walks to a box, squats, grasps it and lifts it.

Used by ``interprior demo`` (an embedded default that needs no dataset) and by the benchmarks.  The skeleton is
the InterMimic 52-body humanoid (``omomo.xml`` order) with the β = 0 mean-shape offsets of
``interprior.body_models.skeleton``.  World frame: z up, metres, the walker starts at the origin facing +x.

The motion is built from joint-angle curves (vectorised over frames) plus two constraints that keep it
physically plausible: the root translates so that the stance foot does not slide (no foot skating) and its height
keeps the lowest foot on the floor; the box rests on the floor until the grasp frame and afterwards moves
rigidly with the frame between the wrists.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from interprior.body_models import skeleton as SK
from interprior.geometry import rotations as R
from interprior.reference import schema as S

BODY_NAMES: tuple[str, ...] = SK.INTERMIMIC_BODY_NAMES
PARENTS: np.ndarray = SK.INTERMIMIC_PARENTS.astype(np.int32)
EMBODIMENT_NAME = "smplx_humanoid"
FOOT_CLEARANCE = 0.02  # m, height of the lowest foot point above the floor


def rest_offsets() -> np.ndarray:
    """β = 0 parent-relative offsets (52, 3), metres, z-up humanoid frame (x fwd, y left); row 0 = (0, 0, 0)."""
    off = SK.yup_to_zup(SK.MEAN_SHAPE_OFFSETS["smplh"])[SK.SMPLH_TO_INTERMIMIC]
    off[0] = 0.0
    return off


def embodiment() -> S.Embodiment:
    """The 52-body humanoid as a reference :class:`~interprior.reference.schema.Embodiment`."""
    return S.Embodiment(name=EMBODIMENT_NAME, kind="smplx_humanoid", body_names=list(BODY_NAMES),
                        parents=PARENTS.copy(), rest_offsets=rest_offsets().astype(np.float32),
                        attrs={"skeleton": "mean_shape"})


@dataclass
class WalkLiftConfig:
    """Parameters of the procedural walk-and-lift clip (times in seconds, angles in radians)."""

    fps: float = 30.0
    walk_time: float = 3.0
    bend_time: float = 1.2
    hold_time: float = 0.4
    lift_time: float = 1.4
    step_hz: float = 0.9  # gait cycles per second (two steps per cycle)
    hip_amp: float = 0.45
    knee_amp: float = 1.1
    box_depth: float = 0.30  # m, along the walking direction
    heading: float = 0.0  # rad, walking direction (yaw)
    seed: int = 0


def _index(name: str) -> int:
    return BODY_NAMES.index(name)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def forward_kinematics(root_pos: np.ndarray, local_quat: np.ndarray, offsets: np.ndarray):
    """World body positions (T, 52, 3) m and orientations (T, 52, 4) wxyz from the root position (T, 3), local
    joint rotations (T, 52, 4) wxyz (row 0 = root orientation in world) and rest offsets (52, 3) m."""
    T, B = local_quat.shape[:2]
    pos = np.empty((T, B, 3))
    quat = np.empty((T, B, 4))
    for j in range(B):  # loop over bodies, vectorised over frames
        p = PARENTS[j]
        if p < 0:
            quat[:, j], pos[:, j] = local_quat[:, j], root_pos
        else:
            quat[:, j] = R.quat_mul(quat[:, p], local_quat[:, j])
            pos[:, j] = pos[:, p] + R.quat_rotate(quat[:, p], np.broadcast_to(offsets[j], (T, 3)))
    return pos, quat


def _joint_curves(cfg: WalkLiftConfig, t: np.ndarray) -> tuple[np.ndarray, dict]:
    """Local joint axis-angles (T, 52, 3) in each parent's frame (x fwd, y left, z up at rest), and events."""
    T = t.shape[0]
    aa = np.zeros((T, len(BODY_NAMES), 3))
    t_bend = cfg.walk_time
    t_grasp = t_bend + cfg.bend_time
    t_lift = t_grasp + cfg.hold_time
    walk_env = _smoothstep(t / 0.4) * (1 - _smoothstep((t - (cfg.walk_time - 0.5)) / 0.5))
    bend = _smoothstep((t - t_bend) / cfg.bend_time) * (1 - _smoothstep((t - t_lift) / cfg.lift_time))
    carry = _smoothstep((t - t_lift) / cfg.lift_time)
    reach = np.maximum(bend, carry)
    phase = cfg.step_hz * t  # gait cycles
    hips, knees = _gait(cfg, phase, walk_env)
    for k, (side, shift) in enumerate((("L", 0.0), ("R", 0.5))):
        hip, knee = hips[k], knees[k]
        ph = 2 * np.pi * (phase + shift)
        # squat: hips and knees flex; the ankle keeps the foot level (pitch of the shank undone)
        hip = hip + 1.35 * bend
        knee = knee + 2.0 * bend
        aa[:, _index(f"{side}_Hip"), 1] = -hip
        aa[:, _index(f"{side}_Knee"), 1] = knee
        aa[:, _index(f"{side}_Ankle"), 1] = hip - knee
        sign = 1.0 if side == "L" else -1.0
        swing = -0.35 * np.sin(ph) * walk_env  # arms swing opposite to the legs
        # arms: from the T-pose down to the sides (about x), then flexed forward (about y) to reach the box
        down = -sign * (np.pi / 2 - 0.12 + 0.08 * reach)
        flex = swing + 1.4 * bend + 0.55 * carry
        aa[:, _index(f"{side}_Shoulder")] = _compose(flex, down)
        aa[:, _index(f"{side}_Elbow"), 2] = -sign * (0.25 * walk_env + 0.15 + 1.25 * carry)
    aa[:, _index("Spine"), 1] = 0.6 * bend + 0.05 * carry
    aa[:, _index("Chest"), 1] = 0.35 * bend - 0.1 * carry
    aa[:, _index("Torso"), 1] = 0.05 * walk_env
    aa[:, _index("Pelvis"), 2] = cfg.heading
    events = {"grasp_frame": int(round(t_grasp * cfg.fps)), "lift_frame": int(round(t_lift * cfg.fps)),
              "stance": (np.mod(phase, 1.0) >= 0.5).astype(np.int64)}
    return aa, events


def _gait(cfg: WalkLiftConfig, phase: np.ndarray, env: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sagittal hip and knee flexion (2, T) rad of the left/right leg: stance for gait phase u in [0, 0.5)
    (hip extends at a constant rate, knee straight), swing in [0.5, 1) (knee flexes early and extends before
    touch-down, so the swing foot clears the stance foot)."""
    u = np.mod(phase[None] + np.array([[0.0], [0.5]]), 1.0)
    sw = np.clip((u - 0.5) / 0.5, 0.0, 1.0)
    hip = np.where(u < 0.5, 1 - 4 * u, -1 + 2 * _smoothstep(sw)) * cfg.hip_amp * env  # + = leg forward
    knee = np.where(u < 0.5, 0.0, 2.0 * np.sin(np.pi * sw) * (1 - sw)) * cfg.knee_amp * env + 0.05
    return hip, knee


def _compose(flex: np.ndarray, down: np.ndarray) -> np.ndarray:
    """Axis-angle of R_y(-flex) · R_x(down): abduct first, then flex forward in the parent frame."""
    qy = R.axis_angle_to_quat(np.stack([0 * flex, -flex, 0 * flex], -1))
    qx = R.axis_angle_to_quat(np.stack([down, 0 * down, 0 * down], -1))
    return R.quat_to_axis_angle(R.quat_mul(qy, qx))


def _plant_feet(pos_local: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """Root positions (T, 3) that keep the stance foot fixed in xy and the lowest foot on the floor.

    ``pos_local`` (T, 52, 3) are body positions with the root at the origin (m); ``stance`` (T,) is 0 where the
    left foot bears the weight, 1 for the right (from the gait phase)."""
    feet = pos_local[:, [_index("L_Ankle"), _index("R_Ankle")]]  # (T, 2, 3) the planted points
    foot_low = np.minimum(pos_local[:, [_index("L_Ankle"), _index("R_Ankle")], 2] - 0.06,
                          pos_local[:, [_index("L_Toe"), _index("R_Toe")], 2])  # (T, 2) foot sole heights
    rows = np.arange(pos_local.shape[0])
    d = np.zeros((pos_local.shape[0], 2))
    d[1:] = feet[rows[1:], stance[1:], :2] - feet[rows[:-1], stance[1:], :2]
    root = np.zeros((pos_local.shape[0], 3))
    root[:, :2] = -np.cumsum(d, axis=0)
    root[:, 2] = FOOT_CLEARANCE - foot_low.min(axis=1)
    return root


def box_mesh(size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box centred at the origin: vertices (8, 3) m, faces (12, 3) int32 (outward, counter-clockwise)."""
    import trimesh

    m = trimesh.creation.box(extents=np.asarray(size, dtype=np.float64))
    return m.vertices.astype(np.float32), m.faces.astype(np.int32)


def walk_and_lift(cfg: WalkLiftConfig | None = None, sequence_id: str = "procedural_walk_lift_000"):
    """Generate the clip. Returns ``(sequence, object_mesh, events)`` with events ``grasp_frame``/``lift_frame``."""
    cfg = cfg or WalkLiftConfig()
    total = cfg.walk_time + cfg.bend_time + cfg.hold_time + cfg.lift_time + 0.4
    T = int(round(total * cfg.fps))
    t = np.arange(T) / cfg.fps
    aa, events = _joint_curves(cfg, t)
    local = R.axis_angle_to_quat(aa)
    offsets = rest_offsets()
    pos0, _ = forward_kinematics(np.zeros((T, 3)), local, offsets)
    root = _plant_feet(pos0, events.pop("stance"))
    body_pos, body_quat = forward_kinematics(root, local, offsets)
    lw, rw = body_pos[:, _index("L_Wrist")], body_pos[:, _index("R_Wrist")]
    g = events["grasp_frame"]
    mid = (lw + rw) / 2
    width = float(np.linalg.norm((lw - rw)[g, :2])) - 0.07  # palms on the box sides
    height = float(np.clip(mid[g, 2] + 0.08, 0.2, 0.6))  # hands just below the top edge
    size = np.array([cfg.box_depth, max(width, 0.15), height])
    heading_q = R.yaw_quat(np.full(T, cfg.heading))
    box0 = np.array([mid[g, 0], mid[g, 1], height / 2])
    hand_frame_pos = mid  # box rigidly attached to the wrist-midpoint frame after the grasp
    offset_local = R.quat_rotate_inverse(heading_q[g], box0 - hand_frame_pos[g])
    obj_pos = np.where((np.arange(T) >= g)[:, None], hand_frame_pos + R.quat_rotate(heading_q, offset_local), box0)
    obj_quat = heading_q
    verts, faces = box_mesh(size)
    sha = hashlib.sha256(verts.tobytes() + faces.tobytes()).hexdigest()
    object_id = f"box_{round(size[1] * 100)}x{round(size[2] * 100)}cm_{sha[:6]}"
    mesh = S.ObjectMesh(object_id=object_id, vertices=verts, faces=faces, source="procedural",
                        centering="vertex_centroid", mesh_sha256=sha, attrs={"size": size.astype(np.float32)})
    meta = S.SequenceMeta(dataset="procedural", source_file="interprior.procedural.walk_and_lift",
                          subject="mean_shape", gender="neutral", object_id=object_id, embodiment=EMBODIMENT_NAME,
                          fps=cfg.fps, text="a person walks to a box, picks it up and lifts it", action="lift",
                          split="train", extra={"seed": cfg.seed})
    human = S.human_from_poses(body_pos, body_quat, cfg.fps)
    obj = S.object_from_poses(obj_pos, obj_quat, cfg.fps)
    return S.Sequence(sequence_id, meta, human, obj), mesh, events


def demo_corpus(num_sequences: int = 1, seed: int = 0) -> S.Corpus:
    """A corpus of ``num_sequences`` walk-and-lift clips with varied gait, heading and box (for demos/benchmarks)."""
    rng = np.random.default_rng(seed)
    corpus = S.Corpus(embodiments={EMBODIMENT_NAME: embodiment()}, attrs={"fps": 30.0})
    for i in range(num_sequences):
        cfg = WalkLiftConfig(seed=seed + i) if i == 0 else WalkLiftConfig(
            walk_time=float(rng.uniform(2.0, 6.0)), step_hz=float(rng.uniform(0.8, 1.1)),
            hip_amp=float(rng.uniform(0.35, 0.5)), heading=float(rng.uniform(-np.pi, np.pi)),
            box_depth=float(rng.uniform(0.25, 0.4)), seed=seed + i)
        seq, mesh, _ = walk_and_lift(cfg, sequence_id=f"procedural_walk_lift_{i:03d}")
        corpus.sequences[seq.sequence_id] = seq
        corpus.objects.setdefault(mesh.object_id, mesh)
    return corpus
