"""The floor: every AR sends random commands.

Velocities are drawn uniformly from the velocity part of the action space,
``[-1, 1]^3`` (the env norm-clips them to ``S_i``). The sensor channel switches
the sensor on with probability ``sensor_on_prob``, off with probability
``sensor_off_prob`` and keeps it otherwise; the leader's message asks to flock
with probability ``flock_prob``. The defaults, 1/4, 1/4 and 1/4, are what
uniform samples of the whole ``Box(-1, 1, (5,))`` action space give through the
env's thresholds (> 0.5 on, < -0.5 off), so this is the usual random-action
floor of a learning benchmark.

What that means for coverage: at any time about half the ARs have their sensor
on (the on/off chain is symmetric) and cover the ball around wherever the
random walk left them; those hold station (a deployed AR only moves when the
leader flocks), the others wander. So the coverage it reports is the coverage
of a randomly diffusing swarm, never a formation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..policies.base import Policy, make_actions, stack_observations
from ._common import check_number

__all__ = ["RandomPolicy"]


class RandomPolicy(Policy):
    """Uniform random velocity commands with random sensor switching.

    Parameters
    ----------
    sensor_on_prob : float
        Per-step probability that an AR commands "sensor on"; in [0, 1].
    sensor_off_prob : float
        Per-step probability of "sensor off"; in [0, 1], and ``sensor_on_prob +
        sensor_off_prob <= 1``.
    flock_prob : float
        Per-step probability that the leader broadcasts "flock"; in [0, 1].

    Notes
    -----
    Reproducible: ``reset(env, seed)`` seeds the only generator it draws from.
    """

    name = "random"

    def __init__(self, sensor_on_prob: float = 0.25, sensor_off_prob: float = 0.25,
                 flock_prob: float = 0.25):
        self.sensor_on_prob = check_number("sensor_on_prob", sensor_on_prob, 0.0, 1.0)
        self.sensor_off_prob = check_number("sensor_off_prob", sensor_off_prob, 0.0, 1.0)
        if self.sensor_on_prob + self.sensor_off_prob > 1.0:
            raise ValueError(
                f"sensor_on_prob + sensor_off_prob = {self.sensor_on_prob + self.sensor_off_prob:g} "
                "is invalid: allowed <= 1"
            )
        self.flock_prob = check_number("flock_prob", flock_prob, 0.0, 1.0)

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents, _ = stack_observations(observations)
        n = len(agents)
        velocity = self.rng.uniform(-1.0, 1.0, (n, 3))
        u = self.rng.random(n)
        sensor = np.where(u < self.sensor_on_prob, 1.0,
                          np.where(u < self.sensor_on_prob + self.sensor_off_prob, -1.0, 0.0))
        message = 1.0 if self.rng.random() < self.flock_prob else 0.0
        return make_actions(agents, velocity, sensor, message)
