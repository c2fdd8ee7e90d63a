"""Multi-process training by ``torchrun`` with DDP-style gradient averaging (GPU: nccl; CPU: gloo).

``torchrun --standalone --nproc_per_node=K -m interprior.cli train expert ...`` starts K copies of the trainer;
each runs its own environments (seed + rank) and rollout, and :class:`interprior.train.ppo.InterMimicPPO` averages
the gradients of every minibatch across processes (rsl_rl's ``reduce_parameters``: all-reduce in buckets, divided
by the world size) after rank 0's initial parameters were broadcast (``broadcast_parameters``), so the replicas
stay identical.  Observation normalisers reduce their statistics across processes too (rsl_rl's
``EmpiricalNormalization``).  Only rank 0 writes checkpoints, logs and curves.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    def multi_gpu_cfg(self) -> dict | None:
        """The ``multi_gpu_cfg`` rsl_rl's PPO takes (None in a single process)."""
        if not self.enabled:
            return None
        return {"global_rank": self.rank, "local_rank": self.local_rank, "world_size": self.world_size}


def init_distributed() -> DistInfo:
    """Join the process group torchrun described in the environment (``WORLD_SIZE``/``RANK``/``LOCAL_RANK``);
    a single process when they are absent."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    import torch.distributed as dist

    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def any_rank(flag: bool, info: DistInfo) -> bool:
    """True on every rank if ``flag`` is true on any (e.g. rank 0's wall-clock stop)."""
    if not info.enabled:
        return flag
    import torch.distributed as dist

    t = torch.tensor([1.0 if flag else 0.0])
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def shutdown(info: DistInfo) -> None:
    if info.enabled:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()
