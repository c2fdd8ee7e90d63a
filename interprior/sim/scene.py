"""Scene builder: embodiment + one rigid object + floor as one ``mujoco.MjSpec`` (never XML string surgery).

Physics follows the paper's Table A where MuJoCo has the same knob: physics Δt = 1/60 s, 2 substeps per 30 Hz
control step, object friction 0.9, object density 200 kg/m^3.  (Position/velocity solver iterations, contact
and rest offsets are PhysX concepts; MuJoCo's Newton solver converges in ~5 iterations here, measurements.md §3.)

**Contact filtering** (contacts are ~80 % of the step cost): collision bits give three groups, robot (bit 1),
object (bit 2) and floor (bit 4).  Robot geoms collide with the object and the floor but not with each other
(``self_collision=False``, the default; with True MuJoCo still drops parent-child pairs); object-floor collides.
Visual-only geoms (contype = conaffinity = 0) stay non-colliding.

**Per-body object contact** ``C_t``: one MuJoCo ``contact`` sensor per embodiment body with the object body as the
second body (data = "found"), so floor contacts never count; read from ``sensordata`` at ``contact_adr``.

Frames: world z-up, metres; the object body frame is the object asset's frame (the frame of its SDF grid and of
the reference ``object.pos/quat``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from interprior.geometry.sdf import SdfGrid

ROBOT_BIT, OBJECT_BIT, FLOOR_BIT = 1, 2, 4
OBJECT_BODY = "object"
FLOOR_GEOM = "floor"


@dataclass(frozen=True)
class SceneConfig:
    """Simulation settings (paper Table A defaults)."""

    timestep: float = 1.0 / 60.0  # s, physics step
    substeps: int = 2  # physics steps per control step (control at 1 / (timestep * substeps) = 30 Hz)
    object_friction: float = 0.9
    floor_friction: float = 0.9
    object_density: float = 200.0  # kg/m^3
    self_collision: bool = False
    iterations: int = 20  # Newton iterations cap (converges in ~5)
    ls_iterations: int = 20
    integrator: str = "implicitfast"
    cone: str = "pyramidal"  # friction cone: pyramidal | elliptic (see EMBODIMENT_SCENE_DEFAULTS)
    impratio: float = 1.0  # frictional-to-normal constraint impedance ratio (> 1: stiffer friction, less slip)
    contact_sensors: bool = True
    floor_size: float = 50.0  # m, half extent of the floor plane

    @property
    def control_dt(self) -> float:
        return self.timestep * self.substeps

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class BoxObject:
    """A primitive box object (benchmarks, tests, demos): half extents (3,) m, object frame = box centre."""

    half_extents: tuple[float, float, float] = (0.2, 0.2, 0.2)
    name: str = "box"

    def sdf_grid(self, resolution: int = 32, pad: float = 0.1) -> SdfGrid:
        """Exact box signed distance (m, negative inside) sampled on a padded grid in the object frame."""
        h = np.asarray(self.half_extents, dtype=np.float64)
        lo, hi = -h - pad, h + pad
        axes = [np.linspace(lo[a], hi[a], resolution) for a in range(3)]
        p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        q = np.abs(p) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        spacing = (hi - lo) / (resolution - 1)
        return SdfGrid(origin=lo, spacing=spacing, values=(outside + inside).astype(np.float16))


@dataclass
class Scene:
    """A compiled scene and the index tables the backend and env need (all numpy int arrays)."""

    spec: object  # mujoco.MjSpec
    model: object  # mujoco.MjModel
    config: SceneConfig
    body_names: list[str]
    body_ids: np.ndarray  # (B,) model body ids in embodiment order
    object_body_id: int
    object_qpos_adr: int  # 7 entries: pos (3), quat wxyz (4)
    object_dof_adr: int  # 6 entries: lin vel (3), ang vel (3), world frame
    root_qpos_adr: int
    root_dof_adr: int
    actuator_qpos_adr: np.ndarray  # (nu,) qpos address of each actuator's joint
    actuator_dof_adr: np.ndarray  # (nu,)
    contact_adr: np.ndarray | None  # (B,) sensordata address of each body's object-contact sensor
    sdf: SdfGrid | None = None
    object_name: str = ""
    meta: dict = field(default_factory=dict)
    variants: object | None = None  # interprior.sim.object_variants.ObjectVariants (shape randomisation) or None

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)


def _collision_geoms(body):
    return [g for g in body.geoms if g.contype != 0 or g.conaffinity != 0]


def _set_robot_bits(spec, robot_body_names: set[str], self_collision: bool) -> None:
    for b in spec.bodies:
        if b.name not in robot_body_names:
            continue
        for g in _collision_geoms(b):
            g.contype = ROBOT_BIT
            g.conaffinity = OBJECT_BIT | FLOOR_BIT | (ROBOT_BIT if self_collision else 0)


def add_floor(spec, cfg: SceneConfig) -> None:
    import mujoco

    g = spec.worldbody.add_geom(name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[cfg.floor_size, cfg.floor_size, 0.1])
    g.friction = [cfg.floor_friction, 0.005, 0.0001]
    g.contype, g.conaffinity = FLOOR_BIT, ROBOT_BIT | OBJECT_BIT


def add_box_object(spec, box: BoxObject, cfg: SceneConfig, pos=(1.0, 0.0, 0.5)):
    """A free box body named ``object`` with density ``cfg.object_density``."""
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=list(pos))
    body.add_freejoint(name="object_root")
    add_box_geoms(spec, body, box, cfg, prefix=f"{OBJECT_BODY}_")
    return body


def add_box_geoms(spec, body, box: BoxObject, cfg: SceneConfig, prefix: str) -> list:
    """The box's one collision geom ``<prefix>box`` (density ``cfg.object_density``) on ``body``."""
    import mujoco

    g = body.add_geom(name=f"{prefix}box", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(box.half_extents),
                      density=cfg.object_density)
    g.friction = [cfg.object_friction, 0.005, 0.0001]
    return [g]


def _set_object_bits(spec) -> None:
    for g in _collision_geoms(spec.body(OBJECT_BODY)):
        g.contype, g.conaffinity = OBJECT_BIT, ROBOT_BIT | FLOOR_BIT


def build_scene(robot_spec, body_names: list[str], obj=None, cfg: SceneConfig = SceneConfig(), sdf: SdfGrid | None = None,
                meta: dict | None = None, shapes=None) -> Scene:
    """Build and compile the scene.

    Args:
      robot_spec: the embodiment's ``mujoco.MjSpec`` (free root joint, no floor), e.g. from
        ``get_embodiment(name).build_spec()``; it is modified in place.
      body_names: the embodiment's bodies in observation order (52 for the humanoid, 39 for ``g1_39``).
      obj: a :class:`BoxObject`, any object with ``add_to_spec(spec, body_name, cfg)`` and ``sdf_grid()`` (e.g.
        :class:`interprior.sim.mesh_object.MeshObject`), an object asset (put into the spec with
        ``interprior.assets_pipeline.add_object_body(spec, asset, name="object", density, friction)``), or None
        (no object: tests of the robot alone).
      sdf: the object's SDF grid (object frame); a box computes its own exact grid when None.
      shapes: an :class:`interprior.sim.object_variants.ShapeRandomization` with ``count > 0`` adds that many
        scaled variants of a box or mesh object to the object body (``Scene.variants``; one active per
        simulation once the env assigns them).
    """
    import mujoco

    spec = robot_spec
    robot_bodies = {b.name for b in spec.bodies if b.name != "world"}
    missing = [n for n in body_names if n not in robot_bodies]
    if missing:
        raise KeyError(f"embodiment spec lacks bodies {missing[:5]}")
    spec.option.timestep = cfg.timestep
    spec.option.iterations = cfg.iterations
    spec.option.ls_iterations = cfg.ls_iterations
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
    if cfg.cone not in ("pyramidal", "elliptic"):
        raise ValueError(f"SceneConfig.cone must be pyramidal | elliptic, got {cfg.cone!r}")
    spec.option.cone = getattr(mujoco.mjtCone, f"mjCONE_{cfg.cone.upper()}")
    spec.option.impratio = float(cfg.impratio)
    _set_robot_bits(spec, robot_bodies, cfg.self_collision)
    add_floor(spec, cfg)
    name = ""
    if isinstance(obj, BoxObject):
        add_box_object(spec, obj, cfg)
        sdf = sdf if sdf is not None else obj.sdf_grid()
        name = obj.name
    elif hasattr(obj, "add_to_spec"):  # e.g. interprior.sim.mesh_object.MeshObject
        obj.add_to_spec(spec, OBJECT_BODY, cfg)
        sdf = sdf if sdf is not None else obj.sdf_grid()
        name = obj.name
    elif obj is not None:
        from interprior.assets_pipeline import add_object_body

        add_object_body(spec, obj, OBJECT_BODY, density=cfg.object_density, friction=cfg.object_friction, free=True)
        if sdf is None and hasattr(obj, "load_sdf"):
            sdf = obj.load_sdf()
        name = getattr(obj, "object_id", getattr(obj, "name", "object"))
    has_obj = obj is not None
    added = None
    if has_obj and shapes is not None and shapes.count > 0:
        from interprior.sim import object_variants as OV

        added = OV.add_object_variants(spec, obj, cfg, shapes, OBJECT_BODY, sdf)
    if has_obj:
        _set_object_bits(spec)
        if cfg.contact_sensors:
            for bn in body_names:
                s = spec.add_sensor(name=f"objcontact_{bn}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                    objtype=mujoco.mjtObj.mjOBJ_BODY, objname=bn, reftype=mujoco.mjtObj.mjOBJ_BODY,
                                    refname=OBJECT_BODY)
                s.intprm = [1, 0, 1]  # data = found (bit 0), reduce none, num 1
    # CoM randomisation moves ipos away from the body frame: keep MuJoCo from compiling these bodies as "simple"
    spec.body(body_names[0]).simple = 0
    if has_obj:
        spec.body(OBJECT_BODY).simple = 0
    # keyframes of the robot alone no longer match nq once the object is added
    for k in list(spec.keys):
        spec.delete(k)
    model = spec.compile()
    if added:  # the variants compile colliding (MuJoCo's bounds need it), then start disabled: shape 0 is the model's
        for names in added[1][1:]:
            ids = [model.geom(n).id for n in names]
            model.geom_contype[ids], model.geom_conaffinity[ids], model.geom_rgba[ids, 3] = 0, 0, 0.0
    body_ids = np.array([model.body(n).id for n in body_names], dtype=np.int64)
    root_jnt = model.body_jntadr[body_ids[0]]
    if model.jnt_type[root_jnt] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"body {body_names[0]!r} must carry the free root joint")
    act_j = model.actuator_trnid[:, 0]
    contact_adr = None
    if has_obj and cfg.contact_sensors:
        contact_adr = np.array([model.sensor(f"objcontact_{bn}").adr[0] for bn in body_names], dtype=np.int64)
    obj_id = model.body(OBJECT_BODY).id if has_obj else -1
    obj_j = model.body_jntadr[obj_id] if has_obj else -1
    return Scene(
        spec=spec, model=model, config=cfg, body_names=list(body_names), body_ids=body_ids, object_body_id=obj_id,
        object_qpos_adr=int(model.jnt_qposadr[obj_j]) if has_obj else -1,
        object_dof_adr=int(model.jnt_dofadr[obj_j]) if has_obj else -1,
        root_qpos_adr=int(model.jnt_qposadr[root_jnt]), root_dof_adr=int(model.jnt_dofadr[root_jnt]),
        actuator_qpos_adr=model.jnt_qposadr[act_j].astype(np.int64), actuator_dof_adr=model.jnt_dofadr[act_j].astype(np.int64),
        contact_adr=contact_adr, sdf=sdf, object_name=name, meta=dict(meta or {}),
        variants=OV.collect_variants(model, added[0], added[1], added[2], cfg, sdf) if added else None,
    )


#: Physics step per embodiment.  Isaac Gym's "dt 1/60 s, 2 substeps" (Table A; InterMimic ``SIM_TIMESTEP=1/60``,
#: ``substeps: 2``) integrates PhysX at 1/120 s, and its PD drives are implicit.  MuJoCo's position actuators are
#: not: at 1/60 s the SMPL-X humanoid's PD (kp up to 1000 N m/rad on armature 0.02 kg m^2 hinges) blows up
#: (measured: 148 velocity blow-ups in 32 envs x 39 reference-tracking steps at 1/60 s, 7 at 1/120 s), so the
#: humanoid steps at 1/120 s, 4 steps per 30 Hz control step.  The G1 (armature-derived gains) is stable at 1/60 s.
#:
#: Friction for grasping: MuJoCo's default pyramidal cone with ``impratio = 1`` makes friction soft, and a carried
#: object creeps out of a grip that only touches it.  The humanoid uses the elliptic
#: cone with ``impratio = 10`` (MuJoCo's advice for grasping).  Measured on the real InterMimic table carry
#: (``OMOMO_retarget/sub2_largetable_000``, PD on the reference, 32 noise-free starts): mean episode 30.2 steps
#: (pyramidal) -> 38.7 (elliptic, 10; 100 was unstable: 21.7), r_track over the first 10 steps 0.21 -> 0.31.
EMBODIMENT_SCENE_DEFAULTS: dict[str, SceneConfig] = {
    "smplx_humanoid": SceneConfig(timestep=1.0 / 120.0, substeps=4, cone="elliptic", impratio=10.0),
    "g1": SceneConfig(),
    "g1_39": SceneConfig(),
}


def default_scene_config(embodiment: str) -> SceneConfig:
    """The :data:`EMBODIMENT_SCENE_DEFAULTS` entry (``SceneConfig()`` for other embodiments)."""
    return EMBODIMENT_SCENE_DEFAULTS.get(embodiment, SceneConfig())


def build_embodiment_scene(embodiment: str, obj=None, cfg: SceneConfig | None = None, sdf: SdfGrid | None = None,
                           betas=None, skeleton=None, shapes=None) -> Scene:
    """:func:`build_scene` for a registered embodiment (``interprior.embodiments.get_embodiment``); ``cfg`` defaults
    to :func:`default_scene_config` (control always at 30 Hz).  ``betas`` / ``skeleton``: the body shape of a
    shape-conditioned embodiment (see ``EmbodimentSpec.build_spec``); ``shapes``: object-shape variants (see
    :func:`build_scene`)."""
    from interprior.embodiments import get_embodiment

    cfg = cfg if cfg is not None else default_scene_config(embodiment)

    emb = get_embodiment(embodiment)
    spec = emb.build_spec(betas=betas, skeleton=skeleton) if betas is not None or skeleton is not None \
        else emb.build_spec()
    body_shape = getattr(skeleton, "kind", "model" if betas is not None else "default")
    meta = {"embodiment": emb.name, "skeleton": body_shape, "hand_bodies": list(getattr(emb, "hand_bodies", []) or []),
            "key_bodies": list(getattr(emb, "key_bodies", []) or []),
            "contact_bodies": list(getattr(emb, "contact_bodies", []) or []),
            "fingertip_bodies": list(getattr(emb, "fingertip_bodies", []) or []),
            "parents": np.asarray(emb.parents).tolist()}
    return build_scene(spec, list(emb.body_names), obj, cfg, sdf, meta, shapes)
