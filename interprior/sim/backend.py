"""Simulator backends behind one small interface: C MuJoCo on the CPU, MuJoCo Warp on the GPU.

Both step N copies of one compiled scene (:class:`interprior.sim.scene.Scene`) and expose the state as arrays
of shape ``(N, ...)``.  The C backend uses ``mujoco.batch.Batch`` (mujoco >= 4): a native thread pool with the
GIL released and live numpy views over every simulation's ``MjData`` (measured 5.4-5.7k G1+box env-steps/s per
core, measurements.md §3; the same as a process pool, without the IPC).  ``mujoco.rollout`` is as fast but wants a
whole open-loop control sequence per call, which a closed-loop policy does not have.

Conventions of every backend:
  * ``step(ctrl)`` applies ``ctrl (N, nu)`` (PD position targets, rad) for ``scene.config.substeps`` physics steps
    and leaves position- and velocity-dependent fields (``xpos``, ``xquat``, ``cvel``, sensors) current.
  * ``body_velocities()`` returns world-frame linear velocity of each body **origin** and world angular velocity.
"""

from __future__ import annotations

import abc

import numpy as np


class Backend(abc.ABC):
    """N simulations of one scene; arrays are numpy (C backend) or torch (Warp backend), leading dim N."""

    def __init__(self, scene, num_envs: int):
        self.scene = scene
        self.model = scene.model
        self.num_envs = int(num_envs)

    # -- state ------------------------------------------------------------------------------------------
    @abc.abstractmethod
    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Write ``qpos (n, nq)`` and ``qvel (n, nv)`` into simulations ``ids`` and recompute derived fields."""

    @abc.abstractmethod
    def step(self, ctrl) -> None:
        """Apply ``ctrl (N, nu)`` for ``substeps`` physics steps."""

    @abc.abstractmethod
    def fields(self) -> dict:
        """Current arrays: qpos (N, nq), qvel (N, nv), xpos (N, nbody, 3), xquat (N, nbody, 4) wxyz, cvel
        (N, nbody, 6) [ang, lin] at the subtree CoM, subtree_com (N, nbody, 3), sensordata (N, nsensordata),
        qfrc_actuator (N, nv)."""

    @abc.abstractmethod
    def add_velocity(self, ids: np.ndarray, dof_adr: int, dv: np.ndarray) -> None:
        """Add ``dv (n, k)`` to ``qvel[ids, dof_adr:dof_adr+k]`` (velocity impulses)."""

    def apply_dynamics(self, params: dict) -> None:  # pragma: no cover - backends override when supported
        raise NotImplementedError(f"{type(self).__name__} does not randomise dynamics")

    def apply_object_variants(self, variant: np.ndarray) -> None:  # pragma: no cover - backends override
        raise NotImplementedError(f"{type(self).__name__} does not randomise object shapes")

    # -- derived ----------------------------------------------------------------------------------------
    def body_velocities(self, f: dict | None = None):
        """(lin (N, nbody, 3) m/s at body origins, ang (N, nbody, 3) rad/s), world frame, from ``cvel``."""
        f = f or self.fields()
        cvel, xpos, com = f["cvel"], f["xpos"], f["subtree_com"]
        root = self.model.body_rootid
        ang, lin = cvel[..., :3], cvel[..., 3:]
        r = xpos - com[:, root]
        cross = np.cross if isinstance(ang, np.ndarray) else _torch_cross
        return lin + cross(ang, r), ang


def _torch_cross(a, b):
    import torch

    return torch.linalg.cross(a, b, dim=-1)


class MujocoCBackend(Backend):
    """C MuJoCo via ``mujoco.batch.Batch`` (persistent MjData per simulation, ``nthread`` native threads)."""

    FIELDS = ("qpos", "qvel", "ctrl", "xpos", "xquat", "cvel", "subtree_com", "sensordata", "qfrc_actuator")

    def __init__(self, scene, num_envs: int, nthread: int = 0):
        super().__init__(scene, num_envs)
        import mujoco
        from mujoco.batch import Batch

        self._mj = mujoco
        self.batch = Batch(self.model, self.num_envs, nthread=nthread, persistent=True)
        self.views = {k: self.batch.bind(k) for k in self.FIELDS}
        self.batch.reset()
        ob = scene.object_body_id
        # per-simulation object mass properties before dynamics randomisation (apply_object_variants changes them)
        self._obj_base = None if ob < 0 else {
            "mass": np.full(self.num_envs, self.model.body_mass[ob]),
            "inertia": np.tile(self.model.body_inertia[ob], (self.num_envs, 1)),
            "ipos": np.tile(self.model.body_ipos[ob], (self.num_envs, 1))}

    def set_state(self, ids, qpos, qvel) -> None:
        ids = np.asarray(ids, dtype=np.int64)
        self.views["qpos"][ids] = qpos
        self.views["qvel"][ids] = qvel
        self.batch.forward(ids, stage=self._mj.mjtStage.mjSTAGE_VEL)

    def step(self, ctrl) -> None:
        self.views["ctrl"][:] = ctrl
        self.batch.step(nstep=self.scene.config.substeps, stage=self._mj.mjtStage.mjSTAGE_VEL)

    def fields(self) -> dict:
        v = self.views
        n, nb = self.num_envs, self.model.nbody
        return {"qpos": v["qpos"], "qvel": v["qvel"], "xpos": v["xpos"].reshape(n, nb, 3),
                "xquat": v["xquat"].reshape(n, nb, 4), "cvel": v["cvel"].reshape(n, nb, 6),
                "subtree_com": v["subtree_com"].reshape(n, nb, 3), "sensordata": v["sensordata"],
                "qfrc_actuator": v["qfrc_actuator"]}

    def add_velocity(self, ids, dof_adr, dv) -> None:
        ids = np.asarray(ids, dtype=np.int64)
        k = dv.shape[-1]
        self.views["qvel"][ids, dof_adr:dof_adr + k] += dv

    def apply_dynamics(self, params: dict) -> None:
        """Per-simulation object mass/inertia/CoM, friction, robot base mass/CoM, PD gain scales.

        ``params`` is :func:`interprior.sim.perturbations.sample_dynamics` output (tensors or arrays, leading N).
        Uses ``Batch.expand`` (per-simulation model fields) and ``set_const`` for the derived constants.
        """
        p = {k: np.asarray(v.cpu() if hasattr(v, "cpu") else v, dtype=np.float64) for k, v in params.items()}
        m, sc, b = self.model, self.scene, self.batch
        ob, root, base = sc.object_body_id, sc.body_ids[0], self._obj_base
        if ob >= 0 and ("obj_mass_scale" in p or "obj_inertia_scale" in p):
            mass, inertia = b.expand("body_mass"), b.expand("body_inertia")
            ms = p.get("obj_mass_scale", np.ones(self.num_envs))
            mass[:, ob] = base["mass"] * ms
            inertia[:, ob] = base["inertia"] * (ms * p.get("obj_inertia_scale", np.ones(self.num_envs)))[:, None]
        if ob >= 0 and "obj_com_offset" in p:
            b.expand("body_ipos")[:, ob] = base["ipos"] + p["obj_com_offset"]
        if "base_mass_offset" in p:
            b.expand("body_mass")[:, root] = m.body_mass[root] + p["base_mass_offset"]
        if "base_com_offset" in p:
            b.expand("body_ipos")[:, root] = m.body_ipos[root] + p["base_com_offset"]
        if "friction" in p:
            fr = b.expand("geom_friction")
            sel = np.flatnonzero((m.geom_bodyid == ob) | (m.geom_bodyid == 0))
            fr[:, sel, 0] = p["friction"][:, None]
        if "kp_scale" in p:  # position actuator: gain = kp, bias = [0, -kp, -kv]
            g, bi = b.expand("actuator_gainprm"), b.expand("actuator_biasprm")
            g[:, :, 0] = m.actuator_gainprm[:, 0] * p["kp_scale"][:, None]
            bi[:, :, 1] = m.actuator_biasprm[:, 1] * p["kp_scale"][:, None]
        if "kd_scale" in p:
            bi = b.expand("actuator_biasprm")
            bi[:, :, 2] = m.actuator_biasprm[:, 2] * p["kd_scale"][:, None]
        b.set_const()

    def apply_object_variants(self, variant: np.ndarray) -> None:
        """Give simulation i object shape ``variant[i]`` of ``scene.variants``: only that shape's geoms collide
        (and render), and the object body takes its mass, centre of mass and inertia.  Call before
        :meth:`apply_dynamics`, whose object factors then apply to each simulation's own shape."""
        from interprior.sim.scene import FLOOR_BIT, OBJECT_BIT, ROBOT_BIT

        v, b, m = self.scene.variants, self.batch, self.model
        if v is None:
            raise ValueError("the scene has no object variants (build it with shapes=ShapeRandomization(count>0))")
        variant = np.asarray(variant, dtype=np.int64)
        if variant.shape != (self.num_envs,) or variant.min() < 0 or variant.max() >= v.count:
            raise ValueError(f"variant must be ({self.num_envs},) ints in [0, {v.count}), got {variant.shape}")
        ct, ca, rgba = b.expand("geom_contype"), b.expand("geom_conaffinity"), b.expand("geom_rgba")
        alpha = float(m.geom_rgba[v.geom_ids[0], 3].max())  # shape 0's opacity (the variants compile invisible)
        for k, gids in enumerate(v.geom_ids):
            on = (variant == k)[:, None]
            ct[:, gids] = np.where(on, OBJECT_BIT, 0)
            ca[:, gids] = np.where(on, ROBOT_BIT | FLOOR_BIT, 0)
            rgba[:, gids, 3] = np.where(on, alpha, 0.0)
        ob = self.scene.object_body_id
        self._obj_base = {"mass": v.mass[variant], "inertia": v.inertia[variant], "ipos": v.ipos[variant]}
        b.expand("body_mass")[:, ob] = self._obj_base["mass"]
        b.expand("body_inertia")[:, ob] = self._obj_base["inertia"]
        b.expand("body_ipos")[:, ob] = self._obj_base["ipos"]
        b.expand("body_iquat")[:, ob] = v.iquat[variant]
        b.set_const()


class MujocoWarpBackend(Backend):
    """MuJoCo Warp (``pip install interprior[gpu]``) over the same compiled scene; arrays are torch views.

    ``mujoco_warp`` is imported lazily; ``device`` is a warp device string ("cuda:0", or "cpu" for CI checks:
    one CPU world reproduces the C backend's G1 + box trajectory to 2e-7 over 15 control steps, after a
    one-off kernel compile of 1-3 min; ``tests/test_sim_warp.py``).
    Contact buffers are sized from the C engine's statistics (``nconmax`` per world, ``njmax`` rows per world).
    """

    def __init__(self, scene, num_envs: int, device: str = "cuda:0", nconmax: int = 64, njmax: int = 256):
        super().__init__(scene, num_envs)
        import mujoco
        import mujoco_warp as mjw
        import warp as wp

        self._mj, self._mjw, self._wp = mujoco, mjw, wp
        self.device = device
        self._host_data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self._host_data)
        with wp.ScopedDevice(device):
            self.wmodel = mjw.put_model(self.model)
            try:  # the per-step "linesearch iterations limit reached" prints (measurements.md §3)
                self.wmodel.opt.warn_overflow = 0
            except AttributeError:  # pragma: no cover - older mujoco_warp
                pass
            self.wdata = mjw.put_data(self.model, self._host_data, nworld=self.num_envs, nconmax=nconmax, njmax=njmax)
        self._t = {k: wp.to_torch(getattr(self.wdata, k)) for k in
                   ("qpos", "qvel", "ctrl", "xpos", "xquat", "cvel", "subtree_com", "sensordata", "qfrc_actuator")}

    def _forward(self) -> None:
        with self._wp.ScopedDevice(self.device):
            self._mjw.forward(self.wmodel, self.wdata)

    def set_state(self, ids, qpos, qvel) -> None:
        import torch

        idx = torch.as_tensor(np.asarray(ids), device=self._t["qpos"].device, dtype=torch.long)
        self._t["qpos"][idx] = torch.as_tensor(qpos, dtype=self._t["qpos"].dtype, device=idx.device)
        self._t["qvel"][idx] = torch.as_tensor(qvel, dtype=self._t["qvel"].dtype, device=idx.device)
        self._forward()

    def step(self, ctrl) -> None:
        import torch

        self._t["ctrl"][:] = torch.as_tensor(ctrl, dtype=self._t["ctrl"].dtype, device=self._t["ctrl"].device)
        with self._wp.ScopedDevice(self.device):
            for _ in range(self.scene.config.substeps):
                self._mjw.step(self.wmodel, self.wdata)
        self._forward()  # make pos/vel-dependent fields describe the new state, as the C backend does

    def fields(self) -> dict:
        return dict(self._t)

    def add_velocity(self, ids, dof_adr, dv) -> None:
        import torch

        idx = torch.as_tensor(np.asarray(ids), device=self._t["qvel"].device, dtype=torch.long)
        k = dv.shape[-1]
        self._t["qvel"][idx, dof_adr:dof_adr + k] += torch.as_tensor(dv, dtype=self._t["qvel"].dtype, device=idx.device)


def make_backend(scene, num_envs: int, kind: str = "cpu", **kwargs) -> Backend:
    """``kind``: "cpu" (C MuJoCo, :class:`MujocoCBackend`) or "warp" (:class:`MujocoWarpBackend`)."""
    if kind == "cpu":
        return MujocoCBackend(scene, num_envs, **kwargs)
    if kind == "warp":
        return MujocoWarpBackend(scene, num_envs, **kwargs)
    raise ValueError(f"backend kind must be 'cpu' or 'warp', got {kind!r}")
