"""The engine: the state of the swarms and their step, as arrays; no RL API.

Nothing here imports gymnasium, pettingzoo, the policies, the baselines or the
training code; the adapters (:mod:`swarm_env.env`, :mod:`swarm_env.vector`)
and the wrappers are built on it.

- :mod:`~swarm_env.engine.batch`: :class:`SwarmBatch`, B swarms and their one step path.
- :mod:`~swarm_env.engine.core`: :class:`SwarmCore`, one swarm's state (Sections 3-5).
- :mod:`~swarm_env.engine.view`: :class:`SwarmView`, the read-only, typed view of one swarm.
- :mod:`~swarm_env.engine.world`: the world of Eq. (10): positions, alive, sensors.
- :mod:`~swarm_env.engine.proximity`: closeARs and neighbour edges (A1), kept between steps.
- :mod:`~swarm_env.engine.frontier`: frontierPts (Section 3.1) and the coverage estimate.
- :mod:`~swarm_env.engine.messaging`: the distributed BFS under message loss and delay.
- :mod:`~swarm_env.engine.state`: the centralised state vector for critics.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SwarmBatch", "SwarmCore", "SwarmView"]

# (Imported on first use: the config imports engine.frontier, and the core imports the config.)
_LAZY = {"SwarmBatch": "batch", "SwarmCore": "core", "SwarmView": "view"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
