"""Unitree G1 (29 DoF, ``g1_29dof_rev_1_0``): every published number the built-in model is made from, in one place.

Sources (cited per block):
* [menagerie] ``google-deepmind/mujoco_menagerie: unitree_g1/g1.xml`` @71f066ad (BSD-3-Clause, © Unitree Robotics):
  body frames (pos, wxyz quat in the parent frame), joint axes and ranges, torque limits (``actuatorfrcrange``),
  inertials (mass, CoM, principal-axes quat, diagonal inertia; the fixed head/logo are merged into ``torso_link``
  and the rubber hands into ``*_wrist_yaw_link`` there), the foot contact spheres and shoulder cylinders, the
  joint friction loss.
* [urdf] ``unitreerobotics/unitree_ros: robots/g1_description/g1_29dof_rev_1_0.urdf``: velocity limits and the
  9 fixed links (offsets in embodiments.md §1.4).
* [mjlab] ``mujocolab/mjlab: src/mjlab/asset_zoo/robots/unitree_g1/g1_constants.py``: rotor inertias and the
  two-stage planetary gear ratios of Unitree's motors, and the PD recipe (natural frequency 10 Hz, ζ = 2).
* [fit] collision primitives sized here to the bounding extents of Unitree's collision meshes (menagerie
  ``unitree_g1/assets/*.STL``); they are approximations, not published figures.

Units: metres, radians, kg, kg·m², N·m, rad/s; quaternions wxyz.  Frames: each link's ``pos``/``quat`` is its
frame in the parent link's frame (the joint sits at the link origin); inertials are in the link frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from interprior.embodiments.pd import pd_from_natural_frequency

# ------------------------------------------------------------------------------------------ motors [mjlab]


@dataclass(frozen=True)
class Motor:
    """One Unitree actuator class. ``rotor_inertias``/``gears`` describe a two-stage planetary gearbox
    (stage 0 = rotor, ratio 1); ``count`` > 1 for joints driven through a linkage by several motors."""

    rotor_inertias: tuple[float, float, float]  # kg·m²
    gears: tuple[float, float, float]
    effort_limit: float  # N·m at the joint (menagerie actuatorfrcrange)
    velocity_limit: float  # rad/s at the joint ([urdf] <limit velocity>)
    count: int = 1

    @property
    def armature(self) -> float:
        """Reflected rotor inertia at the joint, kg·m² (mjlab ``reflected_inertia_from_two_stage_planetary``):
        ``I0·(g1·g2)² + I1·g2² + I2``, times ``count``."""
        (i0, i1, i2), (g0, g1, g2) = self.rotor_inertias, self.gears
        assert g0 == 1
        return self.count * (i0 * (g1 * g2) ** 2 + i1 * g2**2 + i2)


_ROTOR_5020 = (0.139e-4, 0.017e-4, 0.169e-4)
_GEARS_5020 = (1.0, 1 + 46 / 18, 1 + 56 / 16)
MOTORS: dict[str, Motor] = {
    "7520_14": Motor((0.489e-4, 0.098e-4, 0.533e-4), (1.0, 4.5, 1 + 48 / 22), 88.0, 32.0),
    "7520_22": Motor((0.489e-4, 0.109e-4, 0.738e-4), (1.0, 4.5, 5.0), 139.0, 20.0),
    "5020": Motor(_ROTOR_5020, _GEARS_5020, 25.0, 37.0),
    "4010": Motor((0.068e-4, 0.0, 0.0), (1.0, 5.0, 5.0), 5.0, 22.0),
    # Ankles and waist roll/pitch: a 4-bar linkage driven by two 5020 motors.  Torque 2 × 25 = 50 N·m as in
    # menagerie/mjlab; the URDF's <limit> says effort 35, velocity 30 — we keep its velocity (30 rad/s).
    "2x5020": Motor(_ROTOR_5020, _GEARS_5020, 50.0, 30.0, count=2),
}

NATURAL_FREQUENCY_HZ = 10.0  # [mjlab] closed-loop joint bandwidth
DAMPING_RATIO = 2.0  # [mjlab] over-damped
ACTION_SCALE_FRACTION = 0.25  # [mjlab] G1_ACTION_SCALE = 0.25·effort/kp
JOINT_FRICTIONLOSS = 0.3  # N·m, [menagerie] default class g1


def motor_gains(motor: Motor) -> tuple[float, float]:
    """(kp N·m/rad, kd N·m·s/rad) of a motor class from its armature: kp = I·ω², kd = 2ζ·I·ω."""
    return pd_from_natural_frequency(motor.armature, NATURAL_FREQUENCY_HZ, DAMPING_RATIO)


# ------------------------------------------------------------------------------------- links [menagerie]


@dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    joint: str | None  # hinge at the link origin (None: the free-floating pelvis)
    axis: tuple[float, float, float]
    range: tuple[float, float]
    motor: str | None
    mass: float
    com: tuple[float, float, float]
    inertia_quat: tuple[float, float, float, float]
    diag_inertia: tuple[float, float, float]


_I = (1.0, 0.0, 0.0, 0.0)
_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_HIP_ROLL_Q = (0.996179, 0.0, -0.0873386, 0.0)  # pitch −0.1749 rad about y
_KNEE_Q = (0.996179, 0.0, 0.0873386, 0.0)  # pitch +0.1749 rad

PELVIS_HEIGHT = 0.793  # m, [menagerie] pelvis pos z at qpos0 (feet spheres 1.1 mm above z = 0)

# fmt: off
LINKS: tuple[Link, ...] = (
    Link("pelvis", None, (0, 0, PELVIS_HEIGHT), _I, None, _Z, (0, 0), None,
         3.813, (0, 0, -0.07605), (1, 0, -0.000399148, 0), (0.010549, 0.0093089, 0.0079184)),
    # ---- left leg
    Link("left_hip_pitch_link", "pelvis", (0, 0.064452, -0.1027), _I, "left_hip_pitch_joint", _Y,
         (-2.5307, 2.8798), "7520_14", 1.35, (0.002741, 0.047791, -0.02606),
         (0.954862, 0.293964, 0.0302556, 0.030122), (0.00181517, 0.00153422, 0.00116212)),
    Link("left_hip_roll_link", "left_hip_pitch_link", (0, 0.052, -0.030465), _HIP_ROLL_Q, "left_hip_roll_joint", _X,
         (-0.5236, 2.9671), "7520_22", 1.52, (0.029812, -0.001045, -0.087934),
         (0.977808, -1.97119e-05, 0.205576, -0.0403793), (0.00254986, 0.00241169, 0.00148755)),
    Link("left_hip_yaw_link", "left_hip_roll_link", (0.025001, 0, -0.12412), _I, "left_hip_yaw_joint", _Z,
         (-2.7576, 2.7576), "7520_14", 1.702, (-0.057709, -0.010981, -0.15078),
         (0.600598, 0.15832, 0.223482, 0.751181), (0.00776166, 0.00717575, 0.00160139)),
    Link("left_knee_link", "left_hip_yaw_link", (-0.078273, 0.0021489, -0.17734), _KNEE_Q, "left_knee_joint", _Y,
         (-0.087267, 2.8798), "7520_22", 1.932, (0.005457, 0.003964, -0.12074),
         (0.923418, -0.0327699, 0.0158246, 0.382067), (0.0113804, 0.0112778, 0.00146458)),
    Link("left_ankle_pitch_link", "left_knee_link", (0, -9.4445e-05, -0.30001), _I, "left_ankle_pitch_joint", _Y,
         (-0.87267, 0.5236), "2x5020", 0.074, (-0.007269, 0, 0.011137),
         (0.603053, 0.369225, 0.369225, 0.603053), (1.89e-05, 1.40805e-05, 6.9195e-06)),
    Link("left_ankle_roll_link", "left_ankle_pitch_link", (0, 0, -0.017558), _I, "left_ankle_roll_joint", _X,
         (-0.2618, 0.2618), "2x5020", 0.608, (0.026505, 0, -0.016425),
         (-0.000481092, 0.728482, -0.000618967, 0.685065), (0.00167218, 0.0016161, 0.000217621)),
    # ---- right leg
    Link("right_hip_pitch_link", "pelvis", (0, -0.064452, -0.1027), _I, "right_hip_pitch_joint", _Y,
         (-2.5307, 2.8798), "7520_14", 1.35, (0.002741, -0.047791, -0.02606),
         (0.954862, -0.293964, 0.0302556, -0.030122), (0.00181517, 0.00153422, 0.00116212)),
    Link("right_hip_roll_link", "right_hip_pitch_link", (0, -0.052, -0.030465), _HIP_ROLL_Q, "right_hip_roll_joint",
         _X, (-2.9671, 0.5236), "7520_22", 1.52, (0.029812, 0.001045, -0.087934),
         (0.977808, 1.97119e-05, 0.205576, 0.0403793), (0.00254986, 0.00241169, 0.00148755)),
    Link("right_hip_yaw_link", "right_hip_roll_link", (0.025001, 0, -0.12412), _I, "right_hip_yaw_joint", _Z,
         (-2.7576, 2.7576), "7520_14", 1.702, (-0.057709, 0.010981, -0.15078),
         (0.751181, 0.223482, 0.15832, 0.600598), (0.00776166, 0.00717575, 0.00160139)),
    Link("right_knee_link", "right_hip_yaw_link", (-0.078273, -0.0021489, -0.17734), _KNEE_Q, "right_knee_joint", _Y,
         (-0.087267, 2.8798), "7520_22", 1.932, (0.005457, -0.003964, -0.12074),
         (0.923439, 0.0345276, 0.0116333, -0.382012), (0.011374, 0.0112843, 0.00146452)),
    Link("right_ankle_pitch_link", "right_knee_link", (0, 9.4445e-05, -0.30001), _I, "right_ankle_pitch_joint", _Y,
         (-0.87267, 0.5236), "2x5020", 0.074, (-0.007269, 0, 0.011137),
         (0.603053, 0.369225, 0.369225, 0.603053), (1.89e-05, 1.40805e-05, 6.9195e-06)),
    Link("right_ankle_roll_link", "right_ankle_pitch_link", (0, 0, -0.017558), _I, "right_ankle_roll_joint", _X,
         (-0.2618, 0.2618), "2x5020", 0.608, (0.026505, 0, -0.016425),
         (0.000481092, 0.728482, 0.000618967, 0.685065), (0.00167218, 0.0016161, 0.000217621)),
    # ---- waist and torso (torso mass includes the merged head and logo)
    Link("waist_yaw_link", "pelvis", (0, 0, 0), _I, "waist_yaw_joint", _Z, (-2.618, 2.618), "7520_14",
         0.214, (0.003494, 0.000233, 0.018034), (0.289697, 0.591001, -0.337795, 0.672821),
         (0.000163531, 0.000107714, 0.000102205)),
    Link("waist_roll_link", "waist_yaw_link", (-0.0039635, 0, 0.044), _I, "waist_roll_joint", _X, (-0.52, 0.52),
         "2x5020", 0.086, (0, 2.3e-05, 0), (0.5, 0.5, -0.5, 0.5), (8.245e-06, 7.079e-06, 6.339e-06)),
    Link("torso_link", "waist_roll_link", (0, 0, 0), _I, "waist_pitch_joint", _Y, (-0.52, 0.52), "2x5020",
         7.818, (0.00203158, 0.000339683, 0.184568), (0.999803, -6.03319e-05, 0.0198256, 0.00131986),
         (0.121847, 0.109825, 0.0273735)),
    # ---- left arm (wrist-yaw mass includes the rubber hand)
    Link("left_shoulder_pitch_link", "torso_link", (0.0039563, 0.10022, 0.24778),
         (0.990264, 0.139201, 1.38722e-05, -9.86868e-05), "left_shoulder_pitch_joint", _Y, (-3.0892, 2.6704), "5020",
         0.718, (0, 0.035892, -0.011628), (0.654152, 0.0130458, -0.326267, 0.68225),
         (0.000465864, 0.000432842, 0.000406394)),
    Link("left_shoulder_roll_link", "left_shoulder_pitch_link", (0, 0.038, -0.013831), (0.990268, -0.139172, 0, 0),
         "left_shoulder_roll_joint", _X, (-1.5882, 2.2515), "5020", 0.643, (-0.000227, 0.00727, -0.063243),
         (0.701256, -0.0196223, -0.00710317, 0.712604), (0.000691311, 0.000618011, 0.000388977)),
    Link("left_shoulder_yaw_link", "left_shoulder_roll_link", (0, 0.00624, -0.1032), _I, "left_shoulder_yaw_joint",
         _Z, (-2.618, 2.618), "5020", 0.734, (0.010773, -0.002949, -0.072009),
         (0.716879, -0.0964829, -0.0679942, 0.687134), (0.00106187, 0.00103217, 0.000400661)),
    Link("left_elbow_link", "left_shoulder_yaw_link", (0.015783, 0, -0.080518), _I, "left_elbow_joint", _Y,
         (-1.0472, 2.0944), "5020", 0.6, (0.064956, 0.004454, -0.010062),
         (0.541765, 0.636132, 0.388821, 0.388129), (0.000443035, 0.000421612, 0.000259353)),
    Link("left_wrist_roll_link", "left_elbow_link", (0.1, 0.00188791, -0.01), _I, "left_wrist_roll_joint", _X,
         (-1.97222, 1.97222), "5020", 0.085445, (0.0171394, 0.000537591, 4.8864e-07),
         (0.575338, 0.411667, -0.574906, 0.411094), (5.48211e-05, 4.96646e-05, 3.57798e-05)),
    Link("left_wrist_pitch_link", "left_wrist_roll_link", (0.038, 0, 0), _I, "left_wrist_pitch_joint", _Y,
         (-1.61443, 1.61443), "4010", 0.48405, (0.0229999, -0.00111685, -0.00111658),
         (0.249998, 0.661363, 0.293036, 0.643608), (0.000430353, 0.000429873, 0.000164648)),
    Link("left_wrist_yaw_link", "left_wrist_pitch_link", (0.046, 0, 0), _I, "left_wrist_yaw_joint", _Z,
         (-1.61443, 1.61443), "4010", 0.254576, (0.0708244, 0.000191745, 0.00161742),
         (0.510571, 0.526295, 0.468078, 0.493188), (0.000646113, 0.000559993, 0.000147566)),
    # ---- right arm
    Link("right_shoulder_pitch_link", "torso_link", (0.0039563, -0.10021, 0.24778),
         (0.990264, -0.139201, 1.38722e-05, 9.86868e-05), "right_shoulder_pitch_joint", _Y, (-3.0892, 2.6704), "5020",
         0.718, (0, -0.035892, -0.011628), (0.68225, -0.326267, 0.0130458, 0.654152),
         (0.000465864, 0.000432842, 0.000406394)),
    Link("right_shoulder_roll_link", "right_shoulder_pitch_link", (0, -0.038, -0.013831), (0.990268, 0.139172, 0, 0),
         "right_shoulder_roll_joint", _X, (-2.2515, 1.5882), "5020", 0.643, (-0.000227, -0.00727, -0.063243),
         (0.712604, -0.00710317, -0.0196223, 0.701256), (0.000691311, 0.000618011, 0.000388977)),
    Link("right_shoulder_yaw_link", "right_shoulder_roll_link", (0, -0.00624, -0.1032), _I,
         "right_shoulder_yaw_joint", _Z, (-2.618, 2.618), "5020", 0.734, (0.010773, 0.002949, -0.072009),
         (0.687134, -0.0679942, -0.0964829, 0.716879), (0.00106187, 0.00103217, 0.000400661)),
    Link("right_elbow_link", "right_shoulder_yaw_link", (0.015783, 0, -0.080518), _I, "right_elbow_joint", _Y,
         (-1.0472, 2.0944), "5020", 0.6, (0.064956, -0.004454, -0.010062),
         (0.388129, 0.388821, 0.636132, 0.541765), (0.000443035, 0.000421612, 0.000259353)),
    Link("right_wrist_roll_link", "right_elbow_link", (0.1, -0.00188791, -0.01), _I, "right_wrist_roll_joint", _X,
         (-1.97222, 1.97222), "5020", 0.085445, (0.0171394, -0.000537591, 4.8864e-07),
         (0.411667, 0.575338, -0.411094, 0.574906), (5.48211e-05, 4.96646e-05, 3.57798e-05)),
    Link("right_wrist_pitch_link", "right_wrist_roll_link", (0.038, 0, 0), _I, "right_wrist_pitch_joint", _Y,
         (-1.61443, 1.61443), "4010", 0.48405, (0.0229999, 0.00111685, -0.00111658),
         (0.643608, 0.293036, 0.661363, 0.249998), (0.000430353, 0.000429873, 0.000164648)),
    Link("right_wrist_yaw_link", "right_wrist_pitch_link", (0.046, 0, 0), _I, "right_wrist_yaw_joint", _Z,
         (-1.61443, 1.61443), "4010", 0.254576, (0.0708244, -0.000191745, 0.00161742),
         (0.493188, 0.468078, 0.526295, 0.510571), (0.000646113, 0.000559993, 0.000147566)),
)
# fmt: on

# --------------------------------------------------------------------------- fixed links [urdf] (39 bodies)


@dataclass(frozen=True)
class FixedLink:
    """A massless marker body welded to ``parent`` (its mass is already merged into the parent above)."""

    name: str
    parent: str
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]  # URDF fixed-axis roll-pitch-yaw, rad

    @property
    def quat(self) -> tuple[float, float, float, float]:
        """wxyz of R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
        r, p, y = (0.5 * a for a in self.rpy)
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)  # fmt: skip


# In URDF joint-declaration order (imu_in_pelvis is declared after the torso's children).
FIXED_LINKS: tuple[FixedLink, ...] = (
    FixedLink("pelvis_contour_link", "pelvis", (0, 0, 0), (0, 0, 0)),
    FixedLink("logo_link", "torso_link", (0.0039635, 0, -0.044), (0, 0, 0)),
    FixedLink("head_link", "torso_link", (0.0039635, 0, -0.044), (0, 0, 0)),
    FixedLink("imu_in_torso", "torso_link", (-0.03959, -0.00224, 0.14792), (0, 0, 0)),
    FixedLink("imu_in_pelvis", "pelvis", (0.04525, 0, -0.08339), (0, 0, 0)),
    FixedLink("d435_link", "torso_link", (0.0576235, 0.01753, 0.42987), (0, 0.8307767239493009, 0)),
    FixedLink("mid360_link", "torso_link", (0.0002835, 0.00003, 0.41618), (0, 0.04014257279586953, 0)),
    FixedLink("left_rubber_hand", "left_wrist_yaw_link", (0.0415, 0.003, 0), (0, 0, 0)),
    FixedLink("right_rubber_hand", "right_wrist_yaw_link", (0.0415, -0.003, 0), (0, 0, 0)),
)

# ------------------------------------------------------------------------------- collision primitives [fit]


@dataclass(frozen=True)
class Primitive:
    """A collision geom in its link's frame: ``capsule``/``cylinder`` (size = (radius,) from ``fromto`` or
    (radius, half-length) at pos/quat), ``box`` (half-extents at pos), ``sphere`` (radius at pos)."""

    body: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = _I
    fromto: tuple[float, ...] | None = None
    foot: bool = False


def _mirror(p: Primitive) -> Primitive:
    """The right-side twin of a left-side primitive (reflect y)."""
    body = p.body.replace("left_", "right_")
    pos = (p.pos[0], -p.pos[1], p.pos[2])
    quat = (p.quat[0], -p.quat[1], p.quat[2], -p.quat[3])
    ft = None if p.fromto is None else (p.fromto[0], -p.fromto[1], p.fromto[2], p.fromto[3], -p.fromto[4], p.fromto[5])
    return Primitive(body, p.kind, p.size, pos, quat, ft, p.foot)


FOOT_SPHERE_RADIUS = 0.005  # m, [menagerie] class "foot"
FOOT_FRICTION = 0.6  # [menagerie] class "foot"
FOOT_SPHERES = ((-0.05, 0.025, -0.03), (-0.05, -0.025, -0.03), (0.12, 0.03, -0.03), (0.12, -0.03, -0.03))

# fmt: off
_LEFT_PRIMITIVES = (
    Primitive("left_hip_pitch_link", "capsule", (0.045,), fromto=(0, 0.03, -0.02, 0, 0.06, -0.03)),
    Primitive("left_hip_roll_link", "capsule", (0.045,), fromto=(0.025, 0, -0.085, 0.035, 0, -0.01)),
    Primitive("left_hip_yaw_link", "capsule", (0.05,), fromto=(-0.005, 0, -0.04, -0.065, 0, -0.175)),
    Primitive("left_knee_link", "capsule", (0.045,), fromto=(0.007, 0, -0.01, 0.005, 0, -0.265)),
    *(Primitive("left_ankle_roll_link", "sphere", (FOOT_SPHERE_RADIUS,), pos=p, foot=True) for p in FOOT_SPHERES),
    # [menagerie] shoulder cylinders (published primitives)
    Primitive("left_shoulder_pitch_link", "cylinder", (0.03, 0.025), pos=(0, 0.04, -0.01),
              quat=(0.707107, 0, 0.707107, 0)),
    Primitive("left_shoulder_roll_link", "cylinder", (0.03, 0.015), pos=(-0.004, 0.006, -0.053)),
    Primitive("left_shoulder_yaw_link", "capsule", (0.035,), fromto=(0.005, 0, -0.015, 0.01, 0, -0.075)),
    Primitive("left_elbow_link", "capsule", (0.03,), fromto=(0.01, 0, -0.005, 0.075, 0, -0.01)),
    Primitive("left_wrist_roll_link", "capsule", (0.028,), fromto=(0.015, 0, 0, 0.035, 0, 0)),
    Primitive("left_wrist_pitch_link", "capsule", (0.028,), fromto=(0.005, 0, 0, 0.04, 0, 0)),
    # the rubber hand is visual-only in menagerie; a box lets the hand touch objects.
    Primitive("left_wrist_yaw_link", "box", (0.055, 0.025, 0.04), pos=(0.1, 0.0, 0.005)),
)
COLLISION_PRIMITIVES: tuple[Primitive, ...] = (
    Primitive("pelvis", "box", (0.06, 0.068, 0.062), pos=(0.0015, 0, -0.09)),
    Primitive("torso_link", "box", (0.07, 0.09, 0.15), pos=(0.0085, 0, 0.15)),
    Primitive("torso_link", "capsule", (0.075,), fromto=(0.008, 0, 0.36, 0.008, 0, 0.41)),  # head
    *_LEFT_PRIMITIVES,
    *(_mirror(p) for p in _LEFT_PRIMITIVES),
)
# fmt: on

# ------------------------------------------------------------------------------------------ named bodies
# InterMimic's G1 keyBodies and the SMPL-X humanoid body each tracks (omomo_g1_29dof_with_hand.yaml keyIndex,
# embodiments.md §3.5), without the dexterous-hand fingertips; mid360_link needs the 39-body variant.
INTERMIMIC_KEY_BODY_MAP: dict[str, str] = {
    "Pelvis": "pelvis", "L_Hip": "left_hip_yaw_link", "L_Knee": "left_knee_link", "L_Ankle": "left_ankle_roll_link",
    "R_Hip": "right_hip_yaw_link", "R_Knee": "right_knee_link", "R_Ankle": "right_ankle_roll_link",
    "Torso": "torso_link", "Head": "mid360_link", "L_Shoulder": "left_shoulder_yaw_link",
    "L_Elbow": "left_elbow_link", "L_Wrist": "left_wrist_yaw_link", "R_Shoulder": "right_shoulder_yaw_link",
    "R_Elbow": "right_elbow_link", "R_Wrist": "right_wrist_yaw_link",
}  # fmt: skip
KEY_BODIES_39 = tuple(INTERMIMIC_KEY_BODY_MAP.values())
KEY_BODIES_29 = tuple(b for b in KEY_BODIES_39 if b != "mid360_link")
HAND_BODIES = ("left_wrist_yaw_link", "right_wrist_yaw_link")  # carry the hand collision boxes (also in g1_39,
# whose *_rubber_hand bodies are geometry-free markers at the palm)
FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
CONTACT_BODIES = (
    "pelvis", "torso_link", "left_elbow_link", "left_wrist_yaw_link", "right_elbow_link", "right_wrist_yaw_link",
    "left_knee_link", "right_knee_link", "left_ankle_roll_link", "right_ankle_roll_link",
)  # fmt: skip

# ------------------------------------------------------------------------------------------ keyframes [menagerie]
STAND_ROOT_HEIGHT = 0.79
STAND_JOINT_POS = {
    "left_shoulder_pitch_joint": 0.2, "left_shoulder_roll_joint": 0.2, "left_elbow_joint": 1.28,
    "right_shoulder_pitch_joint": 0.2, "right_shoulder_roll_joint": -0.2, "right_elbow_joint": 1.28,
}  # fmt: skip

JOINT_NAMES: tuple[str, ...] = tuple(link.joint for link in LINKS if link.joint is not None)
BODY_NAMES_29: tuple[str, ...] = tuple(link.name for link in LINKS)


def _urdf_dfs_order() -> tuple[str, ...]:
    """The 39 bodies in depth-first order of the URDF tree, children in URDF joint-declaration order: the order
    Isaac Gym reports for ``g1_29dof_rev_1_0.urdf`` without fixed-joint collapse [inferred, embodiments.md §1.4].
    Declaration order: the articulated chain (pelvis's fixed contour link first, then legs, waist, torso); the
    torso's fixed links before the arms; ``imu_in_pelvis`` after the torso's fixed links; each rubber hand after
    its wrist."""
    declared = ["pelvis", "pelvis_contour_link"]
    for link in LINKS[1:]:
        declared.append(link.name)
        if link.name == "torso_link":
            declared += ["logo_link", "head_link", "imu_in_torso", "imu_in_pelvis", "d435_link", "mid360_link"]
        if link.name.endswith("wrist_yaw_link"):
            declared.append(link.name.replace("wrist_yaw_link", "rubber_hand"))
    parent = {link.name: link.parent for link in LINKS} | {f.name: f.parent for f in FIXED_LINKS}
    children: dict[str | None, list[str]] = {}
    for name in declared:
        children.setdefault(parent[name], []).append(name)
    order: list[str] = []

    def visit(name: str) -> None:
        order.append(name)
        for c in children.get(name, []):
            visit(c)

    visit("pelvis")
    return tuple(order)


BODY_NAMES_39: tuple[str, ...] = _urdf_dfs_order()
TOTAL_MASS = sum(link.mass for link in LINKS)  # 33.341 kg
