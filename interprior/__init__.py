"""interprior: HOI motion datasets -> physics-ready references -> the InterPrior controller on MuJoCo.

Conventions used everywhere inside the package (converted only at I/O boundaries):
quaternions wxyz, metres, seconds, radians, z up, floor at z = 0, 30 Hz references.
"""

from interprior._version import __version__

__all__ = ["__version__"]
