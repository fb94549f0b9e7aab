"""Wrappers around :class:`swarm_env.SwarmEnv`, one concern each.

* :class:`MetricsRecorder` (``metrics.py``): coverage, connectivity and completion
  time for any policy, with an episode summary in ``infos``.
* :class:`FlattenObservation` (``flatten.py``): each agent's Dict observation as
  one flat float32 Box.
* :class:`RecordReplay` (``replay.py``): records an episode and writes it as one
  self-contained interactive HTML replay (``write_html``).
* :class:`CentralisedSwarmEnv` (``single_agent.py``): a Gymnasium single-agent
  view, one controller over all AR slots.
* :class:`CentralisedSwarmVectorEnv` (``vector.py``): B of those as one Gymnasium
  ``VectorEnv``, stepped by the array core.
"""

from __future__ import annotations

from .flatten import *  # noqa: F403
from .flatten import __all__ as _flatten_all
from .metrics import MetricsRecorder
from .replay import RecordReplay
from .single_agent import *  # noqa: F403
from .single_agent import __all__ as _single_all
from .vector import CentralisedSwarmVectorEnv

__all__ = ["MetricsRecorder", "RecordReplay", "CentralisedSwarmVectorEnv", *_flatten_all, *_single_all]
