"""``BodyModel``: SMPL / SMPL-H / SMPL-X parameters -> joints (fast rigid FK) and vertices (LBS through smplx).

Frames: every array is in the **frame of the parameters** (whatever world the dataset's ``global_orient`` and
``transl`` live in; the model's own canonical frame is y-up, z-forward, +x left). Units: metres, radians.
Poses are axis-angle, full-model layout ``(T, J, 3)``: J = 24 (SMPL), 52 (SMPL-H), 55 (SMPL-X) in smplx joint
order (``skeleton.JOINT_NAMES``); ``trans`` is smplx ``transl`` (pelvis = J0(β) + trans).

``skeleton_kind``: ``"model"`` when licensed files were loaded, ``"mean_shape"`` when they were not (β = 0
published skeleton; betas are then ignored with a warning, vertices are unavailable).

Hand-mean semantics equal smplx: with ``flat_hand_mean=False`` the model's mean hand pose is **added** to the given
hand rotations (smplx ``full_pose += pose_mean``); with ``True`` hand poses are absolute. Per dataset
(formats.md): BEHAVE SMPL-H 10 betas ``flat_hand_mean=True``; OMOMO SMPL-X 16 betas (hands zero); HODome ground npz
SMPL-X neutral 10 betas ``flat_hand_mean=True``; InterCap SMPL-X 12-PCA ``flat_hand_mean=True``.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from interprior.body_models import skeleton as sk
from interprior.body_models.kinematics import forward_kinematics
from interprior.body_models.model_files import find_model_file, read_model_arrays, resolve_body_models_dir
from interprior.errors import InputError

GENDERS = ("neutral", "male", "female")
_N_HAND = 15


class MeanShapeWarning(UserWarning):
    """Raised (as a warning) when the β = 0 mean-shape skeleton stands in for missing model files."""


@dataclass
class ModelArrays:
    """The numeric content of a body-model file, trimmed to what the kernels need (float64, smplx semantics)."""

    v_template: np.ndarray  # (V, 3) m
    shapedirs: np.ndarray  # (V, 3, B) m per unit beta (B = num_betas actually used)
    posedirs: np.ndarray  # (P, 3V) pose-corrective basis (smplx layout)
    J_regressor: np.ndarray  # (J, V)
    weights: np.ndarray  # (V, J)
    faces: np.ndarray  # (F, 3) int64
    hands_components: tuple[np.ndarray, np.ndarray] | None  # left/right (45, 45) PCA rows
    hands_mean: tuple[np.ndarray, np.ndarray] | None  # left/right (45,) rad


class BodyModel:
    """One SMPL-family body model (type, gender, options) with a joints-only and a full-vertex path."""

    def __init__(self, model_type: str, gender: str = "neutral", *, arrays: ModelArrays | None = None,
                 source: Path | None = None, num_betas: int = 10, flat_hand_mean: bool = False,
                 use_pca: bool = False, num_pca_comps: int = 6):
        if model_type not in sk.MODEL_TYPES:
            raise ValueError(f"model_type must be one of {sk.MODEL_TYPES}, got {model_type!r}")
        if gender not in GENDERS:
            raise ValueError(f"gender must be one of {GENDERS}, got {gender!r}")
        self.model_type, self.gender, self.arrays, self.source = model_type, gender, arrays, source
        self.flat_hand_mean, self.use_pca, self.num_pca_comps = flat_hand_mean, use_pca, num_pca_comps
        self.parents = sk.PARENTS[model_type].copy()
        self.joint_names = sk.JOINT_NAMES[model_type]
        self.num_joints = len(self.joint_names)
        self.num_betas = num_betas if arrays is None else arrays.shapedirs.shape[-1]
        self._smplx = None
        self._skin = None

    # ------------------------------------------------------------------------------------------------ loading
    @classmethod
    def load(cls, model_type: str, gender: str = "neutral", body_models_dir: str | os.PathLike | None = None, *,
             num_betas: int = 10, flat_hand_mean: bool = False, use_pca: bool = False,
             num_pca_comps: int = 6) -> BodyModel:
        """Load from ``body_models_dir`` (or ``$INTERPRIOR_BODY_MODELS``); without files: the mean-shape skeleton.

        A folder given explicitly but lacking the requested (type, gender) raises InputError naming the expected
        path (a wrong folder is a mistake, not a reason to silently lose the subject's shape).
        """
        root = resolve_body_models_dir(body_models_dir)
        if root is None:
            warnings.warn(f"no body-model files (--body-models / $INTERPRIOR_BODY_MODELS unset): using the beta = 0 "
                          f"mean-shape {model_type} skeleton (skeleton_kind='mean_shape'); subject betas are ignored, "
                          "hands have no MANO mean (flat) and vertices are unavailable", MeanShapeWarning,
                          stacklevel=2)
            return cls(model_type, gender, num_betas=num_betas, flat_hand_mean=flat_hand_mean, use_pca=use_pca,
                       num_pca_comps=num_pca_comps)
        path = find_model_file(root, model_type, gender)
        if path is None:
            raise InputError(root, f"{model_type}/{gender}",
                             "no model file found (expected e.g. "
                             f"{root / model_type / (model_type.upper() + '_' + gender.upper() + '.npz')}); "
                             "omit --body-models to use the beta = 0 mean-shape skeleton")
        raw = read_model_arrays(path)
        arrays = _trim_arrays(raw, path, model_type, num_betas, num_pca_comps, use_pca)
        return cls(model_type, gender, arrays=arrays, source=path, num_betas=num_betas,
                   flat_hand_mean=flat_hand_mean, use_pca=use_pca, num_pca_comps=num_pca_comps)

    @property
    def skeleton_kind(self) -> str:
        """"model" (licensed files loaded) or "mean_shape" (published β = 0 skeleton)."""
        return "model" if self.arrays is not None else "mean_shape"

    # ------------------------------------------------------------------------------------------------ shapes
    def _betas(self, betas) -> np.ndarray:
        b = np.zeros(self.num_betas) if betas is None else np.asarray(betas, dtype=np.float64).reshape(-1)
        if self.arrays is None:
            if np.any(b != 0):
                warnings.warn("mean-shape skeleton: betas ignored", MeanShapeWarning, stacklevel=3)
            return b
        n = self.arrays.shapedirs.shape[-1]
        if b.size > n:
            if np.any(b[n:] != 0):
                raise InputError(None, "betas", f"{b.size} betas given, the model uses {n}")
            b = b[:n]
        return np.pad(b, (0, n - b.size))

    def rest_joints(self, betas=None) -> np.ndarray:
        """Rest joint positions (J, 3), metres, model canonical frame (y-up), for shape ``betas`` (B,)."""
        if self.arrays is None:
            self._betas(betas)
            return sk.mean_shape_rest_joints(self.model_type)
        a = self.arrays
        v = a.v_template + a.shapedirs @ self._betas(betas)
        return a.J_regressor @ v

    def hand_mean(self) -> np.ndarray | None:
        """(30, 3) rad: the mean hand added to hand rotations (zeros when flat_hand_mean or no files)."""
        if self.model_type == "smpl":
            return None
        if self.flat_hand_mean or self.arrays is None or self.arrays.hands_mean is None:
            return np.zeros((2 * _N_HAND, 3))
        return np.concatenate(self.arrays.hands_mean).reshape(2 * _N_HAND, 3)

    # ------------------------------------------------------------------------------------------------ poses
    def full_pose(self, global_orient, body_pose, left_hand_pose=None, right_hand_pose=None, jaw_pose=None,
                  leye_pose=None, reye_pose=None) -> np.ndarray:
        """Assemble smplx-style parameter blocks into the full pose (T, J, 3) axis-angle [rad].

        ``global_orient`` (T, 3); ``body_pose`` (T, 63) or (T, 21, 3) (SMPL: (T, 69) incl. the hand joints);
        hand poses (T, 45) axis-angle or (T, num_pca_comps) PCA coefficients when ``use_pca``; jaw/eyes (T, 3).
        The hand mean is NOT added here (``forward`` adds it, as smplx does).
        """
        go = np.asarray(global_orient, dtype=np.float64).reshape(-1, 1, 3)
        T = go.shape[0]
        nb = 23 if self.model_type == "smpl" else 21
        body = np.asarray(body_pose, dtype=np.float64).reshape(T, -1, 3)
        if body.shape[1] != nb:
            raise InputError(None, "body_pose", f"expected {nb} joints x 3 for {self.model_type}, got {body.shape}")
        parts = [go, body]
        if self.model_type == "smpl":
            return np.concatenate(parts, axis=1)
        hands = [self._hand_aa(h, side, T) for side, h in ((0, left_hand_pose), (1, right_hand_pose))]
        if self.model_type == "smplx":
            for p in (jaw_pose, leye_pose, reye_pose):
                parts.append(np.zeros((T, 1, 3)) if p is None else np.asarray(p, np.float64).reshape(T, 1, 3))
        return np.concatenate(parts + hands, axis=1)

    def _hand_aa(self, h, side: int, T: int) -> np.ndarray:
        if h is None:
            return np.zeros((T, _N_HAND, 3))
        h = np.asarray(h, dtype=np.float64).reshape(T, -1)
        if self.use_pca:
            if self.arrays is None or self.arrays.hands_components is None:
                raise InputError(None, "hand_pose", "PCA hand poses need the licensed model files (hand PCA basis)")
            comps = self.arrays.hands_components[side][: h.shape[1]]
            h = h @ comps
        if h.shape[1] != 3 * _N_HAND:
            raise InputError(None, "hand_pose", f"expected 45 axis-angle values per hand, got {h.shape[1]}")
        return h.reshape(T, _N_HAND, 3)

    def _with_mean(self, pose: np.ndarray) -> np.ndarray:
        pose = np.asarray(pose, dtype=np.float64)
        if pose.ndim != 3 or pose.shape[1:] != (self.num_joints, 3):
            raise InputError(None, "pose", f"expected (T, {self.num_joints}, 3) for {self.model_type}, "
                                           f"got {pose.shape}")
        mean = self.hand_mean()
        if mean is not None and np.any(mean != 0):
            first = 22 if self.model_type == "smplh" else 25
            pose = pose.copy()
            pose[:, first:first + 2 * _N_HAND] += mean
        return pose

    # ------------------------------------------------------------------------------------------------ kinematics
    def forward(self, pose, trans=None, betas=None, *, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
        """Joints-only path: rest joints from ``betas`` once, then batched rigid FK over all frames.

        Args: pose (T, J, 3) axis-angle [rad] (full model layout, see ``full_pose``); trans (T, 3) [m] or None;
        betas (B,). Returns joints (T, J, 3) [m] and global joint rotations (T, J, 4) wxyz, in the parameters'
        frame. Equals smplx's first J output joints (``skeleton_kind == "model"``).
        """
        pose = self._with_mean(pose)
        return forward_kinematics(pose, self.rest_joints(betas), self.parents, trans, dtype=dtype)

    def vertices(self, pose, trans=None, betas=None, *, pose_correctives: bool = True, chunk: int = 512,
                 device: str = "cpu", backend: str = "auto", corrective_precision: str = "auto",
                 out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Full-vertex path (LBS equal to smplx's): vertices (T, V, 3) and joints (T, J, 3), metres, float32.

        ``pose`` (T, J, 3) rad, ``trans`` (T, 3) m, ``betas`` (B,): as :meth:`forward`. ``pose_correctives=False``
        skips the pose blend shapes (a few mm; faster). ``backend`` "cpu" (numpy + sparse skinning), "torch"
        (dense, any ``device``) or "auto" (cpu on CPU, torch otherwise). Needs model files.
        ``corrective_precision`` (cpu backend): "fp32" exact float32 pose-corrective GEMM; "bf16" bfloat16 inputs
        with float32 accumulation (~2x faster; error ~0.4 % of the largest corrective offset: 40 µm max on the
        synthetic SMPL-X, ~0.1 mm for 3 cm correctives); "auto" = "bf16" on CPUs with native bfloat16 (avx512_bf16/AMX), else "fp32"
        (see :mod:`interprior.body_models.lbs`). The torch backend is always float32. ``out``: optional float32
        (T, V, 3) C-contiguous array the vertices are written into (reuse it across calls to skip page faults).
        """
        from interprior.body_models.lbs import SkinningCache, lbs_cpu, lbs_torch

        if self.arrays is None:
            raise InputError(None, "body_models", "vertices need the licensed model files (skeleton_kind is "
                                                  "'mean_shape'); pass --body-models DIR")
        pose = self._with_mean(pose)
        a = self.arrays
        b = self._betas(betas)
        v_shaped = a.v_template + a.shapedirs @ b
        rest = a.J_regressor @ v_shaped
        if self._skin is None:
            self._skin = SkinningCache(a.posedirs, a.weights)
        if backend == "auto":
            backend = "cpu" if device == "cpu" else "torch"
        kw = dict(pose_correctives=pose_correctives, chunk=chunk, out=out)
        if backend == "cpu":
            return lbs_cpu(self._skin, pose, trans, v_shaped, rest, self.parents,
                           corrective_precision=corrective_precision, **kw)
        if backend == "torch":
            return lbs_torch(self._skin, pose, trans, v_shaped, rest, self.parents, device=device, **kw)
        raise ValueError(f"backend must be 'auto', 'cpu' or 'torch', got {backend!r}")

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64 triangle indices (model files only)."""
        if self.arrays is None:
            raise InputError(None, "body_models", "faces need the licensed model files")
        return self.arrays.faces

    # ------------------------------------------------------------------------------------------------ smplx
    def smplx_module(self, cache_dir: str | os.PathLike | None = None):
        """The equivalent ``smplx`` torch module (built from the sanitised arrays; never unpickles user files)."""
        if self.arrays is None:
            raise InputError(None, "body_models", "smplx needs the licensed model files")
        if self._smplx is None:
            self._smplx = _make_smplx(self, cache_dir)
        return self._smplx

    def describe(self) -> dict:
        """Provenance record for output files (what was used to compute joints)."""
        return {"model_type": self.model_type, "gender": self.gender, "skeleton": self.skeleton_kind,
                "num_betas": int(self.num_betas), "flat_hand_mean": bool(self.flat_hand_mean),
                "use_pca": bool(self.use_pca), "source": str(self.source) if self.source else None}


def _trim_arrays(raw: dict, path: Path, model_type: str, num_betas: int, num_pca_comps: int,
                 use_pca: bool) -> ModelArrays:
    nj = len(sk.JOINT_NAMES[model_type])
    v = np.asarray(raw["v_template"], dtype=np.float64)
    sd = np.asarray(raw["shapedirs"], dtype=np.float64)
    if sd.ndim == 2:
        sd = sd[:, :, None]
    Jr = np.asarray(raw["J_regressor"], dtype=np.float64)
    w = np.asarray(raw["weights"], dtype=np.float64)
    if Jr.shape != (nj, v.shape[0]) or w.shape != (v.shape[0], nj):
        raise InputError(path, "J_regressor", f"shapes {Jr.shape}/{w.shape} do not fit a {model_type} model "
                                              f"with {nj} joints and {v.shape[0]} vertices")
    kt = np.asarray(raw["kintree_table"]).astype(np.int64)[0]
    if not np.array_equal(kt[1:], sk.PARENTS[model_type][1:]):
        raise InputError(path, "kintree_table", f"parents differ from the standard {model_type} tree")
    # smplx: SMPL-X stores shape (300) + expression (100) dirs; fewer than 300 means 10 shape + 10 expression
    if model_type == "smplx":
        n_shape = 300 if sd.shape[-1] >= 400 else 10
    else:
        n_shape = sd.shape[-1]
    nb = min(num_betas, n_shape)
    if nb < num_betas:
        warnings.warn(f"{path}: model has {n_shape} shape components, using {nb} of the {num_betas} requested",
                      stacklevel=3)
    pd = np.asarray(raw["posedirs"], dtype=np.float64)
    posedirs = pd.reshape(-1, pd.shape[-1]).T  # (P, 3V), smplx layout
    comps = mean = None
    if model_type != "smpl":
        if "hands_componentsl" in raw and "hands_meanl" in raw:
            comps = (np.asarray(raw["hands_componentsl"], np.float64), np.asarray(raw["hands_componentsr"], np.float64))
            mean = (np.asarray(raw["hands_meanl"], np.float64).reshape(-1),
                    np.asarray(raw["hands_meanr"], np.float64).reshape(-1))
        elif use_pca:
            raise InputError(path, "hands_componentsl", "PCA hands requested but the file has no hand PCA basis")
        else:
            warnings.warn(f"{path}: no hands_mean/hands_components (AMASS-style file): hands are flat",
                          stacklevel=3)
    return ModelArrays(v_template=v, shapedirs=np.ascontiguousarray(sd[:, :, :nb]), posedirs=posedirs,
                       J_regressor=Jr, weights=w, faces=np.asarray(raw["f"]).astype(np.int64),
                       hands_components=comps, hands_mean=mean)


def _make_smplx(bm: BodyModel, cache_dir):
    """Build the smplx module from sanitised arrays: SMPL/SMPL-H via ``data_struct``, SMPL-X via a cached npz."""
    import smplx
    from smplx.utils import Struct

    raw = read_model_arrays(bm.source)
    raw = {k: v for k, v in raw.items() if v.dtype != object}
    nb = int(bm.num_betas)
    common = dict(gender=bm.gender, num_betas=nb, batch_size=1)
    if bm.model_type == "smpl":
        return smplx.SMPL(model_path=str(bm.source), data_struct=Struct(**raw), **common)
    hand = dict(flat_hand_mean=bm.flat_hand_mean, use_pca=bm.use_pca, num_pca_comps=bm.num_pca_comps)
    if "hands_componentsl" not in raw:
        eye = np.eye(45)
        raw.update(hands_componentsl=eye, hands_componentsr=eye, hands_meanl=np.zeros(45), hands_meanr=np.zeros(45))
    if bm.model_type == "smplh":
        return smplx.SMPLH(model_path=str(bm.source), data_struct=Struct(**raw), **common, **hand)
    digest = hashlib.sha1(f"{bm.source.resolve()}:{bm.source.stat().st_mtime_ns}".encode()).hexdigest()[:16]
    root = Path(cache_dir or os.environ.get("INTERPRIOR_CACHE", Path.home() / ".cache" / "interprior"))
    out = root / "body_models" / f"SMPLX_{bm.gender.upper()}_{digest}.npz"
    if not out.exists():
        from interprior.atomic import atomic_path

        out.parent.mkdir(parents=True, exist_ok=True)
        for k in ("lmk_faces_idx", "lmk_bary_coords"):
            raw.setdefault(k, np.zeros((0,) if k == "lmk_faces_idx" else (0, 3)))
        with atomic_path(out) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **raw)
    return smplx.SMPLX(model_path=str(out), ext="npz", use_face_contour=False, **common, **hand)
