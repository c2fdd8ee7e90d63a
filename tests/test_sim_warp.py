"""MuJoCo Warp backend (optional ``gpu`` extra) against the C backend on the same MjSpec model.

Runs one Warp world on the CPU device (no CUDA needed) or on CUDA when present.  Slow: Warp compiles its kernels
on first use (1-3 min on the 2-core CPU box; cached afterwards under ``WARP_CACHE_PATH``).
"""

from __future__ import annotations

import importlib.util
import os
import tempfile

import numpy as np
import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("mujoco_warp") is None, reason="mujoco_warp not installed ([gpu] extra)"),
]


def test_warp_world_matches_c_backend():
    os.environ.setdefault("WARP_CACHE_PATH", os.path.join(tempfile.gettempdir(), "interprior_warp_cache"))
    from interprior.embodiments import g1_constants as C
    from interprior.sim.backend import MujocoCBackend, MujocoWarpBackend
    from interprior.sim.scene import BoxObject, build_embodiment_scene

    sc = build_embodiment_scene("g1", BoxObject())
    q = sc.model.qpos0.copy()
    q[sc.root_qpos_adr + 2] = C.STAND_ROOT_HEIGHT
    q[sc.actuator_qpos_adr] = [C.STAND_JOINT_POS.get(j, 0.0) for j in C.JOINT_NAMES]
    q[sc.object_qpos_adr:sc.object_qpos_adr + 3] = [0.45, 0.0, 0.2]
    import warp as wp

    device = "cuda:0" if wp.is_cuda_available() else "cpu"
    wb = MujocoWarpBackend(sc, 1, device=device)
    cb = MujocoCBackend(sc, 1, nthread=1)
    for b in (wb, cb):
        b.set_state([0], q[None], np.zeros((1, sc.model.nv)))
    ctrl = q[sc.actuator_qpos_adr][None] + 0.1  # move away from the pose so that the PD loop works
    for _ in range(15):
        wb.step(ctrl)
        cb.step(ctrl)
    w, c = wb.fields(), cb.fields()
    np.testing.assert_allclose(w["qpos"].cpu().numpy(), c["qpos"], atol=1e-4)
    np.testing.assert_allclose(w["xpos"].cpu().numpy(), c["xpos"], atol=1e-4)
    np.testing.assert_array_equal(w["sensordata"].cpu().numpy(), c["sensordata"])  # same object contacts
    moved = np.abs(c["qpos"][0] - q).max()
    assert moved > 0.05  # the trajectory is not trivially the initial state
