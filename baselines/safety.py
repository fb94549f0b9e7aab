"""A connectivity safety layer: any controller's moves, held to keep every leader-tree link.

Each AR knows the relative position of its parent in the spanning tree T of
the leader's BFS (``parents_rel[0]``, Section 4.1). If every AR ends the step
within ``r_sc`` of where its parent ends it, every edge of T survives the
step, T still spans the leader's component and the network stays connected
(the argument of Theorem 1 for one step at a time). An AR cannot know where
its parent will be, but the parent moves at most ``S_max dt`` plus process
noise, so the layer keeps the AR's next position within

    R = r_sc - margin - S_max dt,   margin = 5 sqrt(2) N + 1 m

of the parent's *current* position (N: the process-noise strength; both ends
of a link may be shaken), projecting a command that would leave that ball
onto it. An AR already farther than R (noise) heads straight for its parent;
an AR without a parent (cut off from the leader) holds still; the leader,
the root, moves as commanded. Only the velocity part of an action changes.

:class:`SafetyLayer` wraps any :class:`~swarm_env.policies.Policy`;
:class:`SafePPOPolicy` (``evaluate.py --policy ppo-safe --model PATH``) is
the learned policy with the layer, as part of the policy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.schema import SELF

from ..policies.base import Policy, stack_observations
from .ppo import PPOPolicy

__all__ = ["keep_parent_links", "safe_actions", "SafetyLayer", "SafePPOPolicy"]


def keep_parent_links(actions: np.ndarray, parents_rel: np.ndarray, parents_id: np.ndarray,
                      max_speed: np.ndarray, r_sc: float, dt: float, noise: float,
                      s_max: float) -> np.ndarray:
    """The actions with their velocity held to the leader-tree parent's ball.

    Parameters
    ----------
    actions : (m, 5) float
        Actions as the env reads them (velocity in units of S_i, norm-clipped to 1).
    parents_rel : (m, 2, 3) float
        Relative positions of the two BFS parents (row 0: the leader's tree), metres.
    parents_id : (m, 2) float or int
        Their ids, ``-1`` for none: such an AR holds still (the caller exempts the root).
    max_speed : (m,) float
        S_i of each AR.
    r_sc, dt, noise, s_max : float
        Range, sample time, process-noise strength and the largest S_j.

    Returns
    -------
    (m, 5) float32
    """
    out = np.array(actions, dtype=np.float64)
    a = np.clip(out[:, :3], -1.0, 1.0)
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.where(norm > 1.0, a / np.maximum(norm, 1e-12), a)
    step = a * (max_speed * dt)[:, None]  # the displacement commanded, metres
    d = np.asarray(parents_rel, dtype=np.float64)[:, 0]
    has_parent = np.asarray(parents_id)[:, 0] >= 0
    reach = r_sc - (5.0 * np.sqrt(2.0) * noise + 1.0) - s_max * dt
    gap = step - d
    off = np.linalg.norm(gap, axis=1)
    dist = np.linalg.norm(d, axis=1)
    inside = dist <= reach
    project = has_parent & inside & (off > reach)
    step[project] = d[project] + gap[project] * (reach / off[project])[:, None]
    far = has_parent & ~inside
    towards = d[far] / np.maximum(dist[far], 1e-12)[:, None]
    step[far] = towards * np.minimum(dist[far], max_speed[far] * dt)[:, None]
    step[~has_parent] = 0.0
    out[:, :3] = step / (max_speed * dt)[:, None]
    return out.astype(np.float32)


def safe_actions(actions: np.ndarray, parents_rel: np.ndarray, parents_id: np.ndarray,
                 own: np.ndarray, config: Any) -> np.ndarray:
    """:func:`keep_parent_links` for rows of observations: ``own`` (m, 5) is the ``self`` block
    (S_i, whether the AR is the leader, which moves as commanded); ``config`` the public
    :class:`~swarm_env.config.SwarmConfig`. Rows with S_i = 0 (empty slots) are left as they are."""
    speed = np.asarray(own[:, SELF.max_speed], dtype=np.float64)
    present = speed > 0
    s_max = float(np.max(config.max_speeds()))
    out = np.array(actions, dtype=np.float32)
    out[present] = keep_parent_links(np.asarray(actions)[present], parents_rel[present],
                                     parents_id[present], speed[present], config.r_sc, config.dt,
                                     config.noise, s_max)
    # The leader is the root of T: it moves as commanded.
    lead = present & (np.asarray(own[:, SELF.is_leader]) > 0.5)
    out[lead, :3] = np.asarray(actions)[lead, :3]
    return out


class SafetyLayer(Policy):
    """Any controller, its moves held by :func:`keep_parent_links`.

    Parameters
    ----------
    inner : Policy
        The controller whose actions are made safe.
    """

    name = "safe"

    def __init__(self, inner: Policy):
        self.inner = inner

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        self.inner.reset(env, seed)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        proposed = self.inner.act(observations)
        if not proposed:
            return proposed
        agents, st = stack_observations(observations)
        row = {a: k for k, a in enumerate(agents)}
        names = [a for a in proposed if a in row]
        rows = np.fromiter((row[a] for a in names), np.intp, len(names))
        acts = np.stack([np.asarray(proposed[a], np.float64) for a in names])
        safe = safe_actions(acts, st["parents_rel"][rows], st["parents_id"][rows], st["self"][rows],
                            self.env.config)
        return dict(zip(names, safe))


class SafePPOPolicy(SafetyLayer):
    """:class:`~swarm_env.baselines.ppo.PPOPolicy` with the connectivity safety layer.

    Parameters are those of ``PPOPolicy`` (``model``: a model.zip written by ``train.py``).
    """

    name = "ppo-safe"

    def __init__(self, model: Any = None, deterministic: bool = True, device: str = "cpu"):
        super().__init__(PPOPolicy(model, deterministic=deterministic, device=device))
