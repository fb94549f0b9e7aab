"""Compiled inner loops of the step hot path (numba, cached on disk), one module per concern.

Each kernel does for every AR at once, in one compiled loop, what a numpy
formulation would do with tens of small array calls, whose fixed overhead (not
the arithmetic) would dominate a step at the paper's N = 100. The kernels keep
the exact arithmetic of the numpy references the tests compare them with --
squared distances summed as ``(dx^2 + dy^2) + dz^2`` in float64, no fast-math,
so no fused multiply-adds -- and therefore their decisions bit for bit.

Nothing here knows the env: plain arrays in, plain arrays out.
"""

from __future__ import annotations

from .coverage import *  # noqa: F403
from .coverage import __all__ as _coverage
from .dynamics import *  # noqa: F403
from .dynamics import __all__ as _dynamics
from .frontier import *  # noqa: F403
from .frontier import __all__ as _frontier
from .graph import *  # noqa: F403
from .graph import __all__ as _graph
from .observation import *  # noqa: F403
from .observation import __all__ as _observation
from .proximity import *  # noqa: F403
from .proximity import __all__ as _proximity
from .reuse import *  # noqa: F403
from .reuse import __all__ as _reuse
from .step import *  # noqa: F403
from .step import __all__ as _step
from .vehicle import *  # noqa: F403
from .vehicle import __all__ as _vehicle

__all__ = [*_proximity, *_graph, *_frontier, *_coverage, *_observation, *_dynamics,
           *_step, *_vehicle, *_reuse]

# The warnings of the kernels' disk caches, for filters (see _cache).
from ._cache import CorruptCacheWarning, UncachedKernelWarning  # noqa: E402, F401
