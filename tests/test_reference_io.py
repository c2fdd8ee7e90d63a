"""Reference format v1 io: round trip of every field, windows, version check, merge, in-place updates."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from interprior.errors import FormatVersionError, InputError
from interprior.procedural import demo_corpus
from interprior.reference import io
from interprior.reference import schema as S
from interprior.reference.index import INDEX_GROUP


def _full_corpus(n: int = 2) -> S.Corpus:
    """Procedural clips with every optional field filled (dof_pos, betas, SMPL params, contacts, extras)."""
    c = demo_corpus(n, seed=3)
    rng = np.random.default_rng(0)
    for k, seq in enumerate(c.sequences.values()):
        T, B = seq.num_frames, seq.human.body_pos.shape[1]
        seq.human.dof_pos = rng.normal(size=(T, 153)).astype(np.float32)
        seq.human.betas = rng.normal(size=16).astype(np.float32)
        seq.human.smpl_pose = rng.normal(size=(T, 52, 3)).astype(np.float32)
        seq.human.smpl_trans = rng.normal(size=(T, 3)).astype(np.float32)
        seq.contact = S.ContactTrack(
            body=rng.integers(-1, 2, size=(T, B)).astype(np.int8), object=rng.integers(0, 2, T).astype(np.int8),
            signed_distance=rng.normal(size=(T, B)).astype(np.float32),
            nearest=rng.normal(size=(T, B, 3)).astype(np.float32), ground=rng.integers(-1, 2, (T, B)).astype(np.int8),
            attrs={"threshold_m": 0.02, "method": "sdf"})
        seq.meta.extra["take"] = k
    emb = c.embodiments["smplx_humanoid"]
    emb.joint_names = [f"j{i}" for i in range(51)]
    emb.dof_names = [f"d{i}" for i in range(153)]
    mesh = next(iter(c.objects.values()))
    mesh.extra = {"surface_points": rng.normal(size=(100, 3)).astype(np.float32),
                  "sdf/values": rng.normal(size=(4, 5, 6)).astype(np.float16)}
    mesh.attrs = {"sdf/spacing": np.array([0.01, 0.01, 0.01]), "mass_kg": 2.5}
    return c


def _assert_same_sequence(a: S.Sequence, b: S.Sequence) -> None:
    arrays_a, arrays_b = io.sequence_arrays(a), io.sequence_arrays(b)
    assert set(arrays_a) == set(arrays_b)
    for k, v in arrays_a.items():
        np.testing.assert_array_equal(np.asarray(v, dtype=arrays_b[k].dtype), arrays_b[k], err_msg=k)
        assert arrays_b[k].dtype == io.SEQUENCE_DTYPES[k], k
    assert a.meta == b.meta
    if a.contact is not None:
        assert b.contact.attrs == a.contact.attrs


def test_round_trip_every_field(tmp_path: Path):
    c = _full_corpus()
    path = io.write_corpus(tmp_path / "c.h5", c)
    back = io.load_corpus(path)
    assert list(back.sequences) == list(c.sequences)
    for sid, seq in c.sequences.items():
        _assert_same_sequence(seq, back.sequences[sid])
    e0, e1 = c.embodiments["smplx_humanoid"], back.embodiments["smplx_humanoid"]
    assert (e1.kind, e1.body_names, e1.joint_names, e1.dof_names) == (e0.kind, e0.body_names, e0.joint_names,
                                                                     e0.dof_names)
    np.testing.assert_array_equal(e1.parents, e0.parents)
    np.testing.assert_allclose(e1.rest_offsets, e0.rest_offsets)
    assert e1.attrs == {"skeleton": "mean_shape"}
    m0 = next(iter(c.objects.values()))
    m1 = back.objects[m0.object_id]
    np.testing.assert_array_equal(m1.vertices, m0.vertices)
    np.testing.assert_array_equal(m1.faces, m0.faces)
    assert (m1.source, m1.centering, m1.mesh_sha256) == (m0.source, m0.centering, m0.mesh_sha256)
    for k, v in m0.extra.items():
        np.testing.assert_array_equal(m1.extra[k], v)
        assert m1.extra[k].dtype == v.dtype
    np.testing.assert_allclose(m1.attrs["sdf/spacing"], [0.01] * 3)
    assert m1.attrs["mass_kg"] == 2.5
    a = back.attrs
    assert (a["format"], a["format_version"], a["up"], a["quat"], a["units"], a["fps"]) == (
        "interprior-reference", 1, "z", "wxyz", "m", 30.0)
    assert a["created_by"].startswith("interprior ") and "T" in a["created_at"]


@pytest.mark.parametrize("compression", ["none", "gzip", "lzf", "blosc-lz4"])
def test_windows_read_only_the_requested_frames(tmp_path: Path, compression: str):
    c = _full_corpus(1)
    seq = next(iter(c.sequences.values()))
    path = io.write_corpus(tmp_path / "c.h5", c, compression=compression)
    with io.open_reference(path) as ref:
        ds = ref.h5[f"sequences/{seq.sequence_id}/human/body_pos"]
        if compression == "none":  # contiguous: a window is one byte range, read by file offset
            assert ds.chunks is None and ds.id.get_offset() is not None and ref.has_index
        else:
            assert ds.chunks == (io.chunk_frames(seq.num_frames), 52, 3)  # chunked along time only
        assert io.chunk_frames(250) == 63 and io.chunk_frames(64) == 64 and io.chunk_frames(65) == 33
        assert ref.h5[f"sequences/{seq.sequence_id}/human/betas"].shape == (16,)
        w = ref.read_window(seq.sequence_id, 70, 32)
        assert w.num_frames == 32
        np.testing.assert_array_equal(w.human.body_quat, seq.human.body_quat[70:102])
        np.testing.assert_array_equal(w.contact.nearest, seq.contact.nearest[70:102])
        np.testing.assert_array_equal(w.object.pos, seq.object.pos[70:102])
        np.testing.assert_array_equal(w.human.betas, seq.human.betas)  # static field whole
        last = ref.read_window(seq.sequence_id, seq.num_frames - 1, 1)
        np.testing.assert_array_equal(last.human.root_pos, seq.human.root_pos[-1:])
        for bad in ((-1, 4), (seq.num_frames - 3, 4), (0, 0)):
            with pytest.raises(InputError, match="outside"):
                ref.read_window(seq.sequence_id, *bad)
        with pytest.raises(InputError, match="no such sequence"):
            ref.read_sequence("nope")


def test_newer_version_refused_with_clear_message(tmp_path: Path):
    path = io.write_corpus(tmp_path / "c.h5", demo_corpus(1))
    with h5py.File(path, "r+") as h5:
        h5.attrs["format_version"] = 2
    with pytest.raises(FormatVersionError, match="version 2.*reads up to version 1.*upgrade") as e:
        io.open_reference(path)
    assert e.value.path == str(path) and e.value.field == "format_version"
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as h5:
        h5["x"] = np.zeros(3)
    with pytest.raises(InputError, match="not an interprior reference"):
        io.open_reference(plain)


def test_truncated_file_is_a_clear_input_error(tmp_path: Path):
    path = io.write_corpus(tmp_path / "c.h5", demo_corpus(1))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match="truncated or corrupt"):
        io.open_reference(path)


def test_writer_rejects_bad_shapes_and_is_atomic(tmp_path: Path):
    c = demo_corpus(1)
    seq = next(iter(c.sequences.values()))
    seq.object.lin_vel = seq.object.lin_vel[:-1]
    target = tmp_path / "c.h5"
    with pytest.raises(InputError, match="object/lin_vel.*num_frames") as e:
        io.write_corpus(target, c)
    assert e.value.path == str(target)
    assert not target.exists() and list(tmp_path.iterdir()) == []  # no partial file, no temp file left
    c2 = demo_corpus(1)
    next(iter(c2.sequences.values())).human.body_pos = np.zeros((192, 51, 3), np.float32)
    with pytest.raises(InputError, match="52 bodies"):
        io.write_corpus(target, c2)
    with pytest.raises(InputError, match="invalid name"):
        with io.ReferenceWriter(target) as w:
            seq.sequence_id = "a/b"
            w.add_sequence(seq)


def test_merge_shards(tmp_path: Path):
    c = demo_corpus(3)
    ids = list(c.sequences)
    shards = []
    for k, sid in enumerate(ids):
        part = S.Corpus(embodiments=c.embodiments, objects=c.objects, sequences={sid: c.sequences[sid]})
        shards.append(io.write_corpus(tmp_path / f"shard{k}.h5", part))
    out = io.merge_references(shards, tmp_path / "merged.h5")
    back = io.load_corpus(out)
    assert sorted(back.sequences) == sorted(ids)
    assert list(back.embodiments) == ["smplx_humanoid"] and set(back.objects) == set(c.objects)
    for sid in ids:
        _assert_same_sequence(c.sequences[sid], back.sequences[sid])
    with pytest.raises(InputError, match="also in") as e:
        io.merge_references([shards[0], shards[0]], tmp_path / "dup.h5")
    assert str(shards[0]) in str(e.value)
    assert not (tmp_path / "dup.h5").exists()
    other = demo_corpus(1)
    other.sequences = {"other": next(iter(other.sequences.values()))}
    other.sequences["other"].sequence_id = "other"
    other.embodiments["smplx_humanoid"].body_names = [f"b{i}" for i in range(52)]
    bad = io.write_corpus(tmp_path / "bad.h5", other)
    with pytest.raises(InputError, match="embodiments/smplx_humanoid.*differs"):
        io.merge_references([shards[0], bad], tmp_path / "bad_merge.h5")


def test_update_sequence_group_in_place(tmp_path: Path):
    c = demo_corpus(2)
    path = io.write_corpus(tmp_path / "c.h5", c)
    sid = list(c.sequences)[1]
    T = c.sequences[sid].num_frames
    body = np.ones((T, 52), np.int8)
    io.update_sequence_group(path, sid, "contact", {"body": body, "object": np.zeros(T)}, {"threshold_m": 0.03})
    with io.open_reference(path) as ref:
        s = ref.read_sequence(sid)
        assert s.contact.object.dtype == np.int8 and s.contact.attrs == {"threshold_m": 0.03}
        np.testing.assert_array_equal(s.contact.body, body)
        assert ref.h5[f"sequences/{sid}/contact/body"].chunks is None  # uncompressed: contiguous
        assert ref.has_index  # opening for writing dropped the consolidated index; the update rebuilt it
        assert ref.read_sequence(list(c.sequences)[0]).contact is None
    # replace, keeping the datasets not given
    io.update_sequence_group(path, sid, "contact", {"signed_distance": np.full((T, 52), 0.5)}, keep_existing=True)
    with io.open_reference(path) as ref:
        s = ref.read_sequence(sid)
        np.testing.assert_array_equal(s.contact.body, body)
        assert s.contact.signed_distance.dtype == np.float32 and float(s.contact.signed_distance[0, 0]) == 0.5
    with pytest.raises(InputError, match="num_frames"):
        io.update_sequence_group(path, sid, "contact", {"body": np.zeros((T - 1, 52))})
    with pytest.raises(InputError, match="no such sequence"):
        io.update_sequence_group(path, "missing", "contact", {"body": body})
    io.update_sequence_group(path, sid, "contact", {"body": -body, "object": np.ones(T)}, copy_on_write=True)
    with io.open_reference(path) as ref:
        np.testing.assert_array_equal(ref.read_sequence(sid).contact.body, -body)
        assert not [k for k in ref.h5[f"sequences/{sid}"] if k.startswith("__")]


def test_interrupted_update_rolls_back(tmp_path: Path):
    """Simulate a crash after step 2a (live group renamed away, new group not yet renamed in)."""
    c = demo_corpus(1)
    path = io.write_corpus(tmp_path / "c.h5", c)
    sid = list(c.sequences)[0]
    T = c.sequences[sid].num_frames
    io.update_sequence_group(path, sid, "contact", {"body": np.ones((T, 52)), "object": np.ones(T)})
    with h5py.File(path, "r+") as h5:
        g = h5[f"sequences/{sid}"]
        g.move("contact", "__old__contact")
        g.create_group("__tmp__contact")["body"] = np.zeros((T, 52), np.int8)
    with io.open_reference(path) as ref:  # readers skip hidden names
        assert ref.read_sequence(sid).contact is None
    from interprior.reference.validate import validate_file

    assert validate_file(path).ok
    io.update_sequence_group(path, sid, "extra", {"flag": np.zeros(T)})  # the next update repairs first
    with io.open_reference(path) as ref:
        s = ref.read_sequence(sid)
        np.testing.assert_array_equal(s.contact.body, np.ones((T, 52)))  # rolled back to the last complete one
        assert sorted(ref.h5[f"sequences/{sid}"]) == ["contact", "extra", "human", "object"]


_PLAIN_H5PY = """
import sys, h5py
f = h5py.File(sys.argv[1], "r")
sid = next(iter(f["sequences"]))
x = f["sequences"][sid]["human/body_pos"][10:42]
assert "hdf5plugin" not in sys.modules
print(x.shape)
"""


def test_plain_h5py_reads_uncompressed_files_and_needs_hdf5plugin_for_blosc(tmp_path: Path):
    c = demo_corpus(1)
    plain = io.write_corpus(tmp_path / "plain.h5", c)  # the default: no filter
    assert io.DEFAULT_COMPRESSION == "none"
    blosc = io.write_corpus(tmp_path / "blosc.h5", c, compression="blosc-lz4")
    ok = subprocess.run([sys.executable, "-c", _PLAIN_H5PY, str(plain)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "(32, 52, 3)" in ok.stdout
    fail = subprocess.run([sys.executable, "-c", _PLAIN_H5PY, str(blosc)], capture_output=True, text=True,
                          env={"PATH": "", "HDF5_PLUGIN_PATH": str(tmp_path)})
    assert fail.returncode != 0  # the Blosc filter is not available without hdf5plugin
    with_plugin = subprocess.run([sys.executable, "-c", "import hdf5plugin\n" + _PLAIN_H5PY.replace(
        'assert "hdf5plugin" not in sys.modules', ""), str(blosc)], capture_output=True, text=True)
    assert with_plugin.returncode == 0, with_plugin.stderr


def test_format_doc_example_runs_without_interprior(tmp_path: Path):
    """The h5py example in docs/format.md runs as written on a demo file."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "format.md").read_text()
    code = doc.split("```python\n", 1)[1].split("```", 1)[0]
    assert "interprior" not in code.replace('"interprior-reference"', "")
    assert len(code.strip().splitlines()) <= 12
    path = io.write_corpus(tmp_path / "corpus.h5", demo_corpus(1))
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "procedural_walk_lift_000" in r.stdout and path.exists()


def test_reader_keeps_a_bounded_number_of_sequences_open(tmp_path: Path, monkeypatch):
    from interprior.reference import reader

    monkeypatch.setattr(reader, "MAX_OPEN_SEQUENCES", 2)
    c = demo_corpus(4)
    path = io.write_corpus(tmp_path / "c.h5", c)
    with io.open_reference(path) as ref:
        for _ in range(2):
            for sid, seq in c.sequences.items():
                np.testing.assert_array_equal(ref.read_window(sid, 3, 5).human.body_pos, seq.human.body_pos[3:8])
                assert len(ref._handles) <= 2
        assert list(ref._handles) == list(c.sequences)[-2:]  # the two most recently used


# ------------------------------------------------------------------------------------------------ offsets, /index
def _legacy_copy(src: Path, dst: Path) -> Path:
    """The layout of the first v1 writer: every per-frame dataset chunked along time, uncompressed, no /index."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            if k != "index_key":
                b.attrs[k] = v
        a.copy(a["embodiments"], b, "embodiments")
        a.copy(a["objects"], b, "objects")
        for sid, g in a["sequences"].items():
            out = b.create_group(f"sequences/{sid}")
            for k, v in g.attrs.items():
                out.attrs[k] = v
            for grp, sub in g.items():
                og = out.create_group(grp)
                for k, v in sub.attrs.items():
                    og.attrs[k] = v
                for name, ds in sub.items():
                    T = g.attrs["num_frames"]
                    timed = f"{grp}/{name}" not in io.STATIC_FIELDS
                    og.create_dataset(name, data=ds[()], chunks=(io.chunk_frames(T),) + ds.shape[1:] if timed else None)
    return dst


def _corpus_with_edge_cases() -> S.Corpus:
    c = _full_corpus(3)
    seqs = list(c.sequences.values())
    seqs[1].human.betas = np.zeros(0, np.float32)  # an empty dataset: no storage to read
    seqs[2].contact = None  # no contact group at all
    seqs[0].meta.extra["mirrored"] = True  # a bool: not in the JSON of /index, read from the group
    return c


def test_index_records_equal_the_hdf5_objects_and_legacy_files_read_the_same(tmp_path: Path):
    from interprior.reference.dataset import InMemoryCorpus

    c = _corpus_with_edge_cases()
    new = io.write_corpus(tmp_path / "new.h5", c)
    old = _legacy_copy(new, tmp_path / "old.h5")
    with io.open_reference(new) as a, io.open_reference(old) as b:
        assert a.has_index and not b.has_index
        assert a.sequence_ids == b.sequence_ids == sorted(c.sequences)
        assert a.attrs == b.attrs and "index_key" not in a.attrs
        ds = a.h5[f"sequences/{a.sequence_ids[0]}/human/body_pos"]
        assert ds.chunks is None and b.h5[ds.name].chunks is not None
        for sid in a.sequence_ids:
            via_index, via_h5 = a._record(sid), a._record(sid, use_index=False)
            assert [f[0] for f in via_index[2]] == [f[0] for f in via_h5[2]]  # same fields in the same order
            assert [f[6] for f in via_index[2]] == [f[6] for f in via_h5[2]]  # same file offsets
            assert via_index[0] == via_h5[0] == b.meta(sid) == c.sequences[sid].meta
            assert a.num_frames(sid) == b.num_frames(sid) == c.sequences[sid].num_frames
            T = a.num_frames(sid)
            for start, length in ((0, None), (0, 1), (T - 32, 32), (17, 40)):
                ra, rb = a.read_arrays(sid, start, length), b.read_arrays(sid, start, length)
                assert list(ra) == list(rb)
                for k in ra:
                    assert ra[k].dtype == rb[k].dtype and ra[k].shape == rb[k].shape
                    np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)
            _assert_same_sequence(c.sequences[sid], a.read_sequence(sid))
            _assert_same_sequence(c.sequences[sid], b.read_sequence(sid))
        assert b.read_sequence(a.sequence_ids[1]).human.betas.shape == (0,)
    ma = InMemoryCorpus.from_file(new, fields=("human/body_pos", "human/betas", "object/quat"))
    mb = InMemoryCorpus.from_file(old, fields=("human/body_pos", "human/betas", "object/quat"))
    assert ma.metas == mb.metas and list(ma.fields) == list(mb.fields)
    for k in ma.fields:
        np.testing.assert_array_equal(ma.fields[k], mb.fields[k])
    for x, y in zip(ma.static["human/betas"], mb.static["human/betas"], strict=True):
        np.testing.assert_array_equal(x, y)
    want = np.concatenate([c.sequences[s].human.body_pos for s in sorted(c.sequences)])
    np.testing.assert_array_equal(ma.fields["human/body_pos"], want)


def test_writing_drops_the_index_and_consolidate_rebuilds_it(tmp_path: Path):
    c = demo_corpus(3)
    path = io.write_corpus(tmp_path / "c.h5", c)
    sid = sorted(c.sequences)[0]
    T = c.sequences[sid].num_frames
    io.open_h5_checked(path, "r+").close()  # any other writer: the index is dropped
    with io.open_reference(path) as ref:
        assert not ref.has_index and INDEX_GROUP not in ref.h5
        _assert_same_sequence(c.sequences[sid], ref.read_sequence(sid))
    io.update_sequence_group(path, sid, "contact", {"body": np.ones((T, 52)), "object": np.ones(T)}, {"k": 1})
    with io.open_reference(path) as ref:
        assert ref.has_index  # our in-place update rebuilds it
        np.testing.assert_array_equal(ref.read_sequence(sid).contact.body, np.ones((T, 52)))
    io.open_h5_checked(path, "r+").close()
    io.consolidate_file(path)
    with io.open_reference(path) as ref:
        assert ref.has_index
        s = ref.read_sequence(sid)
        np.testing.assert_array_equal(s.contact.body, np.ones((T, 52)))
        assert s.contact.attrs == {"k": 1}
        _assert_same_sequence(c.sequences[sorted(c.sequences)[1]], ref.read_sequence(sorted(c.sequences)[1]))
    shards = [io.write_corpus(tmp_path / f"s{k}.h5", S.Corpus(c.embodiments, c.objects, {i: c.sequences[i]}))
              for k, i in enumerate(sorted(c.sequences))]
    merged = io.merge_references(shards, tmp_path / "m.h5")
    with io.open_reference(merged) as ref:
        assert ref.has_index  # the merge consolidates its output
        for i in sorted(c.sequences):
            _assert_same_sequence(c.sequences[i], ref.read_sequence(i))
    io.open_h5_checked(merged, "r+").close()
    io.consolidate_file(merged)
    with io.open_reference(merged) as ref:
        assert ref.has_index
        for i in sorted(c.sequences):
            _assert_same_sequence(c.sequences[i], ref.read_sequence(i))


def test_an_index_made_stale_behind_our_back_is_not_trusted(tmp_path: Path):
    c = demo_corpus(2)
    path = io.write_corpus(tmp_path / "c.h5", c)
    sid = sorted(c.sequences)[0]
    new_pos = np.full_like(c.sequences[sid].human.body_pos, 7.0)
    with h5py.File(path, "r+") as h5:  # plain h5py keeps the root's index_key
        g = h5[f"sequences/{sid}/human"]
        del g["body_pos"]
        g.create_dataset("filler", data=np.zeros(1000))  # the new dataset must not land on the old bytes
        g.create_dataset("body_pos", data=new_pos)
        assert "index_key" in h5.attrs
    with io.open_reference(path) as ref:
        assert not ref.has_index  # the spot check of the first sequence disagrees with its HDF5 objects
        np.testing.assert_array_equal(ref.read_sequence(sid).human.body_pos, new_pos)
    io.consolidate_file(path)
    with h5py.File(path, "r+") as h5:
        h5.copy(h5[f"sequences/{sid}"], h5["sequences"], "added")
    with io.open_reference(path) as ref:
        assert not ref.has_index and "added" in ref.sequence_ids  # the index does not list every sequence
        np.testing.assert_array_equal(ref.read_sequence("added").human.body_pos, new_pos)


def test_low_level_attributes_are_stored_as_h5py_stores_them(tmp_path: Path):
    from interprior.reference.layout import set_new_attrs

    values = {"s": "grüße", "i": 7, "f": 0.1, "f32": np.float32(0.5), "i16": np.int16(-3), "b": True,
              "arr": np.array([1.0, 2.0]), "none": None}
    with h5py.File(tmp_path / "a.h5", "w") as h5:
        fast, slow = h5.create_group("fast"), h5.create_group("slow")
        set_new_attrs(fast.id, values)
        for k, v in values.items():
            if v is not None:
                slow.attrs[k] = v
        assert sorted(fast.attrs) == sorted(slow.attrs) == ["arr", "b", "f", "f32", "i", "i16", "s"]
        for k in fast.attrs:
            a, b = h5py.h5a.open(fast.id, k.encode()), h5py.h5a.open(slow.id, k.encode())
            assert a.get_type() == b.get_type() and a.shape == b.shape, k  # same HDF5 type and dataspace
            np.testing.assert_array_equal(fast.attrs[k], slow.attrs[k])
        ra, rb = io.read_attrs(fast), io.read_attrs(slow)
        assert {k: v for k, v in ra.items() if k != "arr"} == {k: v for k, v in rb.items() if k != "arr"} == {
            "s": "grüße", "i": 7, "f": 0.1, "f32": 0.5, "i16": -3, "b": True}



def test_a_dataset_shorter_than_the_window_is_an_error_not_other_bytes(tmp_path: Path):
    c = demo_corpus(1)
    path = io.write_corpus(tmp_path / "c.h5", c)
    sid = next(iter(c.sequences))
    io.update_sequence_group(path, sid, "contact", {"extra": np.ones((5, 3), np.float32)})
    with io.open_reference(path) as ref:
        assert ref.has_index
        np.testing.assert_array_equal(ref.read_arrays(sid, 0, 5)["contact/extra"], np.ones((5, 3)))
        with pytest.raises(InputError, match="contact/extra"):
            ref.read_arrays(sid, 0, 6)


def test_a_one_sequence_shard_is_not_padded_by_the_large_metadata_block(tmp_path: Path):
    c = demo_corpus(1)
    big = demo_corpus(9)
    one = io.write_corpus(tmp_path / "one.h5", c)
    many = io.write_corpus(tmp_path / "many.h5", big)
    per_seq = many.stat().st_size / 9
    assert one.stat().st_size < per_seq + 300_000  # no 1 MiB metadata block in a shard
    with io.open_reference(one) as ref:
        _assert_same_sequence(next(iter(c.sequences.values())), ref.read_sequence(ref.sequence_ids[0]))
