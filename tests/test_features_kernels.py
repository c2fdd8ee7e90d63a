"""Pure feature kernels against hand-computed values: labels, ground contact, object held, segment min,
primitive sampling, lowest points."""

from __future__ import annotations

import numpy as np
import pytest

from interprior.features.body_surface import (
    Primitive,
    primitive_area,
    sample_primitive,
    segment_min,
    surface_from_primitives,
)
from interprior.features.distances import lowest_point_height, object_lowest_height
from interprior.features.labels import (
    ContactConfig,
    body_contact_labels,
    ground_contact_labels,
    object_held_labels,
    remove_short_runs,
)
from interprior.geometry import rotations as R


def test_body_labels_thresholds():
    d = np.array([[0.0, 0.019, 0.02, 0.05, 0.10, 0.11, -0.01, np.nan]])
    assert body_contact_labels(d).tolist() == [[1, 1, 0, 0, 0, -1, 1, -1]]
    # configurable thresholds
    assert body_contact_labels(d, 0.0, 0.05).tolist() == [[0, 0, 0, 0, -1, -1, 1, -1]]
    assert body_contact_labels(d).dtype == np.int8


def test_config_rejects_inverted_thresholds():
    with pytest.raises(ValueError):
        ContactConfig(contact_distance=0.2, no_contact_distance=0.1)
    attrs = ContactConfig().as_attrs()
    assert attrs["contact_distance"] == 0.02 and attrs["no_contact_distance"] == 0.10


def test_ground_labels():
    h = np.array([[0.0, 0.02, 0.04, 0.01, 0.11, 0.5]])
    v = np.array([[0.1, 0.5, 0.0, 0.29, 0.0, 2.0]])
    assert ground_contact_labels(h, v).tolist() == [[1, 0, 0, 1, -1, -1]]
    assert ground_contact_labels(h, v, clear_height=0.2).tolist() == [[1, 0, 0, 1, 0, -1]]


def test_segment_min_hand_values():
    vals = np.array([[3.0, 1.0, 2.0, 5.0, 5.0, -1.0], [0.0, 0.0, 9.0, 4.0, 2.0, 2.0]])
    offsets = np.array([0, 3, 5, 6])
    m, i = segment_min(vals, offsets)
    assert m.tolist() == [[1.0, 5.0, -1.0], [0.0, 2.0, 2.0]]
    assert i.tolist() == [[1, 3, 5], [0, 4, 5]]  # first index on ties
    with pytest.raises(ValueError):
        segment_min(vals, np.array([0, 3, 3, 6]))


def test_remove_short_runs():
    x = np.array([0, 1, 0, 0, 0, 1, 1, 1, 1, 0, 1, 1, 1, 1, 1], bool)
    # the single 1 at index 1 goes; the 1-frame gap at index 9 is filled; the runs at the ends stay
    out = remove_short_runs(x, 3)
    assert out.astype(int).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    assert remove_short_runs(x, 1).tolist() == x.tolist()


def _held(d, h, v, w=None, fps=30.0, **cfg):
    t = len(d)
    w = np.zeros((t, 3)) if w is None else w
    return object_held_labels(np.asarray(d), np.asarray(h), np.asarray(v), w, fps, ContactConfig(min_run_frames=1, **cfg))


def test_object_held_cases():
    t = 10
    zero = np.zeros((t, 3))
    # resting on the floor, touched, still -> not held
    assert _held(np.zeros(t), np.zeros(t), zero).tolist() == [0] * t
    # same but pushed along the floor at 0.2 m/s -> moved by the human
    push = zero.copy()
    push[:, 0] = 0.2
    assert _held(np.zeros(t), np.zeros(t), push).tolist() == [1] * t
    # lifted 0.3 m, touched, still (held in the air) -> held
    assert _held(np.full(t, 0.01), np.full(t, 0.3), zero).tolist() == [1] * t
    # lifted but nobody within 2 cm -> not held
    assert _held(np.full(t, 0.05), np.full(t, 0.3), zero).tolist() == [0] * t
    # free fall (v_z = -g t) from 1 m with a hand still within 2 cm -> not held
    fall = zero.copy()
    fall[:, 2] = -9.81 * np.arange(t) / 30.0
    assert _held(np.full(t, 0.01), np.full(t, 1.0), fall).tolist() == [0] * t
    # lowered gently (constant -0.3 m/s, no acceleration) -> held
    lower = zero.copy()
    lower[:, 2] = -0.3
    assert _held(np.full(t, 0.01), np.full(t, 1.0), lower).tolist() == [1] * t


def test_object_held_spin_on_floor_is_moved():
    t = 6
    w = np.zeros((t, 3))
    w[:, 2] = 1.0  # 1 rad/s about z while on the floor
    assert _held(np.zeros(t), np.zeros(t), np.zeros((t, 3)), w).tolist() == [1] * t


def test_sample_sphere_capsule_box_on_surface():
    q = R.axis_angle_to_quat(np.array([0.3, -0.4, 0.5]))
    pos = np.array([0.1, -0.2, 0.05])
    rot = R.quat_to_matrix(q)
    sph = sample_primitive(Primitive(0, "sphere", np.array([0.07, 0, 0]), pos, q), 50)
    assert sph.shape == (50, 3)
    np.testing.assert_allclose(np.linalg.norm(sph - pos, axis=1), 0.07, atol=1e-9)
    cap = sample_primitive(Primitive(0, "capsule", np.array([0.04, 0.1, 0]), pos, q), 60)
    local = (cap - pos) @ rot  # back into the geom frame
    seg_z = np.clip(local[:, 2], -0.1, 0.1)
    dist_to_axis = np.linalg.norm(local - np.stack([0 * seg_z, 0 * seg_z, seg_z], 1), axis=1)
    np.testing.assert_allclose(dist_to_axis, 0.04, atol=1e-9)
    assert local[:, 2].max() == pytest.approx(0.14, abs=0.02) and local[:, 2].min() == pytest.approx(-0.14, abs=0.02)
    half = np.array([0.05, 0.1, 0.02])
    box = sample_primitive(Primitive(0, "box", half, pos, q), 40)
    lb = (box - pos) @ rot
    np.testing.assert_allclose(np.max(np.abs(lb) / half, axis=1), 1.0, atol=1e-9)  # on a face
    for corner in (half, -half, half * [1, -1, 1]):  # corners are included
        assert np.min(np.linalg.norm(lb - corner, axis=1)) < 1e-12


def test_areas():
    assert primitive_area(Primitive(0, "sphere", np.array([1.0, 0, 0]), np.zeros(3), np.array([1.0, 0, 0, 0]))) == pytest.approx(4 * np.pi)
    assert primitive_area(Primitive(0, "capsule", np.array([1.0, 1.0, 0]), np.zeros(3), np.array([1.0, 0, 0, 0]))) == pytest.approx(8 * np.pi)
    assert primitive_area(Primitive(0, "box", np.array([0.5, 1.0, 1.5]), np.zeros(3), np.array([1.0, 0, 0, 0]))) == pytest.approx(22.0)


def test_surface_budget_and_empty_body():
    ident = np.array([1.0, 0, 0, 0])
    prims = [Primitive(0, "box", np.array([0.2, 0.2, 0.2]), np.zeros(3), ident),
             Primitive(2, "sphere", np.array([0.01, 0, 0]), np.zeros(3), ident)]
    s = surface_from_primitives(prims, ["big", "none", "tiny"], spacing=0.03, min_points=8, max_points=64)
    c = s.counts
    assert c[1] == 1 and np.all(s.points[s.offsets[1]] == 0) and s.radius[s.offsets[1]] == 0  # origin
    assert c[2] == 1 and s.radius[s.offsets[2]] == pytest.approx(0.01)  # a sphere is one swept sample
    assert 60 <= c[0] <= 80 and np.all(s.radius[:c[0]] == 0)  # clipped budget (box adds its 8 corners)
    assert np.all(np.diff(s.body_index) >= 0)
    flat = surface_from_primitives(prims, ["big", "none", "tiny"], spacing=0.03, swept=False)
    assert 8 <= flat.counts[2] <= 10 and np.all(flat.radius == 0)


def test_capsule_axis_samples():
    q = R.axis_angle_to_quat(np.array([0.0, 0.4, 0.0]))
    pos = np.array([0.0, 0.1, 0.2])
    r, h = 0.02, 0.1
    s = surface_from_primitives([Primitive(0, "capsule", np.array([r, h, 0]), pos, q)], ["arm"], spacing=0.03)
    axis = R.quat_rotate(q, np.array([0.0, 0.0, 1.0]))
    along = (s.points - pos) @ axis
    np.testing.assert_allclose(np.linalg.norm((s.points - pos) - along[:, None] * axis, axis=1), 0, atol=1e-6)
    assert along.min() == pytest.approx(-h, abs=1e-6) and along.max() == pytest.approx(h, abs=1e-6)
    assert np.diff(np.sort(along)).max() <= r + 1e-6  # spacing <= min(spacing, r)
    np.testing.assert_allclose(s.radius, r)


def test_lowest_point_of_tilted_box():
    half = np.array([0.1, 0.05, 0.02])
    s = surface_from_primitives([Primitive(0, "box", half, np.zeros(3), np.array([1.0, 0, 0, 0]))], ["foot"])
    ang = np.deg2rad(30)
    q = R.axis_angle_to_quat(np.array([[0.0, ang, 0.0]]))[:, None]  # (T=1, B=1, 4): pitch 30 deg
    p = np.array([[[0.0, 0.0, 0.5]]])
    expect = 0.5 - (half[0] * np.sin(ang) + half[2] * np.cos(ang))
    assert lowest_point_height(s, p, q)[0, 0] == pytest.approx(expect, abs=1e-6)
    # the fused path (heights from the object-frame samples, any object pose) agrees
    from interprior.features.distances import MeshBackend, body_object_distances

    box = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T * 0.1
    faces = __import__("trimesh").convex.convex_hull(box).faces
    oq = R.axis_angle_to_quat(np.array([[0.3, 0.2, -1.0]]))
    *_, low = body_object_distances(s, p, q, np.array([[0.4, -0.2, 0.3]]), oq, MeshBackend(box, faces),
                                    with_heights=True)
    assert low[0, 0] == pytest.approx(expect, abs=1e-6)


def test_object_lowest_height_rotated_cube():
    h = 0.1
    cube = np.array(np.meshgrid([-h, h], [-h, h], [-h, h], indexing="ij")).reshape(3, -1).T
    q = R.axis_angle_to_quat(np.array([[np.pi / 4, 0, 0], [0, 0, 0]]))
    pos = np.array([[0, 0, 1.0], [0, 0, 0.1]])
    np.testing.assert_allclose(object_lowest_height(cube, pos, q), [1.0 - h * np.sqrt(2), 0.0], atol=1e-9)
