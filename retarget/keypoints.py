"""The human -> robot keypoint map: which human body drives which point on the robot, and how hard.

One :class:`Keypoint` row per driven point.  ``human`` lists accepted source body names in priority order
(InterMimic/SMPL-X humanoid names first, then SMPL joint names), so the same table serves 52-body
``smplx_humanoid`` references and 24-joint SMPL ones.  ``robot_body`` + ``offset`` (metres, in that body's frame)
is the robot point.  Weights are per axis group (world xy and z), dimensionless, relative to each other.

The default G1 table follows the cross-method consensus of docs/embodiments.md §3.6 / §6.3: pelvis, hips on
the hip-roll link (GMR), knees, ankle-roll links, toe markers at the front foot spheres' height, torso on the chest,
head at the mid360 lidar (InterMimic's Head key body, §1.4), shoulders on the shoulder-roll link (PHC,
OmniRetarget), elbows, and wrists on the rubber-hand frame (OmniRetarget: wrist_yaw_link + (0.0415, ±0.003, 0)).
Foot keypoints carry little z weight: the floor contact terms of the solver own foot height.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Keypoint:
    """One row of the map.  ``offset`` (3,) m in ``robot_body``'s frame; ``w_xy``/``w_z`` weights."""

    name: str
    human: tuple[str, ...]
    robot_body: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    w_xy: float = 1.0
    w_z: float = 1.0
    parent: str = ""  # keypoint this one hangs from in the bone-direction targets ("" = the root)
    rigid: bool = False  # robot bone is rigid in the parent's robot body: follow the human parent's orientation


#: Sole points of each G1 foot: the bottoms of the 4 collision spheres (r = 5 mm at z = -0.03) of
#: ``*_ankle_roll_link``, i.e. z = -0.035 in that frame (docs/embodiments.md §1.2).  On the floor they sit at z = 0.
G1_SOLE_POINTS = ((-0.05, 0.025, -0.035), (-0.05, -0.025, -0.035), (0.12, 0.03, -0.035), (0.12, -0.03, -0.035))


@dataclass(frozen=True)
class KeypointMap:
    """A robot's keypoint table plus the named points the contact terms use.

    ``feet``: per foot (left, right), the robot body and its sole points (body frame, m) and the human toe/ankle
    bodies whose motion labels stance.  ``hands``: per hand (left, right), the keypoint name used as contact
    point and the human body names whose contact labels mark contact.  ``scale_chains``: keypoint pairs whose
    summed lengths define the skeleton scale (:mod:`interprior.retarget.scaling`).
    """

    robot: str
    keypoints: tuple[Keypoint, ...]
    feet: tuple[tuple[str, tuple[tuple[float, float, float], ...], tuple[str, ...]], ...]
    hands: tuple[tuple[str, tuple[str, ...]], ...]
    scale_chains: tuple[tuple[str, str], ...]
    robot_height: float = 1.32  # m, standing height used by the "height" scaling rule (OmniRetarget)
    extra: dict = field(default_factory=dict)

    @property
    def parents(self) -> np.ndarray:
        """(K,) index of each keypoint's parent keypoint, -1 for the root; parents precede children."""
        idx = {k.name: i for i, k in enumerate(self.keypoints)}
        out = np.array([idx[k.parent] if k.parent else -1 for k in self.keypoints], dtype=np.int64)
        if np.any(out >= np.arange(len(out))):
            raise ValueError(f"keypoint map {self.robot!r}: parents must precede their children")
        return out

    @property
    def rigid(self) -> np.ndarray:
        return np.array([k.rigid for k in self.keypoints], dtype=bool)

    @property
    def names(self) -> list[str]:
        return [k.name for k in self.keypoints]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def resolve_human(self, body_names: list[str], path: str = "<sequence>") -> np.ndarray:
        """Indices (K,) of each keypoint's human body in ``body_names``; raises naming the missing one."""
        from interprior.errors import InputError

        lookup = {n: i for i, n in enumerate(body_names)}
        out = []
        for k in self.keypoints:
            hit = next((lookup[h] for h in k.human if h in lookup), None)
            if hit is None:
                raise InputError(path, "human/body_names", f"no body for keypoint {k.name!r} (tried {k.human})")
            out.append(hit)
        return np.asarray(out, dtype=np.int64)


def _lr(side: str, il: str, smpl: str) -> tuple[str, ...]:
    s = "L" if side == "left" else "R"
    return (f"{s}_{il}", f"{side}_{smpl}")


def _hand_bodies(s: str, side: str) -> tuple[str, ...]:
    """Human bodies whose contact labels count as hand contact: wrist and the 15 finger bodies."""
    fingers = tuple(f"{s}_{f}{k}" for f in ("Index", "Middle", "Pinky", "Ring", "Thumb") for k in (1, 2, 3))
    return (f"{s}_Wrist", *fingers, f"{side}_wrist", f"{side}_hand")


def _g1_keypoints() -> tuple[Keypoint, ...]:
    rows = [Keypoint("pelvis", ("Pelvis", "pelvis"), "pelvis", w_xy=2.0, w_z=2.0)]
    for side in ("left", "right"):
        rows += [
            Keypoint(f"{side}_hip", _lr(side, "Hip", "hip"), f"{side}_hip_roll_link", w_xy=0.5, w_z=0.5,
                     parent="pelvis", rigid=True),
            Keypoint(f"{side}_knee", _lr(side, "Knee", "knee"), f"{side}_knee_link", parent=f"{side}_hip"),
            Keypoint(f"{side}_ankle", _lr(side, "Ankle", "ankle"), f"{side}_ankle_roll_link", w_z=0.2,
                     parent=f"{side}_knee"),
            Keypoint(f"{side}_toe", _lr(side, "Toe", "foot"), f"{side}_ankle_roll_link", (0.12, 0.0, -0.03),
                     w_z=0.1, parent=f"{side}_ankle", rigid=True),
        ]  # fmt: skip
    rows += [
        Keypoint("torso", ("Chest", "spine3"), "torso_link", (0.0, 0.0, 0.20), w_xy=0.5, w_z=0.5,
                 parent="pelvis"),
        Keypoint("head", ("Head", "head"), "torso_link", (0.0, 0.0, 0.42), w_xy=0.5, w_z=0.5, parent="torso", rigid=True),
    ]
    for side, sy in (("left", 1.0), ("right", -1.0)):
        rows += [
            Keypoint(f"{side}_shoulder", _lr(side, "Shoulder", "shoulder"), f"{side}_shoulder_roll_link",
                     w_xy=0.5, w_z=0.5, parent="torso", rigid=True),
            Keypoint(f"{side}_elbow", _lr(side, "Elbow", "elbow"), f"{side}_elbow_link", parent=f"{side}_shoulder"),
            Keypoint(f"{side}_wrist", _lr(side, "Wrist", "wrist"), f"{side}_wrist_yaw_link",
                     (0.0415, 0.003 * sy, 0.0), w_xy=1.5, w_z=1.5, parent=f"{side}_elbow"),
        ]  # fmt: skip
    return tuple(rows)


G1_KEYPOINTS = KeypointMap(
    robot="g1",
    keypoints=_g1_keypoints(),
    feet=(
        ("left_ankle_roll_link", G1_SOLE_POINTS, ("L_Toe", "left_foot", "L_Ankle", "left_ankle")),
        ("right_ankle_roll_link", G1_SOLE_POINTS, ("R_Toe", "right_foot", "R_Ankle", "right_ankle")),
    ),
    hands=(("left_wrist", _hand_bodies("L", "left")), ("right_wrist", _hand_bodies("R", "right"))),
    scale_chains=(
        ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
        ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
        ("pelvis", "torso"), ("torso", "head"),
    ),  # fmt: skip
)

_MAPS = {"g1": G1_KEYPOINTS}


def keypoint_map(robot: str) -> KeypointMap:
    """The default keypoint map of ``robot`` (``"g1"``)."""
    try:
        return _MAPS[robot]
    except KeyError:
        raise KeyError(f"no keypoint map for robot {robot!r}; known: {sorted(_MAPS)}") from None
