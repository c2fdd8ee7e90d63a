"""InterMimic .pt converter on the real fixture files (../shared/fixtures/intermimic)."""

from __future__ import annotations

import numpy as np
import pytest
from interprior.datasets import intermimic as im
from interprior.datasets.assemble import hinge_angles, hinge_to_local_quats, local_quats
from interprior.datasets.common import ConvertOptions, SourceItem, posed_vertices

from interprior.errors import InputError
from interprior.geometry import rotations as R
from tests.conftest import fixture_path

NEW = ("intermimic", "OMOMO_new", "sub2_largetable_000.pt")
NEW2 = ("intermimic", "OMOMO_new", "sub2_woodchair_010.pt")
OLD = ("intermimic", "OMOMO", "sub8_plasticbox_005.pt")
RET = ("intermimic", "OMOMO_retarget", "sub2_largetable_000.pt")


def _convert(parts, **opts):
    p = fixture_path(*parts)
    item = SourceItem(key=p.stem, path=str(p), info={"root": str(p.parents[1])})
    return im.convert(item, ConvertOptions(**opts))


def _rot_err(a, b):
    """Largest quaternion difference up to sign (q and -q are one rotation)."""
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


@pytest.mark.parametrize("parts", [NEW, NEW2, RET])
def test_round_trip_to_1e6(parts):
    raw = im.load_tensor(fixture_path(*parts)).astype(np.float64)
    conv = _convert(parts)
    seq = conv.sequences[0]
    import hashlib

    assert seq.meta.source_sha256 == hashlib.sha256(fixture_path(*parts).read_bytes()).hexdigest()
    skip = 1 if parts is RET else 0
    raw = raw[skip:]
    back = im.to_tensor(seq).astype(np.float64)
    for sl in (im.ROOT_POS, im.BODY_POS, im.OBJ_POS):  # positions (m)
        assert np.abs(back[:, sl] - raw[:, sl]).max() < 1e-6
    for sl in (im.ROOT_ROT, im.OBJ_ROT, im.BODY_ROT):  # xyzw -> wxyz -> xyzw
        a, b = back[:, sl].reshape(len(raw), -1, 4), raw[:, sl].reshape(len(raw), -1, 4)
        assert _rot_err(a, b) < 1e-6
    # the stored 153 hinge angles reproduce the file's exp-map dof (file-internal consistency is 2.1e-6 rad)
    q_file = R.axis_angle_to_quat(raw[:, im.DOF_POS].reshape(len(raw), 51, 3))
    assert seq.human.dof_pos.shape == (len(raw), 153)
    assert np.max(R.quat_angle_between(hinge_to_local_quats(seq.human.dof_pos), q_file)) < 5e-6
    assert np.array_equal(back[:, im.CONTACT_HUMAN], raw[:, im.CONTACT_HUMAN])
    assert np.array_equal(back[:, im.CONTACT_OBJ], raw[:, im.CONTACT_OBJ])
    # the hand-checked row-0 values of formats.md §8.2, now wxyz
    if parts is NEW:
        np.testing.assert_allclose(seq.human.root_pos[0], [0.0246, -0.9114, 1.0383], atol=1e-4)
        np.testing.assert_allclose(seq.human.root_quat[0], [-0.7063, 0.0574, 0.0346, 0.7048], atol=1e-4)


@pytest.mark.parametrize("parts", [NEW, OLD, RET])
def test_dof_layout_exp_map_to_hinges_and_back(parts):
    """The file's 51 exp-maps -> hinge angles (intrinsic XYZ Euler) -> exp-maps again, to 1e-6, and the file's
    body rotations compose from them (formats.md §5.9 item 5: <= 2.1e-6 rad)."""
    raw = im.load_tensor(fixture_path(*parts)).astype(np.float64)
    raw = raw[im.leading_zero_rows(raw):]
    t = im.split_tensor(raw, "x")
    q_file = R.axis_angle_to_quat(t.dof_exp)
    euler = R.quat_to_euler(q_file, "XYZ").reshape(len(raw), 153)
    q_back = hinge_to_local_quats(euler)
    assert _rot_err(q_back, q_file) < 1e-6
    # hinge angles computed from the body rotations agree with the stored dof
    assert np.max(R.quat_angle_between(hinge_to_local_quats(hinge_angles(t.body_quat)), q_file)) < 5e-6
    assert np.max(R.quat_angle_between(local_quats(t.body_quat), q_file)) < 5e-6


def test_retarget_row0_dropped():
    conv = _convert(RET)
    seq = conv.sequences[0]
    assert seq.num_frames == 152 and seq.meta.extra["skipped_leading_rows"] == 1
    np.testing.assert_allclose(seq.human.root_pos[0], [0.0292, -0.8998, 1.0320], atol=1e-4)
    assert np.all(np.abs(np.linalg.norm(seq.human.body_quat, axis=-1) - 1) < 1e-5)


def test_finger_defect_detected_and_new_files_pass():
    old = im.split_tensor(im.load_tensor(fixture_path(*OLD)), "x")
    det = im.finger_defect(old.body_pos)
    assert det["defective"] and det["max_reach_m"] > 0.6 and det["max_bone_std_m"] > 0.1
    for parts in (NEW, NEW2, RET):
        raw = im.load_tensor(fixture_path(*parts))
        t = im.split_tensor(raw[im.leading_zero_rows(raw):], "x")
        assert not im.finger_defect(t.body_pos)["defective"]
    # L_Index1 sits at the head in the defective file (formats.md §8.2: 0.0252 m from Head)
    names = im.INTERMIMIC_BODY_NAMES
    li, head, lw = names.index("L_Index1"), names.index("Head"), names.index("L_Wrist")
    assert abs(np.linalg.norm(old.body_pos[0, li] - old.body_pos[0, head]) - 0.0252) < 1e-4
    assert abs(np.linalg.norm(old.body_pos[0, li] - old.body_pos[0, lw]) - 0.7633) < 1e-4


def test_finger_defect_refused_or_repaired():
    with pytest.raises(InputError) as exc:
        _convert(OLD, finger_defect="refuse")
    assert "finger" in exc.value.reason and exc.value.path.endswith("sub8_plasticbox_005.pt")
    conv = _convert(OLD)
    seq = conv.sequences[0]
    assert seq.meta.extra["finger_defect"] == "repaired"
    names = im.INTERMIMIC_BODY_NAMES
    bp = seq.human.body_pos.astype(np.float64)
    for side in "LR":
        d = np.linalg.norm(bp[:, names.index(f"{side}_Index1")] - bp[:, names.index(f"{side}_Wrist")], axis=-1)
        assert 0.08 < d.min() and d.max() < 0.15  # a real index finger (0.10-0.12 m in the good files)
    par = im.INTERMIMIC_PARENTS
    bone = np.linalg.norm(bp[:, 1:] - bp[:, par[1:]], axis=-1)
    assert bone.std(axis=0).max() < 1e-4  # every bone rigid again


def test_right_thumb_rebuild_matches_a_correct_file():
    """Knock out the right thumb of a correct file and rebuild it the way the repair does: within 1.5 cm."""
    raw = im.load_tensor(fixture_path(*NEW))
    t = im.split_tensor(raw, "x")
    # a synthetic defective file: slot s holds the true body whose SMPL-X id equals SMPLH_TO_INTERMIMIC[s]
    broken = t.body_pos.copy()
    have = im.DEFECT_SOURCE_SLOT >= 0
    broken[:, im.DEFECT_SOURCE_SLOT[have]] = t.body_pos[:, have]
    fixed = im.repair_fingers(broken, t.body_quat)
    err = np.linalg.norm(fixed - t.body_pos, axis=-1)
    assert err[:, have].max() < 1e-7  # moved back exactly
    assert err[:, ~have].max() < 0.015  # mirrored-left-thumb FK for the lost right thumb


def test_object_vertices_identical_before_and_after():
    p = fixture_path(*NEW)
    conv = _convert(NEW)
    seq = conv.sequences[0]
    mesh = conv.objects["intermimic:largetable"]
    from interprior.datasets.common import load_mesh

    v, _ = load_mesh(p.parents[1] / "assets" / "objects" / "largetable" / "largetable.obj")
    t = im.split_tensor(im.load_tensor(p), "x")
    m = R.quat_to_matrix(t.obj_quat)
    before = np.einsum("tij,vj->tvi", m[::10], v) + t.obj_pos[::10, None]
    after = posed_vertices(mesh, seq.object.pos[::10].astype(np.float64), seq.object.quat[::10].astype(np.float64))
    assert np.abs(before - after).max() < 1e-5
    assert np.abs(mesh.vertices.mean(axis=0)).max() < 1e-6
    pts = mesh.extra["source_sample_points"]  # every sample point is a mesh vertex (fixtures README §2.3: s = 46)
    assert pts.shape == (340, 3) and np.abs(pts - mesh.vertices[46 * np.arange(340)]).max() < 1e-6


def test_bad_inputs_name_file_and_field(tmp_path):
    import torch

    good = im.load_tensor(fixture_path(*NEW))
    cases = {
        "shape": torch.zeros(10, 500),
        "nan": torch.from_numpy(np.where(np.arange(591) == 5, np.nan, good[:10])),
        "quat": torch.from_numpy(np.concatenate([good[:5, :3], good[:5, 3:7] * 2, good[:5, 7:]], axis=1)),
        "contact": torch.from_numpy(np.concatenate([good[:5, :331], good[:5, 331:383] + 0.5, good[:5, 383:]], 1)),
    }
    for name, tensor in cases.items():
        path = tmp_path / f"sub2_largetable_{name}.pt"
        torch.save(tensor, path)
        with pytest.raises(InputError) as exc:
            im.convert_tensor(im.load_tensor(path), path, ConvertOptions(), None, sequence_id="x")
        assert exc.value.path == str(path) and exc.value.field
    trunc = tmp_path / "sub2_largetable_trunc.pt"
    trunc.write_bytes(fixture_path(*NEW).read_bytes()[:5000])
    with pytest.raises(InputError) as exc:
        im.load_tensor(trunc)
    assert str(trunc) in str(exc.value)
    (tmp_path / "v").mkdir()
    unknown = tmp_path / "v" / "sub2_unknownthing_000.pt"
    torch.save(torch.from_numpy(good), unknown)
    item = SourceItem(key="k", path=str(unknown), info={"root": str(tmp_path)})
    with pytest.raises(InputError) as exc:  # a missing mesh
        im.convert(item, ConvertOptions(objects_dir=str(tmp_path)))
    assert "unknownthing" in exc.value.reason and exc.value.field == "object"


# ------------------------------------------------------------------------ compiled split vs the numpy reference
ALL = (NEW, NEW2, OLD, RET)


def _blocks(t):
    return {f: np.asarray(getattr(t, f)) for f in im.Tensor591.__dataclass_fields__}


@pytest.mark.parametrize("parts", ALL)
def test_compiled_split_equals_numpy_split(parts):
    """Every block of the compiled split equals the numpy split of the same rows bit for bit (positions as the
    file's float32, the numpy path's float64 of them), and the finger and root measures agree to 1e-12 m."""
    fast = im._kernels()
    if fast is None:
        pytest.skip("numba not installed")
    raw = im.load_tensor(fixture_path(*parts))
    bad, skip = fast.scan_kernel(raw)
    assert bad == 0 and skip == im.leading_zero_rows(raw) == (1 if parts is RET else 0)
    t1, d1, r1 = im._split_compiled(fast, raw, skip, "x")
    t0, d0, r0 = im._split_numpy(raw[skip:], "x")
    b0, b1 = _blocks(t0), _blocks(t1)
    for name in b0:
        assert b1[name].shape == b0[name].shape, name
        assert np.array_equal(b1[name].astype(b0[name].dtype), b0[name]), name
    numpy_defect = im._finger_defect_numpy(t0.body_pos)
    assert d1["defective"] == d0["defective"] == numpy_defect["defective"] == (parts is OLD)
    for key in ("max_reach_m", "max_bone_std_m"):
        assert abs(d1[key] - numpy_defect[key]) < 1e-12
    assert abs(r1 - r0) < 1e-12 and r1 < 1e-6


def test_compiled_finger_repair_equals_numpy_repair():
    """The compiled finger repair gives the numpy reference's bytes on the defective fixture file and on random
    tracks (1 to 5000 frames), and the repaired fixture passes the defect check."""
    from interprior.datasets import intermimic_fingers as F

    fast = im._kernels()
    if fast is None:
        pytest.skip("numba not installed")
    raw = im.load_tensor(fixture_path(*OLD))
    t, defect, _ = im._split_compiled(fast, raw, 0, "x")
    assert defect["defective"]
    g = np.random.default_rng(3)
    cases = [(t.body_pos.astype(np.float64), t.body_quat)]
    cases += [(g.normal(size=(n, 52, 3)), R.quat_normalize(g.normal(size=(n, 52, 4)))) for n in (1, 2, 150, 5000)]
    for bp, bq in cases:
        got = F.repair_fingers(bp, bq)
        assert got.dtype == np.float64 and got.tobytes() == F._repair_fingers_numpy(bp, bq).tobytes()
    assert not F.finger_defect(F.repair_fingers(*cases[0]))["defective"]


def test_compiled_hinge_angles_match_numpy_euler():
    raw = im.load_tensor(fixture_path(*NEW)).astype(np.float64)
    exp = raw[:, im.DOF_POS].reshape(len(raw), 51, 3)
    ref = im.euler_xyz(R.axis_angle_to_quat(exp)).reshape(len(raw), -1).astype(np.float32)
    got = im._hinge_angles(exp)
    assert got.dtype == np.float32 and got.shape == (len(raw), 153)
    ulp = np.abs(got.view(np.int32).astype(np.int64) - ref.view(np.int32).astype(np.int64))
    assert ulp.max() <= 2  # numpy's and libm's sin/cos differ by float64 ulps, float32 rounding hides them


def _broken(good, name):
    """A copy of a good (T, 591) tensor with one defect, and the field its error must name."""
    a = good.copy()
    if name == "pad":
        a[3, 8] = 1.0
        return a, "columns 7:9"
    if name == "pad2":
        a[4, 327] = 1.0
        return a, "columns 325:330"
    if name == "inner_zero":
        a[5, im.POSE_COLS] = 0.0
        return a, "row 5"
    if name == "inner_zero_after_skip":  # a leading zero row is dropped; the error still names the file's row
        a[0, im.POSE_COLS] = 0.0
        a[5, im.POSE_COLS] = 0.0
        return a, "row 5"
    if name == "root_quat":
        a[2, 3:7] *= 1.01
        return a, "root_rot (cols 3:7)"
    if name == "obj_quat":
        a[2, 321:325] *= 0.98
        return a, "obj_rot (cols 321:325)"
    if name == "body_quat":
        a[7, 400] += 0.1
        return a, "body_rot (cols 383:591)"
    if name == "contact_human":
        a[1, 340] = 2.0
        return a, "contact_human (cols 331:383)"
    if name == "contact_obj":
        a[1, im.CONTACT_OBJ] = -1.0
        return a, "contact_obj (col 330)"
    a[6, 0] += 0.01  # root position off body 0
    return a, "root_pos (cols 0:3)"


@pytest.mark.parametrize("name", ["pad", "pad2", "inner_zero", "inner_zero_after_skip", "root_quat", "obj_quat", "body_quat",
                                  "contact_human", "contact_obj", "root"])
def test_compiled_and_numpy_paths_refuse_alike(name, monkeypatch):
    """Each defect is refused naming its field, identically by the compiled and the numpy path."""
    good = im.load_tensor(fixture_path(*NEW))[:20]
    bad, field = _broken(good, name)
    errors = []
    for kernels in (im._kernels, lambda: None):
        monkeypatch.setattr(im, "_kernels", kernels)
        with pytest.raises(InputError) as exc:
            im.convert_tensor(bad, "f.pt", ConvertOptions(), None, sequence_id="x")
        errors.append((exc.value.path, exc.value.field, exc.value.reason))
    assert errors[0][1] == field and errors[0][0] == "f.pt"
    if name.endswith("quat"):  # |norm - 1| sums the components in another order: the same to 3 digits
        assert errors[0][2].split("up to")[0] == errors[1][2].split("up to")[0] and errors[0][1] == errors[1][1]
    else:
        assert errors[0] == errors[1]


def test_numpy_fallback_converts_alike(monkeypatch):
    """Without the compiled kernels (numba missing) a conversion gives the same arrays (<= 2 float32 ulp)."""
    fast = _convert(OLD, canonicalize_heading=True)
    monkeypatch.setattr(im, "_kernels", lambda: None)
    monkeypatch.setattr(im.R, "_numba_kernels", lambda: None)
    slow = _convert(OLD, canonicalize_heading=True)
    a, b = fast.sequences[0], slow.sequences[0]
    assert a.meta.extra == b.meta.extra and fast.notes == slow.notes
    for track in ("human", "object"):
        for f, x in vars(getattr(a, track)).items():
            if isinstance(x, np.ndarray):
                y = getattr(getattr(b, track), f)
                assert x.dtype == y.dtype and x.shape == y.shape, f
                np.testing.assert_array_max_ulp(x, y, maxulp=2)
    assert np.array_equal(a.contact.body, b.contact.body) and np.array_equal(a.contact.object, b.contact.object)


def test_discover_order_and_mesh_memo(shared_fixtures):
    src = shared_fixtures / "intermimic"
    items = im.discover(src, ConvertOptions())
    assert [it.path for it in items] == [str(p) for p in sorted(src.rglob("*.pt"))]
    assert [it.key for it in items] == [f"{p.parent.name}/{p.stem}" for p in sorted(src.rglob("*.pt"))]
    a, b = _convert(NEW).objects["intermimic:largetable"], _convert(NEW).objects["intermimic:largetable"]
    assert a is not b and a.attrs is not b.attrs and a.extra is not b.extra  # per-sequence copies of one memo
    a.attrs["mutated"] = 1
    assert "mutated" not in _convert(NEW).objects["intermimic:largetable"].attrs
    assert not a.extra["source_sample_points"].flags.writeable  # shared: read-only


def test_discover_order_matches_rglob_on_awkward_names(tmp_path):
    """Folder names whose string order differs from their path-component order ('-' < '/' < '_'), nested
    folders, a folder named like a tensor, and the split filter."""
    for rel in ("a/sub1_x_000.pt", "a-b/sub1_y_000.pt", "a_b/sub1_z_000.pt", "a/b/sub16_w_001.pt",
                "a.c/sub2_q_1.pt", "Z/s_t_0.pt", "a/notes.txt"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"0" * 4728)
    (tmp_path / "dir.pt").mkdir()  # not a file: not a task
    want = [p for p in sorted(tmp_path.rglob("*.pt")) if p.is_file()]
    items = im.discover(tmp_path, ConvertOptions())
    assert [it.path for it in items] == [str(p) for p in want]
    assert items[0].frames_hint == 2 and items[0].info == {"root": str(tmp_path)}
    assert [it.key for it in im.discover(tmp_path, ConvertOptions(split="test"))] == ["b/sub16_w_001"]
