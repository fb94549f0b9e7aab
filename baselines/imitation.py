"""Behaviour cloning of a controller through the env, before PPO fine-tuning (``train.py --teacher``).

A teacher -- any :class:`~swarm_env.policies.base.Policy`: ``paper``,
``concurrent``, or a user's ``module:Class`` -- drives swarms of the batched
core (:func:`swarm_env.vector_env`, one teacher per swarm via
:class:`~swarm_env.policies.base.VectorPolicy`). Every alive AR's flat observation (the
student's input, :class:`~swarm_env.wrappers.flatten.ObsFlattener`) is stored
with the action the teacher gave it; the student's Gaussian mean is then
fitted to those actions by mean squared error, with SB3's own optimiser. The
student acts from each AR's own observation only, so what it can learn is
the part of the teacher's behaviour that an AR's observation determines (a
planner's assignments, known only to the teacher, are not).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Demonstrations", "collect", "clone", "teacher_factory"]


def teacher_factory(name: str) -> Callable[[], Any]:
    """A factory of the teacher policy ``name`` (a registered name or ``module:Class``).

    Raises ``ValueError`` naming ``teacher`` for a name that is not registered
    or a class that cannot be imported.
    """
    from swarm_env.registry import policy_class

    try:
        return policy_class(name)
    except ValueError as exc:
        raise ValueError(f"teacher={name!r} is invalid: {exc}") from None


@dataclass
class Demonstrations:
    """Flat observations ``obs`` (m, D) float32 and teacher actions ``actions`` (m, 5) float32."""

    obs: np.ndarray
    actions: np.ndarray
    env_steps: int
    episodes: int


def collect(factory: Callable[[], Any], flattener: Any, scenario: Any, num_envs: int,
            env_steps: int, seed: int, **config: Any) -> Demonstrations:
    """Run the teacher on ``num_envs`` swarms for ``env_steps`` vector steps; record every alive AR.

    Parameters
    ----------
    factory : callable
        Builds one teacher per swarm.
    flattener : ObsFlattener
        The student's observation layout.
    scenario : str or Scenario, or a list of them
        With a list, swarm k runs scenario ``k mod len(scenario)``.
    num_envs, env_steps, seed : int
        Swarm k starts from seed ``seed + k``; episodes that end restart
        (autoreset), their teachers reset with them.
    """
    import swarm_env

    from ..policies import VectorPolicy

    mix = scenario if isinstance(scenario, (list, tuple)) else [scenario]
    venv = swarm_env.SwarmVectorEnv.from_envs(
        [swarm_env.parallel_env(scenario=mix[k % len(mix)], **config).unwrapped
         for k in range(num_envs)], autoreset_mode="next_step")
    teacher = VectorPolicy(factory)
    obs, infos = venv.reset(seed=seed)
    teacher.reset(venv, seed=seed)
    xs, ys = [], []
    ended = np.zeros(num_envs, bool)
    episodes = 0
    rows = num_envs * venv.n_slots
    for _ in range(env_steps):
        actions = teacher.act(obs, infos)
        # Rows of swarms about to be reset (their actions are ignored) are not demonstrations.
        keep = (np.asarray(obs.alive) & ~ended[:, None]).reshape(rows)
        stacked = {k: obs[k].reshape((rows,) + obs[k].shape[2:]) for k in flattener.keys}
        xs.append(flattener.flatten_stacked(stacked)[keep])
        ys.append(np.clip(actions.reshape(rows, -1)[keep], -1.0, 1.0))
        obs, _, term, trunc, infos = venv.step(actions)
        ended = term | trunc
        episodes += int(ended.sum())
    venv.close()
    return Demonstrations(np.concatenate(xs), np.concatenate(ys).astype(np.float32), env_steps,
                          episodes)


def clone(model: Any, demos: Demonstrations, epochs: int, batch_size: int = 1024,
          seed: int = 0) -> list[float]:
    """Fit the SB3 model's action mean to the demonstrations; returns the loss of each epoch."""
    import torch

    policy = model.policy
    policy.set_training_mode(True)
    x = torch.as_tensor(demos.obs)
    y = torch.as_tensor(demos.actions)
    gen = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for start in range(0, len(x), batch_size):
            idx = order[start:start + batch_size]
            mean = policy.get_distribution(x[idx]).distribution.mean
            loss = torch.nn.functional.mse_loss(mean, y[idx])
            policy.optimizer.zero_grad()
            loss.backward()
            policy.optimizer.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / max(len(x), 1))
    policy.set_training_mode(False)
    return losses
