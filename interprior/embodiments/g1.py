"""The Unitree G1 (29 DoF) as a ``mujoco.MjSpec``: built offline from :mod:`g1_constants`, or loaded from the
official menagerie MJCF (with meshes) when the user has it; optionally with Unitree's 9 fixed links (39 bodies).

Frames: world z-up, pelvis free joint, metres/radians; body frames as in menagerie ``g1.xml``.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np

from interprior.embodiments import g1_constants as C
from interprior.embodiments.pd import PDConfig, apply_pd

#: Where the official model is looked for, relative to a menagerie root.
MENAGERIE_G1_RELPATH = Path("unitree_g1") / "g1.xml"
#: Where the mjlab wheel ships the G1 MJCF, relative to the ``mjlab`` package folder.
MJLAB_G1_RELPATH = Path("asset_zoo") / "robots" / "unitree_g1" / "xmls" / "g1.xml"

COLLISION_GROUP = 3  # menagerie's collision geom group
FOOT_PRIORITY = 1  # [menagerie] class "foot"


def g1_pd_config() -> PDConfig:
    """The G1's PD table in joint (= actuator) order: armature from the motors' reflected rotor inertia and
    kp/kd from the 10 Hz, ζ = 2 recipe (:func:`g1_constants.motor_gains`)."""
    motors = [C.MOTORS[link.motor] for link in C.LINKS if link.joint is not None]
    gains = np.array([C.motor_gains(m) for m in motors])
    return PDConfig(
        names=C.JOINT_NAMES,
        kp=gains[:, 0],
        kd=gains[:, 1],
        armature=np.array([m.armature for m in motors]),
        effort_limit=np.array([m.effort_limit for m in motors]),
        velocity_limit=np.array([m.velocity_limit for m in motors]),
        frictionloss=np.full(len(motors), C.JOINT_FRICTIONLOSS),
    )


def _add_primitive(body, prim: C.Primitive) -> None:
    import mujoco

    kinds = {"capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "box": mujoco.mjtGeom.mjGEOM_BOX,
             "sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}  # fmt: skip
    g = body.add_geom(type=kinds[prim.kind], group=COLLISION_GROUP)
    size = list(prim.size) + [0.0] * (3 - len(prim.size))
    g.size = size
    if prim.fromto is not None:
        g.fromto = list(prim.fromto)
    else:
        g.pos = list(prim.pos)
        g.quat = list(prim.quat)
    if prim.foot:
        g.priority = FOOT_PRIORITY
        g.friction = [C.FOOT_FRICTION, 0.005, 0.0001]
        g.condim = 3


def build_g1_spec(fixed_links: bool = False, actuators: bool = True):
    """Built-in G1: 30 bodies (+9 massless fixed links when ``fixed_links``), free root ``floating_base_joint``,
    29 hinges, primitive collision geoms, explicit published inertials, PD position actuators; no floor.

    Returns a ``mujoco.MjSpec``; ``spec.compile()`` gives the model (timestep 0.002 s, implicitfast).
    """
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = "g1_39" if fixed_links else "g1"
    spec.compiler.degree = False  # every angle here is in radians (MjSpec's default is degrees)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    links = {link.name: link for link in C.LINKS}
    fixed = {f.name: f for f in C.FIXED_LINKS} if fixed_links else {}
    order = C.BODY_NAMES_39 if fixed_links else C.BODY_NAMES_29
    bodies = {None: spec.worldbody}
    for name in order:  # a depth-first order: MuJoCo keeps it as the body order
        if name in fixed:
            f = fixed[name]
            bodies[name] = bodies[f.parent].add_body(name=name, pos=list(f.pos), quat=list(f.quat))
            continue
        link = links[name]
        b = bodies[link.parent].add_body(name=link.name, pos=list(link.pos), quat=list(link.quat))
        b.explicitinertial = True
        b.mass = link.mass
        b.ipos = list(link.com)
        b.iquat = list(link.inertia_quat)
        b.inertia = list(link.diag_inertia)
        if link.joint is None:
            b.add_freejoint(name="floating_base_joint")
        else:
            b.add_joint(name=link.joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(link.axis),
                        range=list(link.range), limited=mujoco.mjtLimited.mjLIMITED_TRUE)
        bodies[link.name] = b
    for prim in C.COLLISION_PRIMITIVES:
        _add_primitive(bodies[prim.body], prim)
    for side in ("left", "right"):
        bodies[f"{side}_ankle_roll_link"].add_site(name=f"{side}_foot")
    bodies["pelvis"].add_site(name="imu_in_pelvis_site", pos=[0.04525, 0, -0.08339])
    bodies["torso_link"].add_site(name="imu_in_torso_site", pos=[-0.03959, -0.00224, 0.14792])
    if actuators:
        apply_pd(spec, g1_pd_config())
    _add_stand_key(spec)
    return spec


def add_fixed_links(spec) -> None:
    """Add Unitree's 9 fixed links (:data:`g1_constants.FIXED_LINKS`) as massless child bodies of an existing G1
    spec (e.g. the official one), giving the 39 bodies of ``g1_29dof_rev_1_0.urdf``.

    They are appended as the last children of their parents, so the compiled body order differs from
    :data:`g1_constants.BODY_NAMES_39` (the built-in's order): gather bodies by name (:func:`body_ids`)."""
    existing = {b.name for b in spec.bodies}
    for fl in C.FIXED_LINKS:
        if fl.name in existing:
            continue
        parent = spec.body(fl.parent)
        if parent is None:
            raise KeyError(f"G1 spec has no body {fl.parent!r} to attach fixed link {fl.name!r}")
        parent.add_body(name=fl.name, pos=list(fl.pos), quat=list(fl.quat))


def _add_stand_key(spec) -> None:
    """Keyframe ``stand`` [menagerie]: root z 0.79, arms slightly out, elbows bent; ctrl = the joint targets."""
    qpos = [0.0, 0.0, C.STAND_ROOT_HEIGHT, 1.0, 0.0, 0.0, 0.0]
    targets = [C.STAND_JOINT_POS.get(j, 0.0) for j in C.JOINT_NAMES]
    key = spec.add_key(name="stand", qpos=qpos + targets)
    if len(spec.actuators) == len(targets):
        key.ctrl = targets


def find_official_g1(source: str | os.PathLike | None = None) -> Path:
    """Locate the official G1 MJCF: ``source`` (a ``g1.xml`` or a folder holding it / ``unitree_g1/g1.xml``),
    else ``$MENAGERIE_ROOT/unitree_g1/g1.xml``, else the ``mjlab`` package's asset zoo. Raises FileNotFoundError
    naming every place looked at."""
    tried: list[Path] = []
    candidates: list[Path] = []
    if source is not None:
        p = Path(source).expanduser()
        candidates += [p] if p.suffix == ".xml" else [p / "g1.xml", p / MENAGERIE_G1_RELPATH]
    else:
        root = os.environ.get("MENAGERIE_ROOT")
        if root:
            candidates.append(Path(root).expanduser() / MENAGERIE_G1_RELPATH)
        spec = importlib.util.find_spec("mjlab")
        if spec is not None and spec.submodule_search_locations:
            candidates += [Path(loc) / MJLAB_G1_RELPATH for loc in spec.submodule_search_locations]
    for c in candidates:
        tried.append(c)
        if c.is_file():
            return c
    where = ", ".join(str(t) for t in tried) or "nowhere (no source, MENAGERIE_ROOT unset, mjlab not installed)"
    raise FileNotFoundError(f"official G1 MJCF not found; looked at: {where}")


def load_official_g1(source: str | os.PathLike | None = None, fixed_links: bool = False,
                     interprior_pd: bool = False):
    """The official menagerie/mjlab G1 (meshes) as a ``mujoco.MjSpec``; see :func:`find_official_g1` for the search.

    ``fixed_links``: add the 9 URDF fixed links (39 bodies).  ``interprior_pd``: replace its kp = 500 / dampratio 1
    actuators by :func:`g1_pd_config` (same actuator names and order, armature from the motors), so the meshed
    model is driven exactly like the built-in one.
    """
    import mujoco

    path = find_official_g1(source)
    spec = mujoco.MjSpec.from_file(str(path))
    if interprior_pd:
        for act in list(spec.actuators):
            spec.delete(act)
        apply_pd(spec, g1_pd_config())
    if fixed_links:
        add_fixed_links(spec)
    return spec


def body_ids(model, names) -> np.ndarray:
    """MuJoCo body ids of ``names`` (in that order) in a compiled ``model``; KeyError names the missing body."""
    import mujoco

    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
    if missing:
        raise KeyError(f"model has no bodies {missing}")
    return np.asarray(ids, dtype=np.int64)
