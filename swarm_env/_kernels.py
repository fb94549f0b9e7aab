"""The compiled kernels under one name: ``from . import _kernels as _k``; ``_k.bfs(...)``.

The kernels live in :mod:`swarm_env.kernels`, one module per concern
(proximity, graph, frontier, coverage, observation, dynamics). The modules of
the package call them as attributes of this module, so a profiler can wrap
each one here (``benchmarks/profile_step.py``).
"""

from __future__ import annotations

from .kernels import *  # noqa: F403
from .kernels import __all__  # noqa: F401
