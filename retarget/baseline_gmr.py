"""GMR-style baseline (``YanjieZe/GMR``, docs/embodiments.md §3.1): mink differential IK, frame by frame.

What is GMR's: mink ``FrameTask``s with GMR's SMPL-X -> G1 body map and its **table-1 then table-2** weights
(stage 1, then stage 2, each up to 10 QP solves while the error drops by more than 1e-3), ``daqp``, damping 0.5,
``lm_damping=1``, ``ConfigurationLimit`` passed by keyword (pitfall §5.1), ``dt = model.opt.timestep``, warm start
from the previous frame, the toe-link markers (ankle_roll + (0.1, 0, -0.02)), GMR's scaling
``p' = s_body (p - p_root) + p_root'`` with s = 0.9 legs/torso, 0.8 arms times ``(1.66 + 0.1 beta_0)/1.8``, and
the optional ``offset_to_ground`` (lowest toe target on the floor).  No contact, floor or self-collision handling.

Deviations, stated: the root is scaled about the floor point under the frame-0 pelvis (like ours) instead of the
world origin so that both methods see the object at the same place; orientation targets are used only for bodies
whose frames coincide between the InterMimic humanoid and the G1 at rest (pelvis, torso, hips, knees, toes); arm
orientation costs are 0 because GMR's rotation offsets are defined for raw SMPL-X frames, not the upright humanoid.
"""

from __future__ import annotations

import numpy as np
import torch
from interprior.retarget.robot import RobotModel

from interprior.geometry import rotations as R
from interprior.reference.schema import Sequence

#: (G1 frame, human body, scale group, table-1 (pos, rot) weights, table-2 (pos, rot) weights); GMR smplx_to_g1.json
GMR_TABLE = (
    ("pelvis", "Pelvis", "legs", (100, 10), (100, 5)),
    ("left_hip_roll_link", "L_Hip", "legs", (0, 10), (10, 5)),
    ("left_knee_link", "L_Knee", "legs", (0, 10), (10, 5)),
    ("left_toe_gmr", "L_Toe", "legs", (100, 10), (100, 50)),
    ("right_hip_roll_link", "R_Hip", "legs", (0, 10), (10, 5)),
    ("right_knee_link", "R_Knee", "legs", (0, 10), (10, 5)),
    ("right_toe_gmr", "R_Toe", "legs", (100, 10), (100, 50)),
    ("torso_link", "Chest", "legs", (0, 10), (0, 10)),
    ("left_shoulder_yaw_link", "L_Shoulder", "arms", (0, 0), (10, 0)),
    ("left_elbow_link", "L_Elbow", "arms", (0, 0), (10, 0)),
    ("left_wrist_yaw_link", "L_Wrist", "arms", (0, 0), (10, 0)),
    ("right_shoulder_yaw_link", "R_Shoulder", "arms", (0, 0), (10, 0)),
    ("right_elbow_link", "R_Elbow", "arms", (0, 0), (10, 0)),
    ("right_wrist_yaw_link", "R_Wrist", "arms", (0, 0), (10, 0)),
)
GMR_SCALE = {"legs": 0.9, "arms": 0.8}
TOE_OFFSET = (0.1, 0.0, -0.02)  # m in *_ankle_roll_link (GMR's g1_mocap_29dof.xml toe links)


def gmr_model(robot: RobotModel):
    """The embodiment's model plus GMR's toe sites (built with ``MjSpec``)."""
    from interprior.embodiments import get_embodiment

    spec = get_embodiment(robot.name).build_spec()
    for side in ("left", "right"):
        spec.body(f"{side}_ankle_roll_link").add_site(name=f"{side}_toe_gmr", pos=list(TOE_OFFSET))
    return spec.compile()


def gmr_targets(seq: Sequence, body_names: list[str], center_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GMR-scaled target positions ``(T, M, 3)`` m and orientations ``(T, M, 4)`` wxyz for :data:`GMR_TABLE`."""
    lookup = {n: i for i, n in enumerate(body_names)}
    idx = [lookup[row[1]] for row in GMR_TABLE]
    b0 = float(np.asarray(seq.human.betas).reshape(-1)[0]) if seq.human.betas is not None else 0.0
    ratio = (1.66 + 0.1 * b0) / 1.8
    s = np.array([GMR_SCALE[row[2]] * ratio for row in GMR_TABLE])
    p = np.asarray(seq.human.body_pos, np.float64)[:, idx]
    root = p[:, :1].copy()
    c = np.array([center_xy[0], center_xy[1], 0.0])
    root_s = c + s[0] * (root - c)
    pos = s[None, :, None] * (p - root) + root_s
    pos[..., 2] -= pos[:, [3, 6], 2].min()  # offset_to_ground: lowest toe target on the floor
    quat = np.asarray(seq.human.body_quat, np.float64)[:, idx]
    return pos, quat


def gmr_retarget(seq: Sequence, body_names: list[str], robot: RobotModel, prob) -> torch.Tensor:
    """Solve ``seq`` frame by frame with mink; returns ``x (T, 6+D)`` in the solver's parameterisation (root
    rotation vector relative to ``prob.root_ref``) so both methods share the writer and the metrics."""
    import mink

    model = gmr_model(robot)
    cfg = mink.Configuration(model)
    tasks1, tasks2 = [], []
    for name, _h, _g, w1, w2 in GMR_TABLE:
        kind = "site" if name.endswith("_gmr") else "body"
        tasks1.append(mink.FrameTask(name, kind, position_cost=w1[0], orientation_cost=w1[1], lm_damping=1.0))
        tasks2.append(mink.FrameTask(name, kind, position_cost=w2[0], orientation_cost=w2[1], lm_damping=1.0))
    limits = [mink.ConfigurationLimit(model)]
    dt = model.opt.timestep
    pos, quat = gmr_targets(seq, body_names, np.asarray(prob.info["center_xy"]))
    q = np.zeros(model.nq)
    q[:3], q[3] = pos[0, 0], 1.0
    cfg.update(q)
    out = np.zeros((seq.num_frames, model.nq))
    for t in range(seq.num_frames):  # GMR is a causal per-frame filter by construction
        for tasks in (tasks1, tasks2):
            for task, p, qq in zip(tasks, pos[t], quat[t], strict=True):
                task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(qq), p))
            err = _error(tasks, cfg)
            for _ in range(10):
                v = mink.solve_ik(cfg, tasks, dt, solver="daqp", damping=0.5, limits=limits)
                cfg.integrate_inplace(v, dt)
                new = _error(tasks, cfg)
                if err - new <= 1e-3:
                    break
                err = new
        out[t] = cfg.q
    return _to_x(out, prob.root_ref)


def _error(tasks, cfg) -> float:
    """GMR's convergence measure: the norm of all task errors stacked (unweighted)."""
    return float(np.linalg.norm(np.concatenate([t.compute_error(cfg) for t in tasks])))


def _to_x(qpos: np.ndarray, root_ref: torch.Tensor) -> torch.Tensor:
    """MuJoCo qpos ``(T, 7 + D)`` -> solver variables with the root rotation relative to ``root_ref (T,3,3)``."""
    x = torch.zeros(len(qpos), qpos.shape[1] - 1, dtype=torch.float64)
    x[:, 0:3] = torch.from_numpy(qpos[:, :3])
    rel = root_ref.transpose(1, 2).numpy() @ R.quat_to_matrix(R.quat_normalize(qpos[:, 3:7]))
    x[:, 3:6] = torch.from_numpy(R.matrix_to_axis_angle(rel))
    x[:, 6:] = torch.from_numpy(qpos[:, 7:])
    return x
