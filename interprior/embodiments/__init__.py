"""Simulated embodiments: the SMPL-X humanoid (InterMimic's 52 bodies) and the Unitree G1 (29 DoF; 39-body variant).

Use :func:`get_embodiment` (``"smplx_humanoid"``, ``"g1"``, ``"g1_39"``) and :func:`list_embodiments`.
"""

from interprior.embodiments.pd import PDConfig
from interprior.embodiments.registry import (
    CollisionPrimitive,
    EmbodimentSpec,
    get_embodiment,
    list_embodiments,
    register_embodiment,
)

__all__ = ["CollisionPrimitive", "EmbodimentSpec", "PDConfig", "get_embodiment", "list_embodiments",
           "register_embodiment"]  # fmt: skip
