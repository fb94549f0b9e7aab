"""Heuristic and learned peers of the paper's controller, on the same :class:`~swarm_env.policies.Policy` API.

Importing this package registers them in :mod:`swarm_env.registry` (after
``paper``: :mod:`swarm_env.policies` is imported first), each by a
``"module:Class"`` string so that a module and its extras (torch for
``ppo``, Ray for ``rllib``) load only when that policy is made.
"""

from __future__ import annotations

if __name__ != "swarm_env.baselines":  # e.g. `import baselines` with the repository root on sys.path
    raise ImportError(f"import swarm_env.baselines, not {__name__}: the repository's baselines/ folder is "
                      "the package swarm_env.baselines (one copy of its classes)")

from ..policies import register_policy

_BASELINES = {
    "random": "random_policy:RandomPolicy",
    "gas": "gas:GasPolicy",
    "lloyd": "lloyd:LloydPolicy",
    "concurrent": "concurrent:ConcurrentPolicy",
    "concurrent-vehicle": "concurrent.vehicle:VehicleConcurrentPolicy",
    "ppo": "ppo:PPOPolicy",
    "ppo-safe": "safety:SafePPOPolicy",
    "ppo-residual": "residual:ResidualPPOPolicy",
    "rllib": "rllib:RLlibPolicy",
}
for _name, _target in _BASELINES.items():
    register_policy(_name, f"{__name__}.{_target}")
del _name, _target
