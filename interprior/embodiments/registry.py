"""The embodiment registry: one record per simulated body (``smplx_humanoid``, ``g1``, ``g1_39``).

An :class:`EmbodimentSpec` carries the names other areas key arrays by (bodies in MuJoCo body order, hinge DoFs
in qpos order, tracking/contact/hand/foot subsets), the PD table, and builders for the ``mujoco.MjSpec`` (robot
only: free root, no floor).  ``to_reference()`` gives the ``schema.Embodiment`` written under
``/embodiments/<name>`` of reference files.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from interprior.embodiments.pd import PDConfig


@dataclass(frozen=True)
class CollisionPrimitive:
    """One collision geom in its body's frame. ``kind`` in {capsule, cylinder, box, sphere}; ``size`` as MuJoCo's
    geom_size (capsule/cylinder: radius, half-length along local z; box: half-extents; sphere: radius), metres;
    ``pos`` (3,) m and ``quat`` (4,) wxyz in the body frame."""

    body: str
    kind: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


_GEOM_KINDS = {2: "sphere", 3: "capsule", 5: "cylinder", 6: "box"}  # mjtGeom values


@dataclass(frozen=True)
class EmbodimentSpec:
    name: str
    kind: str
    description: str
    body_names: tuple[str, ...]
    parents: np.ndarray  # (B,) int32, -1 for the root
    dof_names: tuple[str, ...]  # hinge DoFs in qpos order (after the 7 free-root coordinates)
    key_bodies: tuple[str, ...]
    contact_bodies: tuple[str, ...]
    hand_bodies: tuple[str, ...]
    fingertip_bodies: tuple[str, ...]
    foot_bodies: tuple[str, ...]
    pd: PDConfig
    _builder: Callable[..., object] = field(repr=False, compare=False, default=None)
    joint_names: tuple[str, ...] | None = None  # articulations (a 3-hinge ball = one joint); None = dof_names
    attrs: dict = field(default_factory=dict, compare=False)

    # ------------------------------------------------------------------ models
    def build_spec(self, betas: np.ndarray | None = None, skeleton=None):
        """A fresh ``mujoco.MjSpec`` of the robot (free root, no floor). ``betas`` (S,) or a ``skeleton`` (e.g.
        :func:`interprior.embodiments.smplx_humanoid.skeleton_from_body_poses`) only for shape-conditioned
        embodiments (the SMPL-X humanoid; betas need model files); None = the default/mean shape."""
        shaped = self.attrs.get("shape_conditioned", False)
        if (betas is not None or skeleton is not None) and not shaped:
            raise ValueError(f"embodiment {self.name!r} is not shape-conditioned; betas/skeleton must be None")
        if not shaped:
            return self._builder()
        return self._builder(betas, skeleton) if skeleton is not None else self._builder(betas)

    def compile(self, betas: np.ndarray | None = None):
        """``build_spec(betas).compile()`` -> ``mujoco.MjModel``."""
        return self.build_spec(betas).compile()

    def collision_primitives(self, betas: np.ndarray | None = None) -> list[CollisionPrimitive]:
        """Every colliding geom of the compiled model, in its body's frame (read back from MuJoCo, so it is exactly
        what the simulator uses)."""
        m = self.compile(betas)
        out = []
        for g in range(m.ngeom):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            kind = _GEOM_KINDS.get(int(m.geom_type[g]))
            if kind is None:
                continue
            out.append(CollisionPrimitive(
                body=m.body(int(m.geom_bodyid[g])).name, kind=kind, size=tuple(float(x) for x in m.geom_size[g]),
                pos=tuple(float(x) for x in m.geom_pos[g]), quat=tuple(float(x) for x in m.geom_quat[g])))
        return out

    # ------------------------------------------------------------------ names
    @property
    def num_bodies(self) -> int:
        return len(self.body_names)

    @property
    def num_dofs(self) -> int:
        return len(self.dof_names)

    def body_index(self, names) -> np.ndarray:
        """Positions of ``names`` in ``body_names`` (int64); KeyError names unknown bodies."""
        lookup = {n: i for i, n in enumerate(self.body_names)}
        missing = [n for n in names if n not in lookup]
        if missing:
            raise KeyError(f"embodiment {self.name!r} has no bodies {missing}")
        return np.array([lookup[n] for n in names], dtype=np.int64)

    def rest_offsets(self) -> np.ndarray:
        """(B, 3) float32 metres: each body's origin in its parent's frame at qpos0 (root: its qpos0 position)."""
        m = self.compile()
        return np.asarray(m.body_pos[1:], dtype=np.float32)

    # ------------------------------------------------------------------ reference files
    def to_reference(self):
        """The ``interprior.reference.schema.Embodiment`` record for ``/embodiments/<name>``; subsets and the PD
        table go into ``attrs`` (lists as JSON strings, gains as float64 arrays in ``dof_names`` order)."""
        from interprior.reference.schema import Embodiment

        attrs = {
            "description": self.description,
            "key_bodies": json.dumps(list(self.key_bodies)),
            "contact_bodies": json.dumps(list(self.contact_bodies)),
            "hand_bodies": json.dumps(list(self.hand_bodies)),
            "fingertip_bodies": json.dumps(list(self.fingertip_bodies)),
            "foot_bodies": json.dumps(list(self.foot_bodies)),
            "pd_kp": self.pd.kp, "pd_kd": self.pd.kd, "pd_armature": self.pd.armature,
            "pd_effort_limit": self.pd.effort_limit, "pd_velocity_limit": self.pd.velocity_limit,
        }  # fmt: skip
        attrs.update({k: v for k, v in self.attrs.items() if isinstance(v, (str, int, float, bool))})
        return Embodiment(
            name=self.name, kind=self.kind, body_names=list(self.body_names),
            parents=np.asarray(self.parents, dtype=np.int32),
            joint_names=list(self.joint_names or self.dof_names),
            dof_names=list(self.dof_names), rest_offsets=self.rest_offsets(), attrs=attrs,
        )  # fmt: skip


# ---------------------------------------------------------------------------------------------- registry
_FACTORIES: dict[str, Callable[[], EmbodimentSpec]] = {}
_CACHE: dict[str, EmbodimentSpec] = {}


def register_embodiment(name: str, factory: Callable[[], EmbodimentSpec]) -> None:
    """Add a named embodiment (the factory runs on first :func:`get_embodiment`)."""
    _FACTORIES[name] = factory
    _CACHE.pop(name, None)


def list_embodiments() -> list[str]:
    _ensure_builtin()
    return sorted(_FACTORIES)


def get_embodiment(name: str) -> EmbodimentSpec:
    """The registry record for ``name`` ("smplx_humanoid", "g1", "g1_39"); KeyError lists the known names."""
    _ensure_builtin()
    if name not in _FACTORIES:
        raise KeyError(f"unknown embodiment {name!r}; known: {sorted(_FACTORIES)}")
    if name not in _CACHE:
        _CACHE[name] = _FACTORIES[name]()
    return _CACHE[name]


def _parents_from_names(body_names, parent_of: dict) -> np.ndarray:
    index = {n: i for i, n in enumerate(body_names)}
    return np.array([-1 if parent_of[n] is None else index[parent_of[n]] for n in body_names], dtype=np.int32)


def _g1_factory(fixed_links: bool) -> Callable[[], EmbodimentSpec]:
    def make() -> EmbodimentSpec:
        from interprior.embodiments import g1
        from interprior.embodiments import g1_constants as C

        names = C.BODY_NAMES_39 if fixed_links else C.BODY_NAMES_29
        parent_of = {link.name: link.parent for link in C.LINKS} | {f.name: f.parent for f in C.FIXED_LINKS}
        return EmbodimentSpec(
            name="g1_39" if fixed_links else "g1", kind="g1",
            description=("Unitree G1 29-DoF + 9 fixed URDF links (39 bodies), built-in primitive collision"
                         if fixed_links else "Unitree G1 29-DoF (g1_29dof_rev_1_0), built-in primitive collision"),
            body_names=names, parents=_parents_from_names(names, parent_of), dof_names=C.JOINT_NAMES,
            key_bodies=C.KEY_BODIES_39 if fixed_links else C.KEY_BODIES_29, contact_bodies=C.CONTACT_BODIES,
            hand_bodies=C.HAND_BODIES, fingertip_bodies=(),
            foot_bodies=C.FOOT_BODIES, pd=g1.g1_pd_config(),
            _builder=lambda: g1.build_g1_spec(fixed_links=fixed_links),
            attrs={"source": "menagerie unitree_g1/g1.xml @71f066ad figures (interprior.embodiments.g1_constants)",
                   "shape_conditioned": False, "num_fixed_links": 9 if fixed_links else 0},
        )  # fmt: skip

    return make


def _humanoid_factory() -> EmbodimentSpec:
    from interprior.embodiments import smplx_humanoid

    return smplx_humanoid.embodiment_spec()


def _ensure_builtin() -> None:
    if "g1" not in _FACTORIES:
        _FACTORIES["g1"] = _g1_factory(False)
        _FACTORIES["g1_39"] = _g1_factory(True)
        _FACTORIES["smplx_humanoid"] = _humanoid_factory
