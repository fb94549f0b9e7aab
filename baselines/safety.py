"""A connectivity safety layer: any controller's moves, held to keep the leader's BFS tree.

Each AR knows the relative position of its parent in the spanning tree T of
the leader's BFS (``parents_rel[0]``, Section 4.1), and of its closeARs with
their hop counts and sensor states. If every edge of T is still shorter than
``r_sc`` after the step, T still spans the leader's component and the network
stays connected. Either end of an edge may move, so each AR keeps its next
position within

    R = r_sc - margin - S_max dt,   margin = 5 sqrt(2) N + 1 m

of the *current* position of every AR it must stay linked to -- its *anchors*:
its parent, and the sensing neighbours one hop farther from the leader (its
possible children that hold station, Theorem 2, and so cannot follow). Since
the other end moves at most ``S_max dt`` plus process noise (N: its strength;
an AR that stands still feels none), such an edge survives. A command leaving
that intersection of balls is projected onto it (alternating projections); an
AR whose anchors already lie beyond R (the deployment or noise put them
there) holds still -- except that one whose parent alone is too far heads
straight for it -- and an AR without a parent (cut off) holds still. Only the
velocity part of an action changes.

It keeps the network connected in the runs of the tests; it is a guard under
the stated bound, not a proof for every case (e.g. a possible child that does
not sense and chooses to hold is not an anchor).

:class:`SafetyLayer` wraps any :class:`~swarm_env.policies.Policy`;
:class:`SafePPOPolicy` (``evaluate.py --policy ppo-safe --model PATH``) is
the learned policy with the layer, as part of the policy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.actions import ActionDict
from swarm_env.schema import CLOSE_FLAG, SELF

from ..policies.base import Policy, stack_observations
from ._common import project_to_balls
from .ppo import PPOPolicy

__all__ = ["keep_links", "safe_actions", "SafetyLayer", "SafePPOPolicy", "SAFETY_KEYS"]

# The observation keys the layer reads.
SAFETY_KEYS = ("self", "parents_rel", "parents_id", "close_rel", "close_mask", "close_hops",
               "close_flags")


def keep_links(actions: np.ndarray, anchors: np.ndarray, valid: np.ndarray, parent: np.ndarray,
               max_speed: np.ndarray, dt: float, reach: float) -> np.ndarray:
    """The actions with each AR's step held within ``reach`` of its anchors.

    Parameters
    ----------
    actions : (m, 5) float
        Actions as the env reads them (velocity in units of S_i, norm-clipped to 1).
    anchors : (m, e, 3) float
        Anchors relative to each AR, metres; column 0 is the leader-tree parent.
    valid : (m, e) bool
        Real anchors (column 0 false: no parent).
    parent : (m,) bool
        Whether the AR must have a parent (every AR but the leader): one
        without holds still.
    max_speed : (m,) float
    dt, reach : float

    Returns
    -------
    (m, 5) float32
    """
    out = np.array(actions, dtype=np.float64)
    a = np.clip(out[:, :3], -1.0, 1.0)
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.where(norm > 1.0, a / np.maximum(norm, 1e-12), a)
    s = max_speed * dt
    step = a * s[:, None]  # the displacement commanded, metres
    dist = np.linalg.norm(anchors, axis=2)
    beyond = valid & (dist > reach)
    # The parent alone too far: straight for it (its other anchors permitting, below).
    to_parent = beyond[:, 0] & ~beyond[:, 1:].any(axis=1)
    d = anchors[to_parent, 0]
    step[to_parent] = d / np.maximum(dist[to_parent, :1], 1e-12) * np.minimum(dist[to_parent, :1],
                                                                              s[to_parent, None])
    check = valid.copy()
    check[to_parent, 0] = False
    step = project_to_balls(step, anchors, np.full(valid.shape, reach), check)
    left = np.linalg.norm(step[:, None, :] - anchors, axis=2)
    broken = (check & (left > reach + 1e-6)).any(axis=1)
    hold = broken | beyond[:, 1:].any(axis=1) | (parent & ~valid[:, 0])
    step[hold] = 0.0
    # Never faster than S_i (a projection can lengthen a step).
    over = np.linalg.norm(step, axis=1) > s
    step[over] *= (s[over] / np.linalg.norm(step[over], axis=1))[:, None]
    out[:, :3] = step / s[:, None]
    return out.astype(np.float32)


def safe_actions(actions: np.ndarray, obs: Mapping[str, np.ndarray], config: Any) -> np.ndarray:
    """:func:`keep_links` for rows of observations ``obs`` (each key (m, ...), as stacked);
    ``config`` the public :class:`~swarm_env.config.SwarmConfig`. Rows with S_i = 0 (empty
    slots) are left as they are."""
    own = np.asarray(obs["self"])
    speed = np.asarray(own[:, SELF.max_speed], dtype=np.float64)
    present = speed > 0
    out = np.array(actions, dtype=np.float32)
    if not present.any():
        return out
    own, speed = own[present], speed[present]
    flags = np.asarray(obs["close_flags"])[present]
    hops = np.asarray(obs["close_hops"])[present][..., 0]
    child = ((np.asarray(obs["close_mask"])[present] > 0.5) & (flags[..., CLOSE_FLAG.neighbor] > 0.5)
             & (flags[..., CLOSE_FLAG.sensing] > 0.5) & (own[:, None, SELF.hops_leader] >= 0)
             & (hops == own[:, None, SELF.hops_leader] + 1))
    anchors = np.concatenate([np.asarray(obs["parents_rel"])[present][:, :1],
                              np.asarray(obs["close_rel"])[present]], axis=1).astype(np.float64)
    parent_id = np.asarray(obs["parents_id"])[present].reshape(len(own), -1)[:, :1]
    valid = np.concatenate([parent_id >= 0, child], axis=1)
    s_max = float(np.max(config.max_speeds()))
    reach = config.r_sc - (5.0 * np.sqrt(2.0) * config.noise + 1.0) - s_max * config.dt
    is_leader = own[:, SELF.is_leader] > 0.5
    out[present] = keep_links(np.asarray(actions)[present], anchors, valid, ~is_leader, speed,
                              config.dt, reach)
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
        safe = safe_actions(acts, {k: st[k][rows] for k in SAFETY_KEYS}, self.env.config)
        return ActionDict(names, safe)


class SafePPOPolicy(SafetyLayer):
    """:class:`~swarm_env.baselines.ppo.PPOPolicy` with the connectivity safety layer.

    Parameters are those of ``PPOPolicy`` (``model``: a model.zip written by ``train.py``).
    """

    name = "ppo-safe"

    def __init__(self, model: Any = None, deterministic: bool = True, device: str = "cpu"):
        super().__init__(PPOPolicy(model, deterministic=deterministic, device=device))
