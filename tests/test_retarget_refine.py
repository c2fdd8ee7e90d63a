"""Object non-penetration of the retargeter: swept-sphere clearance, the sparse refinement and its helpers, on
synthetic problems whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from interprior.retarget import kinematics as K
from interprior.retarget import refine as RF
from interprior.retarget import solver as SV


@pytest.fixture(scope="module")
def robot():
    from interprior.retarget.robot import load_robot

    return load_robot("g1")


def _box_sdf(half: np.ndarray):
    """Exact signed distance (m, negative inside) and unit outward gradient of an axis-aligned box of half extents
    ``half`` (3,) m centred on the object origin: the solver's SDF callable signature."""
    h = torch.as_tensor(half)

    def fn(points: torch.Tensor, frames: torch.Tensor | None = None):
        q = points.abs() - h.to(points.dtype)
        out = q.clamp(min=0)
        outside = (out * out).sum(-1).sqrt()
        inside = q.max(-1).values.clamp(max=0)
        sd = outside + inside
        g_out = out / outside.clamp(min=1e-12)[:, None]
        g_in = torch.nn.functional.one_hot(q.argmax(-1), 3).to(points.dtype)
        g = torch.where((outside > 0)[:, None], g_out, g_in) * torch.sign(points)
        return sd, g

    return fn


def _hand_in_box_problem(robot, T=20):
    """Standing robot (zero pose) and a 30 x 30 x 30 cm box 3 cm in front of the right wrist keypoint; the right
    hand's contact target lies 8 cm INSIDE the box on every frame."""
    x = torch.zeros(T, robot.tree.num_vars, dtype=torch.float64)
    x[:, 2] = 0.793
    ref = torch.eye(3, dtype=torch.float64).expand(T, 3, 3).clone()
    fk = K.forward(robot.tree, x, ref)
    targets = K.points_world(fk, robot.kp_body, robot.kp_local)
    hand = robot.kmap.index("right_wrist")
    wrist = targets[0, hand]
    half = np.array([0.15, 0.15, 0.15])
    centre = wrist + torch.tensor([0.03 + 0.15, 0.0, 0.0], dtype=torch.float64)  # front face 3 cm ahead
    hand_target = (centre - torch.tensor([0.15 - 0.08, 0.0, 0.0], dtype=torch.float64)).expand(T, 1, 3).clone()
    nf = robot.sole_local.shape[0]
    prob = SV.Problem(
        kp_body=robot.kp_body, kp_local=robot.kp_local, targets=targets,
        kp_w=torch.ones(len(robot.kp_body), 3, dtype=torch.float64), root_ref=ref,
        stance=torch.ones(T, nf, dtype=torch.bool), stance_drift=torch.zeros(T, nf, 2, dtype=torch.float64),
        sole_body=robot.sole_body, sole_local=robot.sole_local, hand_kp=torch.tensor([hand]),
        hand_contact=torch.ones(T, 1, dtype=torch.bool), hand_target=hand_target,
        col_body=robot.col_body, col_local=robot.col_local, col_radius=robot.col_radius,
        obj_pos=centre.expand(T, 3).clone(), obj_rot=torch.eye(3, dtype=torch.float64).expand(T, 3, 3).clone(),
        sdf=_box_sdf(half), obj_radius=float(np.linalg.norm(half)) + 0.05, self_pairs=robot.self_pairs,
    )  # fmt: skip
    prob.targets[:, hand] = hand_target[:, 0]  # the wrist keypoint is pulled inside too
    return prob


def _clearance(robot, prob, x):
    """(T,) least swept-sphere clearance (m) of the robot collision samples against the box, computed here."""
    fk = K.forward(robot.tree, x, prob.root_ref)
    pc = K.points_world(fk, robot.col_body, robot.col_local)
    local = (pc - prob.obj_pos[:, None]) @ prob.obj_rot
    sd, _ = prob.sdf(local.reshape(-1, 3))
    return (sd.reshape(pc.shape[:2]) - robot.col_radius).min(1).values


def test_hand_target_inside_a_box_keeps_the_robot_outside(robot):
    prob = _hand_in_box_problem(robot)
    x, log = SV.solve(robot.tree, prob, SV.SolverConfig())
    clear = _clearance(robot, prob, x)
    assert clear.min() > -0.01, clear.min()  # no penetration beyond 1 cm on any frame
    # ... while the hand still presses on the face it is pulled through (contact kept, not a retreat)
    assert clear.max() < 0.02, clear.max()
    # the same problem without the object terms does put the hand inside: the test can fail
    free = SV.Problem(**{**prob.__dict__, "sdf": None, "obj_pos": None, "obj_rot": None})
    xf, _ = SV.solve(robot.tree, free, SV.SolverConfig())
    assert _clearance(robot, prob, xf).min() < -0.03


def test_swept_sphere_radius_counts_in_the_clearance(robot):
    """A capsule sample's clearance is its axis distance minus its radius: with the box face through the sample's
    centre it penetrates by exactly the capsule radius (the G1 elbow capsule: r = 3 cm)."""
    i = int(torch.nonzero((robot.col_radius - 0.03).abs() < 1e-6)[0, 0])
    x = torch.zeros(1, robot.tree.num_vars, dtype=torch.float64)
    ref = torch.eye(3, dtype=torch.float64)[None]
    p = K.points_world(K.forward(robot.tree, x, ref), robot.col_body[i:i + 1], robot.col_local[i:i + 1])[0, 0]
    prob = _hand_in_box_problem(robot, 1)
    prob.root_ref, prob.sdf, prob.obj_radius = ref, _box_sdf(np.array([0.5, 0.5, 0.5])), 1.0
    prob.obj_pos = (p + torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64))[None]  # face x = p.x
    prob.col_body, prob.col_local, prob.col_radius = robot.col_body[i:i + 1], robot.col_local[i:i + 1], robot.col_radius[i:i + 1]
    assert float(RF.frame_clearance(robot.tree, prob, x)[0]) == pytest.approx(-0.03, abs=1e-6)
    prob.col_radius = None  # a bare point sits on the face
    assert float(RF.frame_clearance(robot.tree, prob, x)[0]) == pytest.approx(0.0, abs=1e-6)


def test_box_distance_hand_values():
    half = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    q = torch.tensor([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.13, 0.24, 0.0], [0.0, -0.19, 0.1]], dtype=torch.float64)
    d, n = SV.box_distance(q, half.expand(4, 3))
    assert d.tolist() == pytest.approx([-0.1, 0.05, 0.05, -0.01])  # centre, face, edge (3-4-5), inside near -y face
    assert n[1].tolist() == [1.0, 0.0, 0.0] and n[2].tolist() == pytest.approx([0.6, 0.8, 0.0])
    assert n[3].tolist() == [0.0, -1.0, 0.0]


def test_forearm_against_the_torso_box_is_pushed_out(robot):
    """Self-collision against the exact torso box: keypoint targets of a pose with the left elbow capsule ~3.7 cm
    inside the G1 torso box give a solution at most 1 cm inside."""
    tree = robot.tree
    T = 6
    x = torch.zeros(T, tree.num_vars, dtype=torch.float64)
    x[:, 2] = 0.793
    ref = torch.eye(3, dtype=torch.float64).expand(T, 3, 3).clone()
    q = tree.dof_names.index("left_shoulder_roll_joint")
    x[:, 6 + q] = -0.3  # arm swung in towards the chest: the elbow capsule ~3.7 cm inside the torso box
    e = tree.dof_names.index("left_elbow_joint")
    x[:, 6 + e] = 0.6
    fk = K.forward(tree, x, ref)
    targets = K.points_world(fk, robot.kp_body, robot.kp_local)
    box = robot.self_boxes
    k = int(torch.nonzero(box[0] == tree.body_index("torso_link"))[0, 0])

    def depth(xx):
        f = K.forward(tree, xx, ref)
        sb, sl, sr = robot.self_pairs[:3]
        el = torch.nonzero(sb == tree.body_index("left_elbow_link"))[:, 0]
        c = K.points_world(f, sb[el], sl[el])
        rb = f.rot[:, box[0][k]] @ box[2][k]
        ob = f.pos[:, box[0][k]] + f.rot[:, box[0][k]] @ box[1][k]
        d, _ = SV.box_distance(((c - ob[:, None])[..., None, :] @ rb[:, None])[..., 0, :], box[3][k].expand(len(el), 3))
        return (d - sr[el]).min()

    nf = robot.sole_local.shape[0]
    prob = SV.Problem(
        kp_body=robot.kp_body, kp_local=robot.kp_local, targets=targets,
        kp_w=torch.ones(len(robot.kp_body), 3, dtype=torch.float64), root_ref=ref,
        stance=torch.ones(T, nf, dtype=torch.bool), stance_drift=torch.zeros(T, nf, 2, dtype=torch.float64),
        sole_body=robot.sole_body, sole_local=robot.sole_local, hand_kp=torch.tensor([0]),
        hand_contact=torch.zeros(T, 1, dtype=torch.bool), hand_target=torch.zeros(T, 1, 3, dtype=torch.float64),
        col_body=robot.col_body, col_local=robot.col_local, col_radius=robot.col_radius, x0=x.clone(),
        self_pairs=robot.self_pairs, self_boxes=robot.self_boxes,
    )  # fmt: skip
    assert depth(x) < -0.02  # the target pose itself is inside
    out, _ = SV.solve(tree, prob, SV.SolverConfig())
    assert depth(out) > -0.01
    prob.self_boxes = None  # without the box rows the sphere proxies alone let it stay deeper: the test can fail
    out2, _ = SV.solve(tree, prob, SV.SolverConfig())
    assert depth(out2) < depth(out)


def test_dilate_and_window_starts():
    m = torch.tensor([0, 0, 0, 1, 0, 0, 0, 0, 0, 1], dtype=torch.bool)
    assert RF._dilate(m, 2).int().tolist() == [0, 1, 1, 1, 1, 1, 0, 1, 1, 1]
    sel = torch.tensor([1, 1, 0, 1, 1, 1, 1], dtype=torch.bool)
    assert RF._window_starts(sel, np.array([0, 5])).tolist() == [0, 2, 4]  # gap at 2, sequence start at frame 5


def test_reseed_interpolates_between_clean_neighbours_within_a_sequence():
    x = torch.arange(10, dtype=torch.float64)[:, None].repeat(1, 2) * 10.0
    x[3:6] = -99.0  # stuck frames
    x[8:10] = -99.0  # stuck at the end of the first sequence (frames 0..9), frame 10 starts the next
    x = torch.cat([x, torch.full((3, 2), 500.0)])
    bad = torch.zeros(13, dtype=torch.bool)
    bad[3:6] = True
    bad[8:10] = True
    out = RF.reseed(x, bad, np.array([0, 10]))
    assert out[3:6, 0].tolist() == pytest.approx([20 + 40 * 1 / 4, 20 + 40 * 2 / 4, 20 + 40 * 3 / 4])  # 2 -> 6
    assert out[8:10, 0].tolist() == [70.0, 70.0]  # only the earlier side belongs to this sequence
    assert torch.equal(out[~bad], x[~bad])


def test_compiled_object_near_equals_the_torch_culling():
    from interprior.geometry import rotations as R

    if K.compiled_kernels() is None:
        pytest.skip("numba kernels unavailable")
    rng = np.random.default_rng(7)
    T, P = 6, 50
    pc = torch.from_numpy(rng.uniform(-0.6, 0.6, size=(T, P, 3)))
    obj_pos = torch.from_numpy(rng.normal(size=(T, 3)) * 0.05)
    obj_rot = torch.from_numpy(R.quat_to_matrix(R.quat_normalize(rng.normal(size=(T, 4)))))
    box = torch.tensor([[-0.3, -0.2, -0.1], [0.3, 0.2, 0.1]], dtype=torch.float64).expand(T, 2, 3).clone()
    reach = torch.from_numpy(rng.uniform(0.0, 0.05, P))
    (fa, sa), la = SV.object_near(pc, obj_pos, obj_rot, box, 0.5, reach, compiled=True)
    (fb, sb), lb = SV.object_near(pc, obj_pos, obj_rot, box, 0.5, reach)
    assert 0 < len(fa) < T * P  # some samples in, some out
    assert torch.equal(fa, fb) and torch.equal(sa, sb) and torch.allclose(la, lb, atol=1e-12)
    # the object-frame positions are R' (p - o), hand-computed for one row
    m = len(fa) // 2
    expect = obj_rot[fa[m]].T @ (pc[fa[m], sa[m]] - obj_pos[fa[m]])
    assert torch.allclose(la[m], expect, atol=1e-12)


def test_compiled_and_torch_paths_give_the_same_solve(robot):
    """The whole solve (keypoints, stance, hand, object rows with the refinement's step guard, self-collision,
    joint-speed rows, floor) through the numba kernels and through the torch reference path, in float64."""
    if K.compiled_kernels() is None:
        pytest.skip("numba kernels unavailable")
    prob = _hand_in_box_problem(robot, T=12)
    xs = [SV.solve(robot.tree, prob, SV.SolverConfig(float32=False, kernels=k))[0] for k in (True, False)]
    assert (xs[0] - xs[1]).abs().max() < 1e-5  # summation order only (PCG stops at a relative tolerance)
    assert _clearance(robot, prob, xs[0]).min() > -0.01
