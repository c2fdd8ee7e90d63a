"""Per-body signed distances: exact-mesh path against hand-computed box geometry, grid path against the
exact-mesh oracle."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from interprior.features.body_surface import Primitive, surface_from_primitives
from interprior.features.distances import MeshBackend, body_object_distances, grid_backend
from interprior.geometry import rotations as R

IDENT = np.array([1.0, 0, 0, 0])


def _object_box_scene(gap: float):
    """Object: a 0.4 m cube (half 0.2) at (1, 0, 0.2) yawed 30 deg.  Body 0: a 0.1 m cube whose bottom face
    is ``gap`` metres above the object's top face (same orientation).  Body 1: a sphere r = 0.05 whose
    centre is 0.5 m beside the cube's +x face centre."""
    obj = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    q_o = R.axis_angle_to_quat(np.array([0.0, 0.0, np.deg2rad(30)]))
    p_o = np.array([1.0, 0.0, 0.2])
    prims = [Primitive(0, "box", np.array([0.05, 0.05, 0.05]), np.zeros(3), IDENT),
             Primitive(1, "sphere", np.array([0.05, 0, 0]), np.zeros(3), IDENT)]
    surface = surface_from_primitives(prims, ["cube", "ball"], spacing=0.02, max_points=200)
    local = np.array([[0.0, 0.0, 0.2 + 0.05 + gap], [0.2 + 0.5, 0.0, 0.0]])  # body origins, object frame
    body_pos = (R.quat_rotate(q_o, local) + p_o)[None]
    body_quat = np.broadcast_to(q_o, (1, 2, 4)).copy()
    return obj, surface, body_pos, body_quat, p_o[None], q_o[None]


@pytest.mark.parametrize("gap", [0.07, 0.0, -0.03])
def test_mesh_backend_hand_computed_box(gap):
    obj, surface, bp, bq, op, oq = _object_box_scene(gap)
    sd, near = body_object_distances(surface, bp, bq, op, oq, MeshBackend(obj.vertices, obj.faces))
    # cube: bottom face parallel to the top face at distance gap (negative: penetrating)
    assert sd[0, 0] == pytest.approx(gap, abs=1e-6)
    # ball (a swept sphere): centre 0.5 m from the face, radius 0.05 -> exactly 0.45
    assert sd[0, 1] == pytest.approx(0.45, abs=1e-6)
    # nearest vector of the cube: straight down in the object frame (= world here, the yaw keeps z)
    np.testing.assert_allclose(near[0, 0], [0.0, 0.0, -gap], atol=1e-6)
    # ball's nearest vector: from the ball's surface to the face, -x of the object frame, 0.45 m long
    np.testing.assert_allclose(R.quat_rotate_inverse(oq[0], near[0, 1]), [-0.45, 0.0, 0.0], atol=1e-6)


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0, 80.0])
def test_tilted_capsule_over_face_is_exact(tilt_deg):
    """A capsule (r 3 cm, half-length 10 cm) tilted about y, its lower end 4 cm above a box's top face: the
    closest point is the lower hemisphere's bottom, so sd = 0.04 exactly at any tilt; pushed 1 cm into the
    face it is -0.01 and the nearest vector points straight up."""
    obj = trimesh.creation.box(extents=(1.0, 1.0, 0.4))  # top face z = 0.2
    r, h = 0.03, 0.10
    prims = [Primitive(0, "capsule", np.array([r, h, 0]), np.zeros(3), IDENT)]
    surface = surface_from_primitives(prims, ["arm"], spacing=0.03)
    tilt = np.deg2rad(tilt_deg)
    q = R.axis_angle_to_quat(np.array([0.0, tilt, 0.0]))
    for gap in (0.04, -0.01):
        low_end = h * np.cos(tilt) + r  # body origin height above the lowest capsule point
        bp = np.array([[[0.05, -0.02, 0.2 + gap + low_end]]])
        sd, near = body_object_distances(surface, bp, q[None, None], np.zeros((1, 3)), IDENT[None],
                                         MeshBackend(obj.vertices, obj.faces))
        assert sd[0, 0] == pytest.approx(gap, abs=1e-6)
        np.testing.assert_allclose(near[0, 0], [0.0, 0.0, -gap], atol=1e-6)


def test_mesh_backend_inside_outside_sign_on_open_mesh():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1])  # one triangle missing: not watertight
    sd, vec = MeshBackend(open_box.vertices, open_box.faces)(np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.9]]))
    np.testing.assert_allclose(sd, [-0.4, 0.4], atol=1e-6)  # winding number keeps the sign
    np.testing.assert_allclose(vec[1], [0.0, 0.0, -0.4], atol=1e-6)


def _sphere_grid(radius: float, spacing: float, half: float):
    from interprior.geometry.sdf import SdfGrid

    ax = np.arange(-half, half + 1e-9, spacing)
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
    vals = np.sqrt(x * x + y * y + z * z) - radius
    return SdfGrid(origin=np.full(3, ax[0]), spacing=np.full(3, spacing), values=vals.astype(np.float16))


def test_grid_path_matches_exact_mesh_oracle():
    """Random humanoid-like poses around a sphere object: the grid (1 cm) and exact-mesh paths agree."""
    r = 0.25
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=r)
    grid = _sphere_grid(r, 0.01, 0.6)
    rng = np.random.default_rng(0)
    prims = [Primitive(b, "capsule", np.array([0.03, 0.06, 0]), np.zeros(3), IDENT) for b in range(6)]
    surface = surface_from_primitives(prims, [f"b{i}" for i in range(6)], spacing=0.02)
    t = 40
    body_pos = rng.uniform(-0.45, 0.45, size=(t, 6, 3))
    body_quat = R.quat_normalize(rng.normal(size=(t, 6, 4)))
    obj_pos = rng.uniform(-0.05, 0.05, size=(t, 3))
    obj_quat = R.quat_normalize(rng.normal(size=(t, 4)))
    sd_g, v_g = body_object_distances(surface, body_pos + obj_pos[:, None], body_quat, obj_pos, obj_quat,
                                      grid_backend(grid))
    sd_m, v_m = body_object_distances(surface, body_pos + obj_pos[:, None], body_quat, obj_pos, obj_quat,
                                      MeshBackend(mesh.vertices, mesh.faces))
    inside = np.abs(body_pos).max(-1) < 0.45  # grid covers +-0.6 m, capsules reach 0.09 m from the origin
    err = np.abs(sd_g - sd_m)[inside]
    near = inside & (np.abs(sd_m) < 0.2)  # deep inside, |x| - r has its kink at the centre
    assert err.max() < 5e-3 and np.abs(sd_g - sd_m)[near].max() < 2e-3, err.max()
    # |nearest| equals |sd| on both paths; vectors agree except where two samples tie for the minimum
    np.testing.assert_allclose(np.linalg.norm(v_g, axis=-1)[near], np.abs(sd_g)[near], atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(v_m, axis=-1), np.abs(sd_m), atol=1e-5)
    vec_err = np.linalg.norm(v_g - v_m, axis=-1)[near]
    assert np.mean(vec_err < 4e-3) > 0.97 and vec_err.max() < 0.02


def test_body_count_mismatch_is_an_error():
    obj, surface, bp, bq, op, oq = _object_box_scene(0.1)
    with pytest.raises(ValueError, match="bodies"):
        body_object_distances(surface, bp[:, :1], bq[:, :1], op, oq, MeshBackend(obj.vertices, obj.faces))
