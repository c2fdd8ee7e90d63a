"""``interprior features``: in-place, resumable, failure-isolated contact/* on a reference file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from interprior.features import corpus as FC
from interprior.features.body_surface import Primitive, surface_from_primitives
from interprior.features.labels import ContactConfig
from interprior.procedural import BODY_NAMES, EMBODIMENT_NAME, demo_corpus, embodiment, walk_and_lift
from interprior.reference import schema as S
from interprior.reference.io import open_reference, write_corpus

IDENT = np.array([1.0, 0, 0, 0])


def _spheres(radius=0.04):
    prims = [Primitive(b, "sphere", np.array([radius, 0, 0]), np.zeros(3), IDENT) for b in range(len(BODY_NAMES))]
    return {EMBODIMENT_NAME: surface_from_primitives(prims, list(BODY_NAMES), spacing=0.02, max_points=24)}


@pytest.fixture()
def corpus_file(tmp_path):
    c = demo_corpus(2)
    first = next(iter(c.sequences.values()))
    t, b = first.human.body_pos.shape[:2]
    src = np.zeros((t, b), np.int8)
    src[:, 17] = 1  # pretend source labels (e.g. from InterMimic) on one sequence
    first.contact = S.ContactTrack(body=src, object=np.ones(t, np.int8), attrs={"source": "test labels"})
    path = tmp_path / "c.h5"
    write_corpus(path, c)
    return path, c


def _read(path, sid):
    with open_reference(path) as rf:
        return rf.read_sequence(sid)


def test_fills_contacts_in_place_and_resumes(corpus_file):
    path, c = corpus_file
    surfaces = _spheres()
    rep = FC.compute_corpus_features(path, surfaces=surfaces, progress=False)
    assert rep.ok and sorted(rep.done) == sorted(c.sequences)
    for sid, orig in c.sequences.items():
        seq = _read(path, sid)
        t, b = orig.human.body_pos.shape[:2]
        ct = seq.contact
        assert ct.signed_distance.shape == (t, b) and ct.nearest.shape == (t, b, 3)
        assert ct.body.dtype == np.int8 and ct.ground.shape == (t, b) and ct.object.shape == (t,)
        # labels follow the stored distances and thresholds (stored as attrs)
        lo, hi = ct.attrs["cfg_contact_distance"], ct.attrs["cfg_no_contact_distance"]
        assert (lo, hi) == (0.02, 0.10)
        np.testing.assert_array_equal(ct.body == 1, ct.signed_distance < lo)
        np.testing.assert_array_equal(ct.body == -1, ct.signed_distance > hi)
        # |nearest| = |signed distance| (exact mesh path for these boxes)
        np.testing.assert_allclose(np.linalg.norm(ct.nearest, axis=-1), np.abs(ct.signed_distance), atol=1e-4)
        np.testing.assert_array_equal(seq.human.body_pos, orig.human.body_pos)  # nothing else touched
    report = json.loads(path.with_name(path.name + ".features-report.json").read_text())
    assert report["counts"] == {"done": 2, "skipped": 0, "failed": 0}
    assert path.with_name(path.name + ".features-config.json").is_file()

    again = FC.compute_corpus_features(path, surfaces=surfaces, progress=False)
    assert again.done == [] and sorted(again.skipped) == sorted(c.sequences)
    forced = FC.compute_corpus_features(path, surfaces=surfaces, force=True, progress=False)
    assert sorted(forced.done) == sorted(c.sequences)
    changed = FC.compute_corpus_features(path, surfaces=surfaces, progress=False,
                                         cfg=FC.FeaturesConfig(contact=ContactConfig(contact_distance=0.03)))
    assert sorted(changed.done) == sorted(c.sequences)  # another config is not "done"
    assert _read(path, changed.done[0]).contact.attrs["cfg_contact_distance"] == 0.03


def test_source_labels_are_kept(corpus_file):
    path, c = corpus_file
    sid = next(iter(c.sequences))
    FC.compute_corpus_features(path, surfaces=_spheres(), progress=False)
    FC.compute_corpus_features(path, surfaces=_spheres(), progress=False, force=True)  # twice: still kept
    with open_reference(path) as rf:
        arrays = rf.read_arrays(sid)
    assert arrays["contact/source_body"][:, 17].tolist() == [1] * len(arrays["contact/source_body"])
    assert arrays["contact/source_object"].min() == 1
    assert _read(path, sid).contact.attrs["source_labels"] == "test labels"


def test_one_failure_does_not_stop_the_batch(corpus_file, monkeypatch):
    path, c = corpus_file
    bad = sorted(c.sequences)[0]
    real = FC.compute_contacts

    def flaky(seq, *a, **k):
        if seq.sequence_id == bad:
            raise RuntimeError("boom")
        return real(seq, *a, **k)

    monkeypatch.setattr(FC, "compute_contacts", flaky)
    rep = FC.compute_corpus_features(path, surfaces=_spheres(), progress=False)
    assert not rep.ok and [f["sequence"] for f in rep.failed] == [bad] and "boom" in rep.failed[0]["reason"]
    assert rep.done == sorted(c.sequences)[1:]
    assert "features_version" not in (_read(path, bad).contact.attrs)  # untouched: still the source labels
    monkeypatch.setattr(FC, "compute_contacts", real)
    rep = FC.compute_corpus_features(path, surfaces=_spheres(), progress=False)  # resume: only the failed one
    assert rep.ok and rep.done == [bad]


def test_procedural_lift_events(tmp_path, shared_fixtures):
    """Walk-and-lift clip: the box rests untouched before the grasp, is held once lifted; hands touch it and
    the stance foot is on the ground while walking."""
    import mujoco

    from interprior.features.body_surface import surface_from_mjmodel

    m = mujoco.MjModel.from_xml_path(str(shared_fixtures / "intermimic/assets/smplx/omomo.xml"))
    surface = surface_from_mjmodel(m, list(BODY_NAMES))
    seq, mesh, ev = walk_and_lift()
    path = tmp_path / "lift.h5"
    write_corpus(path, S.Corpus(embodiments={EMBODIMENT_NAME: embodiment()}, objects={mesh.object_id: mesh},
                                sequences={seq.sequence_id: seq}))
    # the clip's mean-shape skeleton puts omomo.xml's foot boxes 3.3-3.5 cm above the floor when planted
    cfg = FC.FeaturesConfig(contact=ContactConfig(ground_height=0.04))
    assert FC.compute_corpus_features(path, surfaces={EMBODIMENT_NAME: surface}, cfg=cfg, progress=False).ok
    ct = _read(path, seq.sequence_id).contact
    g, lift = ev["grasp_frame"], ev["lift_frame"]
    assert ct.object[: g - 5].max() == 0  # resting on the floor, not touched yet
    assert ct.object[lift + 5:].min() == 1  # in the hands, off the floor
    hands = [BODY_NAMES.index(n) for n in ("L_Wrist", "R_Wrist")]
    assert (ct.signed_distance[lift + 5:, hands] < 0.05).all()
    feet = [BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]
    walking = slice(10, g - 40)
    # a foot is planted in most walking frames (the procedural gait lifts the new stance foot ~4 cm for a few
    # frames at each step change)
    assert (ct.ground[walking][:, feet].max(axis=1) == 1).mean() >= 0.7
    assert ct.ground[walking][:, feet].min(axis=1).max() <= 0  # and never both: it walks
    assert (ct.ground[walking][:, feet] == -1).any(axis=1).mean() > 0.3  # a swing foot clears 10 cm


def test_cli(tmp_path):
    from typer.testing import CliRunner

    from interprior.cli import app

    path = tmp_path / "c.h5"
    write_corpus(path, demo_corpus(2))
    r = CliRunner().invoke(app, ["features", str(path)], env={"COLUMNS": "160"})
    assert r.exit_code == 0, r.output
    assert "done" in r.output
    report = json.loads(path.with_name(path.name + ".features-report.json").read_text())
    assert report["counts"] == {"done": 2, "skipped": 0, "failed": 0}
    with open_reference(path) as rf:
        for sid in rf.sequence_ids:
            ct = rf.read_sequence(sid).contact
            assert ct.attrs["body_surface"] == "collision_primitives" and ct.signed_distance.shape[1] == 52
    again = CliRunner().invoke(app, ["features", str(path)], env={"COLUMNS": "160"})
    assert again.exit_code == 0
    assert json.loads(path.with_name(path.name + ".features-report.json").read_text())["counts"]["skipped"] == 2
    bad = CliRunner().invoke(app, ["features", str(path), "--backend", "grid", "--force"], env={"COLUMNS": "160"})
    assert bad.exit_code == 1 and "no SDF grid" in bad.output  # failures are reported, exit status 1


@pytest.mark.slow
def test_process_pool_gives_the_same_result(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    for p in (a, b):
        write_corpus(p, demo_corpus(3))
    surfaces = _spheres()
    assert FC.compute_corpus_features(a, surfaces=surfaces, progress=False).ok
    rep = FC.compute_corpus_features(b, surfaces=surfaces, jobs=2, progress=False)
    assert rep.ok and len(rep.done) == 3
    with open_reference(a) as ra, open_reference(b) as rb:
        for sid in ra.sequence_ids:
            x, y = ra.read_sequence(sid).contact, rb.read_sequence(sid).contact
            np.testing.assert_array_equal(x.signed_distance, y.signed_distance)
            np.testing.assert_array_equal(x.object, y.object)


def test_non_finite_poses_are_a_named_error():
    from interprior.errors import InputError
    from interprior.features.compute import compute_contacts, mesh_geometry

    c = demo_corpus(1)
    seq = next(iter(c.sequences.values()))
    mesh = c.objects[seq.meta.object_id]
    seq.object.pos[5] = np.nan
    with pytest.raises(InputError, match="object/pos"):
        compute_contacts(seq, _spheres()[EMBODIMENT_NAME], mesh_geometry(mesh.vertices, mesh.faces))
