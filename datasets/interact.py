"""InterAct unified sequences (``data/<ds>/sequences*/<id>/{human,object}.npz``) -> canonical sequences (§4).

The world is y-up with the floor at y = 0 (``G = Rx(+90°)``; the floor is kept, rule "source"); objects are posed
at the vertex centroid of the metric ``objects/<name>/<name>.obj`` (re-centred exactly here). The body model
follows the dataset folder (formats.md §4.2 table): BEHAVE SMPL-H/10, NeuralDome and IMHD SMPL-H/16, OMOMO
SMPL-X/16 (its 156-vector is ``[root, body, 90 zeros]`` in SMPL-H layout), CHAIRS SMPL-X/10, InterCap SMPL-X/10
with 12-PCA hands (decoded through the model's hand basis with ``--body-models``; otherwise left at rest, noted). GRAB (per-subject ``vtemp``) is refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry import rotations as R
from interprior.reference.schema import SequenceMeta

from .body import decode_pca_hands, rest_joints
from .common import (
    RX_PLUS_90,
    Converted,
    Converter,
    ConvertOptions,
    SourceItem,
    as_array,
    as_str,
    canonical_object,
    check_gender,
    load_mesh,
    load_npz,
    object_id,
    register,
    require,
    sha256_files,
)
from .smplseq import smpl_sequence

#: dataset folder -> (model type, number of betas, hand encoding)
MODELS = {
    "behave": ("smplh", 10, "axis_angle"), "neuraldome": ("smplh", 16, "axis_angle"),
    "imhd": ("smplh", 16, "axis_angle"), "omomo": ("smplx", 16, "zeros"), "chairs": ("smplx", 10, "none"),
    "intercap": ("smplx", 10, "pca12"),
}  # fmt: skip
SEQUENCE_FOLDERS = ("sequences", "sequences_canonical", "sequences_seg")


def _dataset_of(root: Path) -> str:
    name = root.name.lower()
    if name == "grab":
        raise InputError(root, "dataset", "GRAB sequences use per-subject vtemp instead of betas (not supported)")
    if name not in MODELS:
        raise InputError(root, "dataset", f"unknown InterAct dataset folder {root.name!r}; expected one of "
                                          f"{sorted(MODELS)} (data/<dataset>/sequences/...)")  # fmt: skip
    return name


def discover(src: Path, options: ConvertOptions) -> list[SourceItem]:
    """Every ``<id>/human.npz`` of the first existing folder of :data:`SEQUENCE_FOLDERS` under ``src``."""
    src = Path(src)
    if (src / "human.npz").is_file():
        seq_dirs, folder = [src], src.parent
    else:
        folder = next((src / f for f in SEQUENCE_FOLDERS if (src / f).is_dir()), None)
        if folder is None:
            raise InputError(src, None, f"expected data/<dataset>/ with one of {SEQUENCE_FOLDERS}")
        seq_dirs = sorted(p.parent for p in folder.glob("*/human.npz"))
    root = folder.parent
    ds = _dataset_of(root)
    test_ids = None
    for cand in (root / "test_seq.txt", root.parent / "test_seq.txt"):
        if cand.is_file():
            test_ids = {ln.strip() for ln in cand.read_text().splitlines() if ln.strip()}
            break
    if test_ids is None and options.split != "all":
        raise InputError(root, "split", f"--split {options.split}: no test_seq.txt next to {root} (InterAct's "
                                        "held-out list), so the official split is unknown")  # fmt: skip
    items = []
    for d in seq_dirs:
        split = None if test_ids is None else ("test" if d.name in test_ids else "train")
        if options.split != "all" and split != options.split:
            continue
        items.append(SourceItem(key=f"{ds}/{folder.name}/{d.name}", path=str(d / "human.npz"),
                                info={"root": str(root), "dataset": ds, "split": split, "variant": folder.name}))
    return items


def _first_line(path: Path) -> str | None:
    if not path.is_file():
        return None
    line = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    return line[0].split("#")[0].strip() or None if line else None


def convert(item: SourceItem, options: ConvertOptions) -> Converted:
    hpath = Path(item.path)
    seq_dir = hpath.parent
    opath = seq_dir / "object.npz"
    root = Path(item.info["root"])
    ds = item.info.get("dataset") or _dataset_of(root)
    model, nb, hands = MODELS[ds]
    h, o = load_npz(hpath), load_npz(opath)
    poses = as_array(require(h, "poses", hpath), hpath, "poses", (None, 156))
    T = poses.shape[0]
    if T < 1:
        raise InputError(hpath, "poses", "no frames")
    trans = as_array(require(h, "trans", hpath), hpath, "trans", (T, 3))
    betas = as_array(require(h, "betas", hpath), hpath, "betas", (nb,))
    gender = check_gender(as_str(require(h, "gender", hpath), hpath, "gender"), hpath)
    angles = as_array(require(o, "angles", opath), opath, "angles", (T, 3))
    otrans = as_array(require(o, "trans", opath), opath, "trans", (T, 3))
    obj = as_str(require(o, "name", opath), opath, "name")
    mpath = root / "objects" / obj / f"{obj}.obj"
    if not mpath.is_file():
        raise InputError(opath, "name", f"unknown object {obj!r}: {mpath} not found")
    v, f = load_mesh(mpath)
    mesh, c = canonical_object(object_id(f"interact_{ds}", obj), v, f, mpath, G=RX_PLUS_90)
    rot = R.axis_angle_to_matrix(angles)
    pos = otrans + np.einsum("tij,j->ti", rot, c)  # exact re-centring (c ~ 0 for InterAct meshes)

    notes = []
    p52 = poses.reshape(T, 52, 3)
    if model == "smplx":
        pose = np.zeros((T, 55, 3))
        pose[:, :22] = p52[:, :22]
        if hands == "pca12":  # InterCap: 12 PCA coefficients per hand at 66:78 and 78:90, flat mean
            decoded = decode_pca_hands("smplx", gender, options.body_models_dir, nb, pose, poses[:, 66:78],
                                       poses[:, 78:90])  # fmt: skip
            if decoded is None:
                notes.append("12-PCA hands cannot be decoded without model files: hands at rest")
            else:
                pose = decoded
        elif hands != "none":
            pose[:, 25:55] = p52[:, 22:52]
    else:
        pose = p52
    rest, kind = rest_joints(model, gender, betas, options.body_models_dir, flat_hand_mean=True)
    meta = SequenceMeta(dataset=f"interact_{ds}", source_file=str(hpath), source_sha256=sha256_files([hpath, opath]),
                        subject=seq_dir.name.split("_")[0], gender=gender, object_id=mesh.object_id, fps=30.0,
                        text=_first_line(seq_dir / "text.txt"), action=_first_line(seq_dir / "action.txt"),
                        split=item.info.get("split"), extra={"source_variant": item.info.get("variant", "")})
    seq = smpl_sequence(sequence_id=f"interact:{ds}:{seq_dir.name}", meta=meta, model_type=model, pose=pose,
                        trans=trans, betas=betas, rest=rest, skeleton_kind=kind, G=RX_PLUS_90, mesh=mesh,
                        obj_pos=pos, obj_rot=rot, options=options, floor="source", gender=gender)  # fmt: skip
    return Converted(sequences=[seq], objects={mesh.object_id: mesh}, notes=notes)


register(Converter("interact", discover, convert, help="InterAct unified human.npz/object.npz sequences"))
