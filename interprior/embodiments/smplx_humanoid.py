"""The simulated SMPL-X humanoid: InterMimic's 52 bodies (``omomo.xml`` order), built with ``mujoco.MjSpec``.

* Tree and body order: :mod:`interprior.body_models.skeleton` (``INTERMIMIC_BODY_NAMES``/``INTERMIMIC_PARENTS``).
* Skeleton: the rest joints of the given betas (needs the licensed SMPL-X files, via ``BodyModel``) or the β = 0
  mean shape; body frames are z-up (x forward, y left) and world-aligned at qpos0, so each body's ``pos`` is
  ``J_child − J_parent`` in the z-up frame.  The pelvis starts at the height that puts the soles on z = 0.
* Joints: a free root and 3 hinges per other body, ``<Body>_x/_y/_z`` about the body's x, y, z axes (intrinsic XYZ
  Euler angles, embodiments.md §2.5), with InterMimic's ranges.
* Collision: one primitive per body (:mod:`interprior.embodiments.humanoid_shape`), sized from the body model's
  vertices when model files exist and from anthropometric defaults otherwise; body-pair contacts that already
  overlap in the rest pose are excluded.
* Actuation: 153 position actuators from the named :class:`HumanoidPDTable` (joint stiffness/damping stay 0).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from interprior.body_models import skeleton as SK
from interprior.embodiments import humanoid_shape as HS
from interprior.embodiments.pd import PDConfig, apply_pd

BODY_NAMES: tuple[str, ...] = SK.INTERMIMIC_BODY_NAMES
PARENTS: np.ndarray = SK.INTERMIMIC_PARENTS.astype(np.int32)
DOF_NAMES: tuple[str, ...] = tuple(f"{b}_{ax}" for b in BODY_NAMES[1:] for ax in "xyz")
TIMESTEP = 1.0 / 120.0  # s: InterMimic's 1/60 s physics step with 2 substeps (embodiments.md §1.6)

# ------------------------------------------------------------------------------------------ gains


@dataclass(frozen=True)
class GainGroup:
    kp: float  # N·m/rad
    kd: float  # N·m·s/rad
    effort_limit: float  # N·m


@dataclass(frozen=True)
class HumanoidPDTable:
    """Named PD groups.  kp/kd: InterMimic ``omomo.xml`` stiffness/damping, which Isaac Gym reads as PD drive gains
    (embodiments.md §2.5); armature 0.02 kg·m² on every hinge (same file).  Effort limits are our choice (InterMimic
    sets none): about the peak torques reported for the human joints (hip/knee ~250–300 N·m, shoulder ~100 N·m,
    elbow ~80 N·m, wrist ~20 N·m), rounded up."""

    legs: GainGroup = GainGroup(800.0, 80.0, 300.0)  # L/R Hip, Knee, Ankle
    spine: GainGroup = GainGroup(1000.0, 100.0, 300.0)  # Torso, Spine, Chest
    upper: GainGroup = GainGroup(500.0, 50.0, 150.0)  # L/R Toe, Neck, Head, L/R Thorax, Shoulder, Elbow
    wrist: GainGroup = GainGroup(300.0, 30.0, 50.0)  # L/R Wrist
    fingers: GainGroup = GainGroup(100.0, 10.0, 10.0)  # the 30 finger bodies
    armature: float = 0.02

    def group_of(self, body: str) -> GainGroup:
        base = body[2:] if body[:2] in ("L_", "R_") else body
        if base in ("Hip", "Knee", "Ankle"):
            return self.legs
        if base in ("Torso", "Spine", "Chest"):
            return self.spine
        if base == "Wrist":
            return self.wrist
        if base[:-1] in ("Index", "Middle", "Pinky", "Ring", "Thumb"):
            return self.fingers
        return self.upper

    def to_pd_config(self) -> PDConfig:
        groups = [self.group_of(name.rsplit("_", 1)[0]) for name in DOF_NAMES]
        n = len(DOF_NAMES)
        return PDConfig(
            names=DOF_NAMES, kp=np.array([g.kp for g in groups]), kd=np.array([g.kd for g in groups]),
            armature=np.full(n, self.armature), effort_limit=np.array([g.effort_limit for g in groups]),
            velocity_limit=np.full(n, np.nan),
        )  # fmt: skip


# ------------------------------------------------------------------------------------------ joint ranges
_FINGER_WIDE, _FINGER_NARROW, _TIP_CURL = 55.625, 5.625, 90.0  # degrees, InterMimic omomo.xml


def hinge_ranges_deg(body: str) -> np.ndarray:
    """(3, 2) degree ranges of the body's x, y, z hinges (InterMimic ``omomo.xml``, embodiments.md §2.5): body
    hinges ±180°; fingers curl about x (±55.6° at segments 1–2, [−90°, 5.6°] left / [−5.6°, 90°] right at
    segment 3), ±5.6° about y and z; Thumb1 ±55.6° on all axes, Thumb2 ±5.6°."""
    base = body[2:]
    if base[:-1] not in ("Index", "Middle", "Pinky", "Ring", "Thumb"):
        return np.array([[-180.0, 180.0]] * 3)
    narrow = [-_FINGER_NARROW, _FINGER_NARROW]
    seg = base[-1]
    if base == "Thumb1":
        return np.array([[-_FINGER_WIDE, _FINGER_WIDE]] * 3)
    if base == "Thumb2":
        return np.array([narrow] * 3)
    if seg == "3":
        curl = [-_TIP_CURL, _FINGER_NARROW] if body.startswith("L_") else [-_FINGER_NARROW, _TIP_CURL]
        return np.array([curl, narrow, narrow])
    return np.array([[-_FINGER_WIDE, _FINGER_WIDE], narrow, narrow])


# ------------------------------------------------------------------------------------------ skeleton


@dataclass(frozen=True)
class HumanoidSkeleton:
    """Rest skeleton in InterMimic order: ``joints (52, 3)`` z-up metres relative to the pelvis joint, ``kind``
    "model" (from betas + model files), "mean_shape" (β = 0 table) or "reference" (read back from a reference's
    body poses, :func:`skeleton_from_body_poses`), and ``betas`` used (or None)."""

    joints: np.ndarray
    kind: str
    betas: np.ndarray | None = None
    shape: HS.BodyShape | None = field(default=None, repr=False)


def _load_body_model(gender: str, body_models_dir, num_betas: int):
    from interprior.body_models.body_model import BodyModel

    return BodyModel.load("smplx", gender, body_models_dir=body_models_dir, num_betas=num_betas)


def humanoid_skeleton(betas: np.ndarray | None = None, gender: str = "neutral", body_models_dir=None) -> HumanoidSkeleton:
    """The humanoid's rest skeleton for ``betas`` (S,) — requires SMPL-X model files (``body_models_dir`` or
    ``$INTERPRIOR_BODY_MODELS``) — or, for ``betas=None``, the β = 0 mean shape (no files needed).

    With model files the collision primitives are fitted to the rest-pose mesh of those betas (vertices owned by
    the body of largest skinning weight) and the mass is 1000 kg/m³ × the mesh volume."""
    if betas is None:
        joints = SK.yup_to_zup(SK.mean_shape_rest_joints("smplx")[SK.SMPLX_TO_INTERMIMIC])
        return HumanoidSkeleton(joints=joints - joints[0], kind="mean_shape")
    betas = np.asarray(betas, dtype=np.float64).reshape(-1)
    bm = _load_body_model(gender, body_models_dir, betas.shape[0])
    if bm.skeleton_kind != "model":
        raise RuntimeError("betas need the licensed SMPL-X model files (--body-models DIR or "
                           "$INTERPRIOR_BODY_MODELS); none were found, only the mean shape is available")
    a = bm.arrays
    n = a.shapedirs.shape[-1]
    b = np.pad(betas[:n], (0, max(0, n - betas.size)))
    rest_vertices = a.v_template + a.shapedirs @ b  # (V, 3) y-up, the same shape blend BodyModel applies
    joints_y = a.J_regressor @ rest_vertices
    joints = SK.yup_to_zup(joints_y[SK.SMPLX_TO_INTERMIMIC])
    root = joints[0].copy()
    weights = np.asarray(a.weights)[:, SK.SMPLX_TO_INTERMIMIC]  # jaw/eye columns drop out (head keeps the rest)
    shape = HS.shape_from_vertices(SK.yup_to_zup(rest_vertices) - root, weights, joints - root, PARENTS,
                                   faces=a.faces)
    return HumanoidSkeleton(joints=joints - root, kind="model", betas=betas, shape=shape)


def skeleton_from_body_poses(body_pos: np.ndarray, body_quat: np.ndarray, source: str = "reference",
                             tolerance: float = 0.01) -> HumanoidSkeleton:
    """The rest skeleton a reference was recorded with, read back from its body poses (no model files needed).

    The humanoid's body frames are world-aligned at rest, so for every frame ``R_parent^T (p_child - p_parent)``
    is the child's constant offset in the parent frame; the median over frames (and over sequences, when the
    arrays are concatenated) is taken.  A reference whose offsets are not rigid (spread > ``tolerance`` m: not
    humanoid body poses in InterMimic order, or several subjects mixed) is refused.

    Args:
      body_pos: (T, 52, 3) world positions, m, z-up, InterMimic body order. body_quat: (T, 52, 4) world wxyz.
    Returns:
      :class:`HumanoidSkeleton` with ``kind="reference"`` (joints relative to the pelvis joint, z-up m).
    """
    from interprior.geometry import rotations as R

    pos = np.asarray(body_pos, dtype=np.float64)
    quat = np.asarray(body_quat, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(BODY_NAMES), 3) or quat.shape != pos.shape[:2] + (4,):
        raise ValueError(f"{source}: expected body_pos (T, 52, 3) and body_quat (T, 52, 4), got {pos.shape} and "
                         f"{quat.shape}")
    child = np.arange(1, len(BODY_NAMES))
    par = PARENTS[child]
    rel = R.quat_rotate(R.quat_conjugate(quat[:, par]), pos[:, child] - pos[:, par])  # (T, 51, 3) parent frame
    offsets = np.median(rel, axis=0)
    dev = np.abs(rel - offsets).max(axis=(0, 2)) if len(rel) else np.zeros(len(child))  # (51,) per body
    if float(dev.max()) > tolerance:
        raise ValueError(f"{source}: body offsets vary by {float(dev.max()) * 100:.1f} cm over frames (worst "
                         f"{BODY_NAMES[1 + int(dev.argmax())]}); not one rigid SMPL-X humanoid skeleton")
    joints = SK.offsets_to_positions(np.vstack([np.zeros(3), offsets]), PARENTS)  # pelvis joint at the origin
    return HumanoidSkeleton(joints=joints, kind="reference")


def fit_soles_to_floor(skeleton: HumanoidSkeleton, body_pos: np.ndarray, body_quat: np.ndarray,
                       quantile: float = 0.25, max_drop: float = 0.05) -> tuple[HumanoidSkeleton, float]:
    """Thicken the default foot boxes so the reference's feet stand on its floor (z = 0).

    The default soles come from anthropometric constants; a reference recorded with the subject's mesh has its
    soles lower relative to the ankle joints (the InterMimic OMOMO subject: the default feet hover 1.5-3.4 cm,
    median 2.5 cm, above the floor in every frame, so each reset drops the humanoid).  The clearance is the
    ``quantile`` over frames of the lowest foot-box corner (the frames where a foot is down), clipped to
    [0, ``max_drop``]; the soles are lowered by it.

    Args: skeleton with default (not model-fitted) geometry; body_pos (T, 52, 3) m / body_quat (T, 52, 4) wxyz,
    z-up world frame with the floor at z = 0.
    Returns: (skeleton with ``shape`` set, sole drop in m).
    """
    from interprior.geometry import rotations as R

    shape = HS.default_shape(skeleton.joints, PARENTS)
    feet = [BODY_NAMES.index(b) for b in FOOT_BODIES]
    lowest = []
    for i in feet:
        p = shape.primitives[i]
        c, h = np.asarray(p.pos), np.asarray(p.size)
        corners = c + h * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])  # (8, 3) body
        pos, quat = np.asarray(body_pos)[:, i], np.asarray(body_quat)[:, i]
        world = R.quat_rotate(quat[:, None].repeat(8, 1), np.broadcast_to(corners, (len(pos), 8, 3))) + pos[:, None]
        lowest.append(world[..., 2].min(-1))
    clearance = float(np.quantile(np.min(lowest, axis=0), quantile))
    drop = float(np.clip(clearance, 0.0, max_drop))
    fitted = HS.default_shape(skeleton.joints, PARENTS, sole_drop=drop)
    return HumanoidSkeleton(joints=skeleton.joints, kind=skeleton.kind, betas=skeleton.betas, shape=fitted), drop


# ------------------------------------------------------------------------------------------ builder


@dataclass(frozen=True)
class HumanoidConfig:
    pd: HumanoidPDTable = HumanoidPDTable()
    total_mass: float = HS.DEFAULT_TOTAL_MASS  # kg, used when there are no vertices to take a volume from
    friction: float = 1.0
    timestep: float = TIMESTEP

    def to_dict(self) -> dict:
        return asdict(self)


def build_humanoid_spec(betas: np.ndarray | None = None, config: HumanoidConfig | None = None,
                        gender: str = "neutral", body_models_dir=None, skeleton: HumanoidSkeleton | None = None):
    """``mujoco.MjSpec`` of the 52-body SMPL-X humanoid (free root ``Pelvis``, 153 hinges + position actuators,
    primitive collision geoms; no floor).  The pelvis is placed so the soles touch z = 0 at qpos0."""
    import mujoco

    cfg = config or HumanoidConfig()
    sk = skeleton or humanoid_skeleton(betas, gender=gender, body_models_dir=body_models_dir)
    shape = sk.shape or HS.default_shape(sk.joints, PARENTS, total_mass=cfg.total_mass)
    spec = mujoco.MjSpec()
    spec.modelname = "smplx_humanoid"
    spec.compiler.degree = False
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    bodies = []
    for i, name in enumerate(BODY_NAMES):
        parent = spec.worldbody if PARENTS[i] < 0 else bodies[PARENTS[i]]
        pos = np.array([0.0, 0.0, shape.standing_height]) if i == 0 else sk.joints[i] - sk.joints[PARENTS[i]]
        b = parent.add_body(name=name, pos=pos.tolist())
        if i == 0:
            b.add_freejoint(name="Pelvis")
        else:
            rng = np.radians(hinge_ranges_deg(name))
            for k, ax in enumerate("xyz"):
                b.add_joint(name=f"{name}_{ax}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=np.eye(3)[k].tolist(),
                            range=rng[k].tolist(), limited=mujoco.mjtLimited.mjLIMITED_TRUE)
        HS.add_geom(b, shape.primitives[i], friction=cfg.friction)
        bodies.append(b)
    apply_pd(spec, cfg.pd.to_pd_config())
    _exclude_rest_overlaps(spec)
    return spec


def _exclude_rest_overlaps(spec) -> None:
    """Exclude contacts between body pairs whose geoms already touch in the rest pose (fingers side by side,
    thorax and chest): they could never separate and would push the model apart."""
    import mujoco

    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    pairs = {tuple(sorted((int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])))) for c in d.contact[: d.ncon]}
    for b1, b2 in sorted(pairs):
        spec.add_exclude(bodyname1=m.body(b1).name, bodyname2=m.body(b2).name)


# ------------------------------------------------------------------------------------------ registry record
_MJ = {n: i for i, n in enumerate(BODY_NAMES)}
#: InterMimic's 20 SMPL-X key bodies (keyIndex of ``omomo_g1_29dof_with_hand.yaml``, embodiments.md §3.5).
KEY_BODIES = tuple(BODY_NAMES[i] for i in (1, 2, 3, 5, 6, 7, 9, 13, 15, 16, 17, 20, 23, 32, 34, 35, 36, 39, 42, 51))
HAND_BODIES = tuple(BODY_NAMES[i] for i in SK.INTERMIMIC_LEFT_HAND + SK.INTERMIMIC_RIGHT_HAND)
FINGERTIP_BODIES = tuple(n for n in BODY_NAMES if n[-1] == "3" and n[2:-1] in ("Index", "Middle", "Pinky", "Ring",
                                                                              "Thumb"))
FOOT_BODIES = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")


def embodiment_spec():
    from interprior.embodiments.registry import EmbodimentSpec

    def builder(betas=None, skeleton=None):
        return build_humanoid_spec(betas, skeleton=skeleton)

    return EmbodimentSpec(
        name="smplx_humanoid", kind="smplx_humanoid",
        description="SMPL-X humanoid, InterMimic 52-body order, free root + 153 hinges, primitive collision",
        body_names=BODY_NAMES, parents=PARENTS, dof_names=DOF_NAMES, key_bodies=KEY_BODIES,
        contact_bodies=BODY_NAMES, hand_bodies=HAND_BODIES, fingertip_bodies=FINGERTIP_BODIES,
        foot_bodies=FOOT_BODIES, pd=HumanoidPDTable().to_pd_config(), _builder=builder,
        joint_names=BODY_NAMES[1:],
        attrs={"shape_conditioned": True, "skeleton": "mean_shape",
               "source": "InterMimic omomo.xml body order/joints/gains; SMPL-X beta=0 rest joints"},
    )  # fmt: skip
