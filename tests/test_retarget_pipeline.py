"""End to end on the real fixtures: InterMimic .pt (table carry) and BEHAVE, ours vs the GMR-style baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES
from tests.conftest import fixture_path

NAMES = list(INTERMIMIC_BODY_NAMES)


def _intermimic(rel: str):
    from interprior.datasets import intermimic
    from interprior.datasets.common import ConvertOptions, SourceItem

    root = fixture_path("intermimic")
    p = fixture_path("intermimic", *rel.split("/"))
    conv = intermimic.convert(SourceItem(key=rel, path=str(p), info={"root": str(root)}),
                              ConvertOptions(objects_dir=str(root / "assets" / "objects")))  # fmt: skip
    return conv.sequences[0], conv.objects


@pytest.fixture(scope="module")
def table():
    from interprior.retarget.pipeline import RetargetConfig, retarget_sequences

    seq, objs = _intermimic("OMOMO_new/sub2_largetable_000.pt")
    grids: dict = {}
    ours = retarget_sequences([seq], [NAMES], objs, RetargetConfig(), grids)[0]
    gmr = retarget_sequences([seq], [NAMES], objs, RetargetConfig(method="gmr", contacts=False), grids)[0]
    return seq, ours, gmr


def test_output_is_a_g1_reference_from_mujoco_fk(table):
    import mujoco

    from interprior.embodiments import get_embodiment

    src, ours, _ = table
    out = ours.sequence
    T = src.num_frames
    emb = get_embodiment("g1")
    h = out.human
    assert out.meta.embodiment == "g1" and out.sequence_id == src.sequence_id
    assert h.dof_pos.shape == (T, 29) and h.body_pos.shape == (T, emb.num_bodies, 3)
    np.testing.assert_allclose(h.root_pos, h.body_pos[:, 0], atol=1e-6)
    m = emb.compile()
    d = mujoco.MjData(m)
    for t in (0, T // 2, T - 1):
        d.qpos[:] = np.r_[h.root_pos[t], h.root_quat[t], h.dof_pos[t]]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(h.body_pos[t], d.xpos[1:], atol=1e-5)
    # object: same orientation and height, horizontal trajectory scaled about the frame-0 pelvis
    s = out.meta.extra["retarget_scale"]
    c = np.asarray(json.loads(out.meta.extra["retarget_center_xy"]))
    np.testing.assert_allclose(out.object.quat, src.object.quat, atol=1e-6)
    np.testing.assert_allclose(out.object.pos[:, 2], src.object.pos[:, 2], atol=1e-6)
    np.testing.assert_allclose(out.object.pos[:, :2] - c, s * (src.object.pos[:, :2] - c), atol=1e-5)
    assert 0.6 < s < 1.0
    assert out.contact is not None and out.contact.body.shape == (T, emb.num_bodies)
    assert np.all(np.isfinite(h.dof_pos))


def test_ours_beats_the_gmr_baseline_on_contact_and_sliding(table):
    _, ours, gmr = table
    a, b = ours.metrics, gmr.metrics
    assert a["contact_frames"] > 100  # the source's hand labels: the table is carried for most of the clip
    assert a["contact_error_m"] < 0.03 and a["contact_error_m"] < 0.3 * b["contact_error_m"]
    assert a["foot_sliding_frac"] <= max(b["foot_sliding_frac"], 0.02)
    assert a["pen_object_frac"] <= b["pen_object_frac"]
    assert a["pen_floor_frac"] <= max(b["pen_floor_frac"], 0.02)
    assert a["limit_violation_frac"] == 0.0 and b["limit_violation_frac"] == 0.0
    assert a["max_dof_vel_rad_s"] < 15.0  # no velocity spikes


@pytest.mark.slow
def test_behave_sequence_and_other_intermimic_objects():
    from interprior.datasets import behave
    from interprior.datasets.common import ConvertOptions
    from interprior.retarget.pipeline import RetargetConfig, retarget_sequences

    from interprior.reference.schema import Sequence

    root = fixture_path("behave")
    o = ConvertOptions()
    conv = behave.convert(behave.discover(root, o)[0], o)
    seq = conv.sequences[0]
    seqs, objs = [seq], dict(conv.objects)
    for rel in ("OMOMO_new/sub2_woodchair_010.pt", "OMOMO/sub8_plasticbox_005.pt", "OMOMO_retarget/sub2_largetable_000.pt"):
        s, ob = _intermimic(rel)
        seqs.append(s)
        objs.update(ob)
    res = retarget_sequences(seqs, [NAMES] * len(seqs), objs, RetargetConfig())
    for r in res:
        m = r.metrics
        assert isinstance(r.sequence, Sequence) and r.sequence.num_frames > 100
        assert m["limit_violation_frac"] == 0.0, r.sequence.sequence_id
        assert m["contact_error_m"] < 0.06, (r.sequence.sequence_id, m)
        assert m["foot_sliding_frac"] < 0.15, (r.sequence.sequence_id, m)
        assert m["pen_floor_max_m"] < 0.06, (r.sequence.sequence_id, m)


def test_cli_retarget_is_resumable_and_writes_the_report(tmp_path):
    from interprior.retarget.metrics import add_to_validation
    from typer.testing import CliRunner

    from interprior.cli import app
    from interprior.reference.io import open_reference
    from interprior.reference.validate import validate_file

    src = fixture_path("intermimic", "OMOMO_new", "sub2_woodchair_010.pt")
    objs = fixture_path("intermimic", "assets", "objects")
    run = CliRunner()
    r = run.invoke(app, ["convert", "intermimic", str(src), "--out", str(tmp_path / "c.h5"), "--objects", str(objs)])
    assert r.exit_code == 0, r.output
    rep = tmp_path / "rep.json"
    args = ["retarget", str(tmp_path / "c.h5"), "--to", "g1", "--out", str(tmp_path / "g.h5"), "--report", str(rep)]
    r = run.invoke(app, args)
    assert r.exit_code == 0, r.output
    report = json.loads(rep.read_text())
    assert report["summary"]["sequences"] == 1 and report["job"]["counts"]["done"] == 1
    assert report["summary"]["contact_error_m"] < 0.06
    with open_reference(tmp_path / "g.h5") as ref:
        assert "g1" in ref.embodiments and len(ref.sequence_ids) == 1
        seq = ref.read_sequence(ref.sequence_ids[0])
        assert seq.meta.embodiment == "g1" and seq.human.dof_pos.shape[1] == 29
        assert seq.contact is not None
    assert (tmp_path / "g.h5.config.json").is_file()
    val = validate_file(tmp_path / "g.h5")
    assert val.ok, [i.message for _, i in val.errors][:3]
    assert add_to_validation(val, tmp_path / "g.h5") == 1
    assert "retarget" in val.sequences[0].checks and "retarget_contact_error_m" in val.sequences[0].stats
    r = run.invoke(app, ["validate", str(tmp_path / "g.h5"), "--json", str(tmp_path / "v.json")])
    vj = json.loads((tmp_path / "v.json").read_text())
    assert "retarget" in vj["sequences"][0]["checks"], vj["sequences"][0]["checks"]
    r = run.invoke(app, args)  # resumable: the finished batch is skipped
    assert r.exit_code == 0, r.output
    assert json.loads(rep.read_text())["job"]["counts"]["skipped"] == 1
