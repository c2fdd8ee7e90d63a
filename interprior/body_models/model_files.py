"""Finding and safely reading the user's licensed SMPL / SMPL-H / SMPL-X model files.

Folder layout (the standard ``smplx`` layout, given by ``--body-models DIR`` or ``INTERPRIOR_BODY_MODELS``)::

    DIR/smpl/SMPL_{NEUTRAL,MALE,FEMALE}.{pkl,npz}     (also the original basicModel_*_lbs_10_207_0_v1.*.pkl names)
    DIR/smplh/SMPLH_{MALE,FEMALE,NEUTRAL}.{pkl,npz}   (MANO v1.2 SMPLH_male.pkl spelling accepted too)
    DIR/smplx/SMPLX_{NEUTRAL,MALE,FEMALE}.{npz,pkl}
    DIR/<type>/<gender>/model.npz                     (the AMASS / human_body_prior layout, e.g. smplh/male/model.npz)

Files are never unpickled with plain pickle: ``.pkl`` goes through :func:`interprior.safe_load.load_pickle`
(restricted unpickler; legacy chumpy ``Ch`` objects and scipy sparse matrices come back as plain data and are
converted to arrays here, so chumpy need not be installed), ``.npz`` is read with ``allow_pickle=False``
(object-array entries such as ``part2num`` are skipped: nothing needs them).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from interprior.errors import InputError

ENV_VAR = "INTERPRIOR_BODY_MODELS"
_PREFIX = {"smpl": "SMPL", "smplh": "SMPLH", "smplx": "SMPLX"}
_LEGACY_SMPL = {
    "neutral": ("basicModel_neutral_lbs_10_207_0_v1.0.0.pkl", "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl"),
    "male": ("basicmodel_m_lbs_10_207_0_v1.0.0.pkl", "basicmodel_m_lbs_10_207_0_v1.1.0.pkl",
             "basicModel_m_lbs_10_207_0_v1.0.0.pkl"),
    "female": ("basicModel_f_lbs_10_207_0_v1.0.0.pkl", "basicmodel_f_lbs_10_207_0_v1.1.0.pkl"),
}  # fmt: skip

REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


def resolve_body_models_dir(body_models_dir: str | os.PathLike | None = None) -> Path | None:
    """The body-model folder: the argument, else ``$INTERPRIOR_BODY_MODELS``, else None (no model files)."""
    d = body_models_dir if body_models_dir is not None else os.environ.get(ENV_VAR) or None
    if d is None:
        return None
    p = Path(d).expanduser()
    if not p.is_dir():
        raise InputError(p, None, f"body-model folder does not exist (from {'argument' if body_models_dir else ENV_VAR})")
    return p


def candidate_paths(root: Path, model_type: str, gender: str) -> list[Path]:
    """Every file name accepted for (model_type, gender) under ``root``, in search order."""
    pre, g = _PREFIX[model_type], gender.lower()
    out = []
    for folder in (root / model_type, root):
        for ext in ("npz", "pkl"):
            out += [folder / f"{pre}_{g.upper()}.{ext}", folder / f"{pre}_{g}.{ext}"]
    out += [root / model_type / g / "model.npz", root / model_type / g / "model.pkl"]
    if model_type == "smpl":
        out += [folder / n for folder in (root / "smpl", root) for n in _LEGACY_SMPL.get(g, ())]
    return out


def find_model_file(root: Path, model_type: str, gender: str) -> Path | None:
    """First existing model file for (model_type, gender) under ``root``, or None."""
    if model_type not in _PREFIX:
        raise ValueError(f"model_type must be one of {tuple(_PREFIX)}, got {model_type!r}")
    for p in candidate_paths(root, model_type, gender):
        if p.is_file():
            return p
    return None


def _to_array(obj, path: Path, key: str) -> np.ndarray:
    """Plain ndarray from an ndarray, a scipy sparse matrix, or what the safe loader makes of a chumpy Ch."""
    if isinstance(obj, np.ndarray):
        return obj
    if hasattr(obj, "toarray"):  # scipy.sparse
        return np.asarray(obj.toarray())
    if isinstance(obj, dict):  # chumpy Ch reduced to its state dict
        for k in ("x", "r", "a"):
            if k in obj:
                return _to_array(obj[k], path, key)
    for attr in ("r", "x"):  # chumpy-like object with the value in .r / .x
        val = getattr(obj, attr, None)
        if val is not None and not callable(val):
            return _to_array(val, path, key)
        state = getattr(obj, "__dict__", {})
        if attr in state:
            return _to_array(state[attr], path, key)
    if isinstance(obj, (list, tuple, int, float)):
        return np.asarray(obj)
    raise InputError(path, key, f"cannot read {type(obj).__name__} as an array")


def read_model_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """All numeric arrays of a model file (``.npz`` or ``.pkl``), chumpy/sparse converted to ndarrays.

    Raises InputError naming the file and the missing/bad key when the file is not a body model.
    """
    path = Path(path)
    out: dict[str, np.ndarray] = {}
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                try:
                    out[k] = z[k]
                except ValueError:  # object array (pickled dict): not needed, never unpickled
                    continue
    elif path.suffix == ".pkl":
        from interprior.safe_load import load_pickle  # lazy: written by the reference-io area

        data = load_pickle(path)
        if not isinstance(data, dict):
            raise InputError(path, None, f"expected a dict of model arrays, got {type(data).__name__}")
        for k, v in data.items():
            k = k.decode("latin1") if isinstance(k, bytes) else str(k)
            if k == "interprior_synthetic":
                out[k] = np.array(v)
                continue
            if isinstance(v, (str, bytes)) or k in ("pose_training_info", "bs_style", "bs_type"):
                continue
            try:
                out[k] = _to_array(v, path, k)
            except InputError:
                if k in REQUIRED_KEYS or k.startswith("hands_"):
                    raise
    else:
        raise InputError(path, None, "body-model files must be .npz or .pkl")
    for k in REQUIRED_KEYS:
        if k not in out:
            raise InputError(path, k, "required body-model array is missing")
    return out
