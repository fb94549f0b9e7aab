"""The Gymnasium spaces of one AR and of one swarm, built from the schema: the adapters' one source.

The ParallelEnv (per agent), the vector env (batched) and the wrappers build
their spaces here, once per env, from the bound schema
(:class:`~swarm_env.schema.ObsLayout`) and the state layout
(:mod:`swarm_env.engine.state`).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .engine.core import ACTION_DIM
from .engine.state import state_bounds
from .schema import OBS_KEYS, ObsLayout

__all__ = ["observation_space", "action_space", "state_space"]


def observation_space(layout: ObsLayout) -> spaces.Dict:
    """One AR's observation: a Dict of float32 Boxes, one per schema key."""
    return spaces.Dict({key: spaces.Box(*layout.bounds(key), dtype=np.float32) for key in OBS_KEYS})


def action_space() -> spaces.Box:
    """One AR's action: velocity (3), sensor switch and the leader's message, ``Box(-1, 1, (5,))``."""
    return spaces.Box(-1.0, 1.0, (ACTION_DIM,), dtype=np.float32)


def state_space(n_slots: int) -> spaces.Box:
    """One swarm's centralised state, ``(n_slots * 7,)`` float32."""
    return spaces.Box(*state_bounds(n_slots), dtype=np.float32)
