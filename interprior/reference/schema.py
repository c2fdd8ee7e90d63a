"""In-memory form of the canonical reference format v1 (see ``docs/format.md``).

These dataclasses are the only thing converters, retargeters and feature extractors produce or consume;
``interprior.reference.io`` owns how they map to HDF5.  Conventions: wxyz quaternions, metres, seconds,
radians, world frame z-up with the floor at z = 0, ``fps`` frames per second (30 by default).
Shapes: T frames, B bodies of the sequence's embodiment, D degrees of freedom, J SMPL joints, S betas.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from interprior.geometry import rotations as R

FORMAT_NAME = "interprior-reference"
FORMAT_VERSION = 1
DEFAULT_FPS = 30.0

#: HDF5 group and dataset names of a sequence, in one place.  Keys are ``group/name``.
HUMAN_FIELDS = ("root_pos", "root_quat", "body_pos", "body_quat", "body_lin_vel", "body_ang_vel")
HUMAN_OPTIONAL = ("dof_pos", "betas", "smpl_pose", "smpl_trans")
OBJECT_FIELDS = ("pos", "quat", "lin_vel", "ang_vel")
CONTACT_FIELDS = ("body", "object", "signed_distance", "nearest", "ground")
SEQUENCE_ATTRS = (
    "dataset", "source_file", "source_sha256", "subject", "gender", "object_id", "embodiment",
    "num_frames", "fps",
)  # fmt: skip
SEQUENCE_OPTIONAL_ATTRS = ("text", "action", "split")


@dataclass
class Embodiment:
    """A kinematic tree stored under ``/embodiments/<name>``.

    ``parents[i]`` is the index of body i's parent (-1 for the root); ``rest_offsets (B, 3)`` metres, each
    body's origin in its parent's frame at the rest pose.
    """

    name: str
    kind: str  # smpl, smplh, smplx, smplx_humanoid, g1, ...
    body_names: list[str]
    parents: np.ndarray  # (B,) int32
    joint_names: list[str] | None = None
    dof_names: list[str] | None = None
    rest_offsets: np.ndarray | None = None  # (B, 3) float32, metres
    attrs: dict = field(default_factory=dict)  # extra scalar/string attributes (e.g. skeleton="mean_shape")

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)


@dataclass
class ObjectMesh:
    """An object's canonical mesh under ``/objects/<object_id>``, in the object frame (metres, z-up,
    origin as named by ``centering``).  ``extra`` holds later additions keyed by relative HDF5 path
    (e.g. ``"surface_points"``, ``"sdf/values"``, ``"hulls/000/vertices"``)."""

    object_id: str
    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) int32
    source: str = ""
    centering: str = "vertex_centroid"
    mesh_sha256: str = ""
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


@dataclass
class HumanTrack:
    """Human (or robot) state per frame, world frame.  Bodies follow the embodiment's ``body_names``."""

    root_pos: np.ndarray  # (T, 3) m
    root_quat: np.ndarray  # (T, 4) wxyz
    body_pos: np.ndarray  # (T, B, 3) m
    body_quat: np.ndarray  # (T, B, 4) wxyz, world orientation of each body frame
    body_lin_vel: np.ndarray  # (T, B, 3) m/s
    body_ang_vel: np.ndarray  # (T, B, 3) rad/s, world frame
    dof_pos: np.ndarray | None = None  # (T, D) rad (simulation embodiments)
    betas: np.ndarray | None = None  # (S,)
    smpl_pose: np.ndarray | None = None  # (T, J, 3) axis-angle, the source's own parameters
    smpl_trans: np.ndarray | None = None  # (T, 3) m


@dataclass
class ObjectTrack:
    """Rigid object pose per frame: ``pos`` is the object-frame origin in world, ``quat`` its orientation."""

    pos: np.ndarray  # (T, 3) m
    quat: np.ndarray  # (T, 4) wxyz
    lin_vel: np.ndarray  # (T, 3) m/s
    ang_vel: np.ndarray  # (T, 3) rad/s, world frame


@dataclass
class ContactTrack:
    """Interaction features (filled by ``interprior features``)."""

    body: np.ndarray  # (T, B) int8 in {-1 no contact, 0 unknown, 1 contact}
    object: np.ndarray  # (T,) int8, object held/moved by the human
    signed_distance: np.ndarray | None = None  # (T, B) float32 m, negative inside the object
    nearest: np.ndarray | None = None  # (T, B, 3) float32 m, body -> nearest object surface point, world
    ground: np.ndarray | None = None  # (T, B) int8, body-floor contact
    attrs: dict = field(default_factory=dict)  # thresholds etc.


@dataclass
class SequenceMeta:
    """Provenance and bookkeeping attributes of ``/sequences/<id>``."""

    dataset: str
    source_file: str = ""
    source_sha256: str = ""
    subject: str = ""
    gender: str = "neutral"
    object_id: str = ""
    embodiment: str = ""
    fps: float = DEFAULT_FPS
    text: str | None = None
    action: str | None = None
    split: str | None = None
    extra: dict = field(default_factory=dict)  # dataset-specific attributes (e.g. skeleton="mean_shape")


@dataclass
class Sequence:
    """One reference sequence: human track, object track, optional contacts, and its metadata."""

    sequence_id: str
    meta: SequenceMeta
    human: HumanTrack
    object: ObjectTrack
    contact: ContactTrack | None = None

    @property
    def num_frames(self) -> int:
        return int(self.human.root_pos.shape[0])

    @property
    def fps(self) -> float:
        return float(self.meta.fps)


@dataclass
class Corpus:
    """Everything one reference file holds, in memory (small corpora; use the readers for large ones)."""

    embodiments: dict[str, Embodiment] = field(default_factory=dict)
    objects: dict[str, ObjectMesh] = field(default_factory=dict)
    sequences: dict[str, Sequence] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


def human_from_poses(
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    fps: float,
    root_index: int = 0,
    **optional: np.ndarray | None,
) -> HumanTrack:
    """Build a :class:`HumanTrack` from world body poses ``(T, B, 3)`` m and ``(T, B, 4)`` wxyz,
    deriving velocities by finite differences at ``fps`` (backward differences, frame 0 copies frame 1)."""
    body_pos = np.asarray(body_pos, dtype=np.float32)
    body_quat = unit_continuous(np.asarray(body_quat, dtype=np.float64)).astype(np.float32)
    return HumanTrack(
        root_pos=body_pos[:, root_index].copy(),
        root_quat=body_quat[:, root_index].copy(),
        body_pos=body_pos,
        body_quat=body_quat,
        body_lin_vel=R.linear_velocity(body_pos.astype(np.float64), fps).astype(np.float32),
        body_ang_vel=R.angular_velocity(body_quat.astype(np.float64), fps).astype(np.float32),
        **optional,
    )


def object_from_poses(pos: np.ndarray, quat: np.ndarray, fps: float) -> ObjectTrack:
    """Build an :class:`ObjectTrack` from world poses ``(T, 3)`` m and ``(T, 4)`` wxyz at ``fps``."""
    pos = np.asarray(pos, dtype=np.float64)
    quat = unit_continuous(np.asarray(quat, dtype=np.float64))
    return ObjectTrack(
        pos=pos.astype(np.float32),
        quat=quat.astype(np.float32),
        lin_vel=R.linear_velocity(pos, fps).astype(np.float32),
        ang_vel=R.angular_velocity(quat, fps).astype(np.float32),
    )


def unit_continuous(q: np.ndarray) -> np.ndarray:
    """``_continuous(quat_normalize(q))`` for a quaternion track (T, ..., 4) wxyz; long float tracks go through the
    compiled kernel of ``interprior.geometry._rotations_numba`` (one pass, same result)."""
    q = np.asarray(q)
    if q.dtype in (np.float32, np.float64) and q.size >= 4096:
        fast = R._numba_kernels()
        if fast is not None:
            return fast.normalize_continuous(q)
    return _continuous(R.quat_normalize(q))


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along time (axis 0) so consecutive quaternions lie in one hemisphere."""
    if q.shape[0] < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= flips[..., None]
    return out


def dataclass_arrays(obj) -> dict[str, np.ndarray]:
    """The non-None array fields of a track dataclass, by field name."""
    return {f.name: getattr(obj, f.name) for f in fields(obj) if isinstance(getattr(obj, f.name), np.ndarray)}
