"""Registry records, their reference-file form, and the ``interprior embodiment`` CLI."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from interprior.cli import app
from interprior.embodiments import get_embodiment, list_embodiments

NAMES = ("g1", "g1_39", "smplx_humanoid")


def test_registry_lists_the_three_embodiments_and_rejects_unknown():
    assert tuple(list_embodiments()) == NAMES
    with pytest.raises(KeyError, match="g1_39"):
        get_embodiment("h1")


@pytest.mark.parametrize("name", NAMES)
def test_record_is_consistent_with_its_compiled_model(name):
    e = get_embodiment(name)
    m = e.compile()
    assert tuple(m.body(i).name for i in range(1, m.nbody)) == e.body_names
    np.testing.assert_array_equal(m.body_parentid[1:] - 1, e.parents)  # world (−1) for the root
    assert all(p < i for i, p in enumerate(e.parents))
    hinges = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert tuple(hinges) == e.dof_names == e.pd.names
    assert m.nq == 7 + e.num_dofs and m.nu == e.num_dofs
    for subset in (e.key_bodies, e.contact_bodies, e.hand_bodies, e.fingertip_bodies, e.foot_bodies):
        assert set(subset) <= set(e.body_names)
    np.testing.assert_allclose(e.rest_offsets(), m.body_pos[1:], atol=1e-6)
    prims = e.collision_primitives()
    assert {p.body for p in prims} >= set(e.foot_bodies) | set(e.hand_bodies[:1])
    assert all(p.kind in ("capsule", "box", "sphere", "cylinder") and min(p.size[:1]) > 0 for p in prims)


def test_key_bodies_follow_intermimic_mapping():
    """InterMimic's G1 keyBodies ↔ SMPL-X keyIndex (embodiments.md §3.5): the G1 tracks, in order, the humanoid's
    key bodies except the fingertips (the G1 has no dexterous hands) plus the pelvis root."""
    from interprior.embodiments.g1_constants import INTERMIMIC_KEY_BODY_MAP

    h, g = get_embodiment("smplx_humanoid"), get_embodiment("g1_39")
    assert len(h.key_bodies) == 20 and set(h.fingertip_bodies) >= {b for b in h.key_bodies if b.endswith("3")}
    body_keys = [b for b in h.key_bodies if b not in h.fingertip_bodies]
    assert list(INTERMIMIC_KEY_BODY_MAP)[1:] == body_keys
    assert g.key_bodies == tuple(INTERMIMIC_KEY_BODY_MAP.values())
    assert INTERMIMIC_KEY_BODY_MAP["Head"] == "mid360_link" and "mid360_link" not in get_embodiment("g1").key_bodies
    assert len(h.fingertip_bodies) == 10 and all(b.endswith("3") for b in h.fingertip_bodies)


@pytest.mark.parametrize("name", NAMES)
def test_to_reference_round_trips_through_a_reference_file(name, tmp_path):
    from interprior.reference.io import ReferenceWriter, open_reference

    e = get_embodiment(name)
    rec = e.to_reference()
    assert rec.num_bodies == e.num_bodies and rec.rest_offsets.shape == (e.num_bodies, 3)
    path = tmp_path / "emb.h5"
    with ReferenceWriter(path) as w:
        w.add_embodiment(rec)
    with open_reference(path) as f:
        back = f.embodiments[name]
    assert back.body_names == list(e.body_names) and back.dof_names == list(e.dof_names)
    np.testing.assert_array_equal(back.parents, e.parents)
    assert json.loads(back.attrs["key_bodies"]) == list(e.key_bodies)
    np.testing.assert_allclose(back.attrs["pd_kp"], e.pd.kp)


def test_g1_is_not_shape_conditioned():
    with pytest.raises(ValueError, match="betas"):
        get_embodiment("g1").build_spec(betas=np.zeros(10))


@pytest.mark.parametrize("name", ["g1_39", "smplx_humanoid"])
def test_cli_export_writes_standalone_mjcf_with_identical_kinematics(name, tmp_path):
    out = tmp_path / f"{name}.xml"
    res = CliRunner().invoke(app, ["embodiment", "export", name, "--out", str(out)])
    assert res.exit_code == 0, res.output
    loaded = mujoco.MjModel.from_xml_path(str(out))
    built = get_embodiment(name).compile()
    assert (loaded.nbody, loaded.nq, loaded.nu) == (built.nbody, built.nq, built.nu)
    q = np.random.default_rng(0).uniform(-0.3, 0.3, size=built.nq - 7)
    xs = []
    for m in (loaded, built):
        d = mujoco.MjData(m)
        d.qpos[7:] = q
        d.qpos[3] = 1.0
        mujoco.mj_kinematics(m, d)
        xs.append(d.xpos.copy())
    np.testing.assert_allclose(xs[0], xs[1], atol=1e-6)
    np.testing.assert_allclose(loaded.actuator_gainprm[:, 0], built.actuator_gainprm[:, 0], rtol=1e-5)  # MJCF text: 6 digits
    record = json.loads(out.with_suffix(".xml.json").read_text())
    assert record["embodiment"] == name and len(record["pd"]["kp"]) == built.nu


def test_cli_list_and_bad_betas():
    runner = CliRunner()
    res = runner.invoke(app, ["embodiment", "list"])
    assert res.exit_code == 0 and "smplx_humanoid" in res.output and "153" in res.output
    bad = runner.invoke(app, ["embodiment", "export", "smplx_humanoid", "--out", "x.xml", "--betas", "a,b"])
    assert bad.exit_code != 0
