"""Gas-particle dispersion (Cheng, Cheng & Nagpal 2005, the paper's ref. [1]) in 3D.

Cheng et al. form a shape by letting every robot that believes it is inside
the shape behave like a gas particle in a closed container: it is pushed away
from its neighbours and does not cross the container's wall; a robot that
believes it is outside wanders randomly. Kim (2022) cites it for its weakness:
random motion can disconnect the network and lose ARs. This policy is that
scheme on the swarm env.

What an AR knows, and from which assumption
-------------------------------------------
* Relative positions of its closeARs (A1, ``close_rel``): the repulsion.
* Whether it is inside the shape. The paper lets an AR test shape membership
  once it is localised (Section 3.1: the leader sends it the shape, Theorem 2
  localises it). We localise every AR connected to the leader at every step by
  chaining the relative vectors of the spanning tree T down from the leader
  (:func:`baselines._common.localise`, Theorem 2's deduction) and let it test
  its own position and its next position against ``env.shape``. An AR cut off
  from the leader cannot localise, so it does not know it is inside: as in
  Cheng et al., it wanders (if it is already sensing it keeps still, since it
  was localised when it settled and has not moved since).
* Its own sensor state and S_i (``self``), ``env.config.dt`` and ``r_sc``.

Motion and the sensor
---------------------
The env makes an AR with its sensor on hold station, so a particle moves with
its sensor off and settles (sensor on) when it is at rest: when the repulsion
on it is below ``settle_threshold`` or when the container's wall stops it. A
settled particle that is pushed harder than ``unsettle_threshold`` (a
neighbour came close) switches its sensor off and moves again in the same
step. The repulsion is linear: a closeAR at distance ``d < repulsion_radius``
pushes with weight ``1 - d / repulsion_radius`` along the line between them,
so it vanishes where the link is about to break -- nothing pulls neighbours
back together, which is why the network can come apart. Moving particles add
a random "thermal" direction of weight ``temperature``; wanderers keep a
random heading and redraw it with probability ``turn_prob`` per step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.schema import SELF

from ..policies.base import Policy, make_actions, stack_observations
from ._common import agent_slots, check_number, localise

__all__ = ["GasPolicy", "repulsion"]


def repulsion(close_rel: np.ndarray, close_mask: np.ndarray, radius: float) -> np.ndarray:
    """Linear gas repulsion from the closeARs.

    Parameters
    ----------
    close_rel : (n, k, 3) float
        Relative positions of the closeARs.
    close_mask : (n, k) float or bool
        Which entries are real closeARs.
    radius : float
        Interaction range; a closeAR at distance ``d`` pushes with weight
        ``max(0, 1 - d / radius)``.

    Returns
    -------
    force : (n, 3) float
        Sum of unit vectors away from each closeAR, weighted; a closeAR at the
        same point pushes with weight 1 along a fixed axis so coincident ARs
        still separate.
    """
    rel = np.asarray(close_rel, dtype=np.float64)
    d = np.linalg.norm(rel, axis=-1)
    mask = np.asarray(close_mask) > 0.5
    weight = np.where(mask, np.clip(1.0 - d / radius, 0.0, 1.0), 0.0)
    safe = np.maximum(d, 1e-9)[..., None]
    unit = np.where(d[..., None] > 1e-9, rel / safe, np.array([1.0, 0.0, 0.0]))
    return -np.einsum("nk,nkc->nc", weight, unit)


class GasPolicy(Policy):
    """ARs inside the shape repel like gas particles; ARs outside wander.

    Parameters
    ----------
    repulsion_radius : float, optional
        Range of the repulsion in metres, > 0; default ``r_sc`` (the range at
        which two ARs are neighbours, as in Cheng et al.).
    gain : float
        Velocity (fraction of S_i) per unit of repulsion, > 0.
    temperature : float
        Weight of the random direction added to a moving particle, >= 0.
    settle_threshold : float
        Repulsion below which a particle settles (sensor on), >= 0.
    unsettle_threshold : float
        Repulsion above which a settled particle moves again, >= settle_threshold.
    turn_prob : float
        Per-step probability that a wanderer draws a new heading, in [0, 1].
    """

    name = "gas"

    def __init__(self, repulsion_radius: float | None = None, gain: float = 2.0,
                 temperature: float = 0.1, settle_threshold: float = 0.05,
                 unsettle_threshold: float = 0.25, turn_prob: float = 0.05):
        self.repulsion_radius = (None if repulsion_radius is None else
                                 check_number("repulsion_radius", repulsion_radius, 0.0, lo_strict=True))
        self.gain = check_number("gain", gain, 0.0, lo_strict=True)
        self.temperature = check_number("temperature", temperature, 0.0)
        self.settle_threshold = check_number("settle_threshold", settle_threshold, 0.0)
        self.unsettle_threshold = check_number("unsettle_threshold", unsettle_threshold,
                                               self.settle_threshold)
        self.turn_prob = check_number("turn_prob", turn_prob, 0.0, 1.0)

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        cfg = env.config
        self.radius = cfg.r_sc if self.repulsion_radius is None else self.repulsion_radius
        self.dt = cfg.dt
        self.heading = self._random_units(cfg.n_slots)

    def _random_units(self, n: int) -> np.ndarray:
        v = self.rng.standard_normal((n, 3))
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents, st = stack_observations(observations)
        n = len(agents)
        if n == 0:
            return {}
        slots = agent_slots(agents)
        pos, localised = localise(st, slots)
        sensing = st["self"][:, SELF.sensing] > 0.5
        step_len = st["self"][:, SELF.max_speed] * self.dt  # metres per step at full speed

        # Only the shape's owner (the leader) or a localised AR can test membership.
        inside = np.zeros(n, dtype=bool)
        if np.any(localised):
            inside[localised] = self.env.shape.contains(pos[localised])

        force = repulsion(st["close_rel"], st["close_mask"], self.radius)
        pressure = np.linalg.norm(force, axis=1)
        push = self.gain * force
        norm = np.linalg.norm(push, axis=1, keepdims=True)
        push = np.where(norm > 1.0, push / np.maximum(norm, 1e-12), push)
        # The container: a particle whose push would carry it out of the shape
        # is held by the wall this step.
        blocked = np.zeros(n, dtype=bool)
        if np.any(inside):
            ahead = pos[inside] + push[inside] * step_len[inside, None]
            blocked[inside] = ~self.env.shape.contains(ahead)

        velocity = np.zeros((n, 3))
        sensor = np.zeros(n)

        # Particles inside the shape.
        at_rest = (pressure < self.settle_threshold) | blocked
        settle = inside & ~sensing & at_rest
        stir = inside & sensing & (pressure > self.unsettle_threshold) & ~blocked
        moving = (inside & ~sensing & ~at_rest) | stir
        sensor[settle] = 1.0
        sensor[stir] = -1.0
        if np.any(moving):
            v = push[moving] + self.temperature * self._random_units(int(moving.sum()))
            ahead = pos[moving] + v * step_len[moving, None]
            # The thermal kick must not carry it through the wall either.
            keep = self.env.shape.contains(ahead)
            velocity[moving] = np.where(keep[:, None], v, push[moving])

        # Wanderers: localised but outside, or cut off from the leader and not settled.
        wander = (localised & ~inside) | (~localised & ~sensing)
        if np.any(wander):
            ws = slots[wander]
            turn = self.rng.random(len(ws)) < self.turn_prob
            if np.any(turn):
                self.heading[ws[turn]] = self._random_units(int(turn.sum()))
            velocity[wander] = self.heading[ws]
            sensor[wander & sensing] = -1.0

        norm = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = np.where(norm > 1.0, velocity / np.maximum(norm, 1e-12), velocity)
        return make_actions(agents, velocity, sensor)
