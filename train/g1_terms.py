"""The G1's extra Stage I reward terms (paper Table C), multiplied into the imitation reward as ``exp(-w * p)``.

Paper (Sec. 4, implementation details): "all auxiliary rewards are multiplied with the imitation reward in
exponential form exp(-.), except for the termination term, which is added directly".  So the G1 expert reward is
``r = r_track * r_energy * r_h * exp(-sum_k w_k p_k) + r_ter`` with the penalties ``p_k`` of :func:`g1_penalties`
(per env, ``(N,)``) and the Table C weights of :class:`TableCWeights`.  The termination weight (30) is the env's
``w_ter``.

Readings of Table C recorded here: "action rate" penalises the change ``|a_t - a_{t-1}|^2`` (the name; the table's
formula shows ``|a_t|^2``); the feet-distance term is the legged-gym form (1 inside ``[d_min, d_max]``, decaying
with ``exp(-100 * excess)`` outside, excess clipped at 0.5 m) and enters as the penalty ``1 - r``; the torque-limit
indicator uses the unclamped PD torque (MuJoCo clamps what it applies).  **Foot slip is not included**: it needs
the feet's vertical ground-reaction force, which the batch backend does not expose yet.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.sim.rsl_rl import RslRlVecEnv


@dataclass(frozen=True)
class TableCWeights:
    torque_limits: float = 2.0
    dof_pos_limits: float = 5.0
    energy: float = 1e-4
    dof_vel: float = 4e-4
    action_rate: float = 0.1
    torque: float = 2e-3
    ang_vel: float = 0.01
    base_vel: float = 0.1
    feet_distance: float = 0.5
    feet_orientation: float = 1.0
    feet_d_min: float = 0.2  # m, desired horizontal distance between the feet
    feet_d_max: float = 0.5  # m


def feet_distance_reward(d: torch.Tensor, d_min: float, d_max: float) -> torch.Tensor:
    """1 for ``d_min <= d <= d_max`` (m), ``exp(-100 |excess|)`` halves outside (excess clipped to 0.5 m)."""
    lo = torch.clamp(d - d_min, -0.5, 0.0)
    hi = torch.clamp(d - d_max, 0.0, 0.5)
    return 0.5 * torch.exp(-100.0 * lo.abs()) + 0.5 * torch.exp(-100.0 * hi.abs())


def g1_penalties(tau_pd, tau_max, q, q_lo, q_hi, qdot, tau, action, prev_action, root_ang_vel, root_lin_vel, feet_pos,
                 feet_quat, w: TableCWeights = TableCWeights()) -> dict[str, torch.Tensor]:
    """Table C penalties, each ``(N,)``.

    Args: tau_pd (N, J) N m unclamped PD torque; tau_max (J,) N m; q, q_lo, q_hi (N, J) / (J,) rad; qdot (N, J) rad/s;
      tau (N, J) N m applied torque; action, prev_action (N, A); root_ang_vel, root_lin_vel (N, 3) rad/s, m/s;
      feet_pos (N, 2, 3) m and feet_quat (N, 2, 4) wxyz, world frame.
    """
    g = torch.tensor([0.0, 0.0, -1.0]).expand(feet_quat.shape[:-1] + (3,))
    g_foot = R.quat_rotate_inverse(feet_quat, g)  # gravity in each foot frame
    d = (feet_pos[:, 0, :2] - feet_pos[:, 1, :2]).norm(dim=-1)
    return {
        "torque_limits": (tau_pd.abs() > tau_max).float().sum(-1),
        "dof_pos_limits": ((q < q_lo) | (q > q_hi)).float().sum(-1),
        "energy": (tau * qdot).norm(dim=-1),
        "dof_vel": (qdot**2).sum(-1),
        "action_rate": ((action - prev_action) ** 2).sum(-1),
        "torque": tau.norm(dim=-1),
        "ang_vel": (root_ang_vel**2).sum(-1),
        "base_vel": (root_lin_vel**2).sum(-1),
        "feet_distance": 1.0 - feet_distance_reward(d, w.feet_d_min, w.feet_d_max),
        "feet_orientation": g_foot[..., :2].norm(dim=-1).sqrt().sum(-1),
    }


def table_c_factor(pen: dict[str, torch.Tensor], w: TableCWeights = TableCWeights()) -> torch.Tensor:
    """``exp(-sum_k w_k p_k)`` (N,)."""
    wd = asdict(w)
    return torch.exp(-sum(wd[k] * v for k, v in pen.items()))


class TableCVecEnv(RslRlVecEnv):
    """The rsl_rl adapter with the Table C factor multiplied into the non-termination part of the reward.

    The penalties are read from the simulator after the step; for envs that were reset inside the step the state is
    already the new episode's (their reward is dominated by the termination term or a time-out bootstrap).
    """

    def __init__(self, env, weights: TableCWeights = TableCWeights(), foot_bodies=("left_ankle_roll_link",
                                                                               "right_ankle_roll_link")):
        super().__init__(env, actor_goal="goal_full")
        self.weights = weights
        sc, m = env.scene, env.scene.model
        self._feet = np.array([m.body(b).id for b in foot_bodies])
        self._root = int(sc.body_ids[0])
        j = m.actuator_trnid[:, 0]
        self._kp = torch.as_tensor(m.actuator_gainprm[:, 0], dtype=torch.float32)
        self._kd = torch.as_tensor(-m.actuator_biasprm[:, 2], dtype=torch.float32)
        self._tau_max = torch.as_tensor(m.jnt_actfrcrange[j, 1], dtype=torch.float32)
        self._q_lo = torch.as_tensor(m.jnt_range[j, 0], dtype=torch.float32)
        self._q_hi = torch.as_tensor(m.jnt_range[j, 1], dtype=torch.float32)
        self._prev = torch.zeros(env.num_envs, env.num_actions)

    def step(self, actions: torch.Tensor):
        ctrl = self.env.action_map(actions.detach().cpu())
        td, rew, dones, extras = super().step(actions)
        f = self.env.backend.fields()
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
        sc = self.env.scene
        q, qd = t(f["qpos"][:, sc.actuator_qpos_adr]), t(f["qvel"][:, sc.actuator_dof_adr])
        lin, ang = self.env.backend.body_velocities(f)
        pen = g1_penalties(self._kp * (ctrl - q) - self._kd * qd, self._tau_max, q, self._q_lo, self._q_hi, qd,
                           t(f["qfrc_actuator"][:, sc.actuator_dof_adr]), actions.detach().cpu(), self._prev,
                           t(ang[:, self._root]), t(lin[:, self._root]), t(f["xpos"][:, self._feet]),
                           t(f["xquat"][:, self._feet]), self.weights)
        factor = table_c_factor(pen, self.weights)
        terminated = dones.bool() & ~extras["time_outs"].bool()
        r_ter = -self.env.cfg.w_ter * terminated.float()
        rew = (rew - r_ter) * factor + r_ter
        self._prev = torch.where(dones.bool()[:, None], 0.0, actions.detach().cpu())
        extras["log"]["/reward/table_c"] = factor.mean()
        for k, v in pen.items():
            extras["log"][f"/table_c/{k}"] = v.mean()
        return td, rew, dones, extras
