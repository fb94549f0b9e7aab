"""A CleanRL-style PPO loop on ``swarm_env.vector_env``: one shared actor-critic over every AR row.

The vector env steps B swarms as arrays; ``ObsFlattener.flatten_batch`` turns its observations
into (B, n_slots, D) rows in the layout of ``FlattenObservation``, and the loop treats every
alive AR row as a sample (dead or empty slots are masked out of the loss). The reward of a row
is its swarm's team reward. A few iterations on a small swarm, to show the loop end to end:

    python examples/cleanrl_ppo_vector.py [--iterations 3] [--num-envs 4]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch import nn

import swarm_env
from swarm_env.wrappers import ObsFlattener

CONFIG = dict(scenario="curriculum", n_agents=8, max_steps=40, failures=[(1.0, 3)])


class Agent(nn.Module):
    """A Gaussian policy and a value head over one AR's flat observation."""

    def __init__(self, obs_dim: int, act_dim: int = 5):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh())
        self.mean = nn.Linear(64, act_dim)
        self.value = nn.Linear(64, 1)
        self.log_std = nn.Parameter(torch.full((act_dim,), -0.5))

    def dist_value(self, x: torch.Tensor) -> tuple[torch.distributions.Normal, torch.Tensor]:
        h = self.body(x)
        return torch.distributions.Normal(self.mean(h), self.log_std.exp()), self.value(h)[..., 0]


def main(argv: list[str] | None = None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=32, help="vector steps per iteration")
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    venv = swarm_env.vector_env(args.num_envs, autoreset_mode="next_step", **CONFIG)
    flat = ObsFlattener.from_env(venv)
    agent = Agent(flat.dim)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-4)
    obs, _ = venv.reset(seed=0)
    x, alive = flat.flatten_batch(obs)
    b, p, t = args.num_envs, venv.n_slots, args.steps
    gamma, lam, clip = 0.99, 0.95, 0.2
    returns_seen = []
    for _ in range(args.iterations):
        xs, acts, logps, vals, rews, masks, dones = [], [], [], [], [], [], []
        for _ in range(t):
            with torch.no_grad():
                dist, value = agent.dist_value(torch.as_tensor(x))
                a = dist.sample()
            obs, reward, term, trunc, infos = venv.step(a.clamp(-1, 1).numpy())
            xs.append(x), acts.append(a), logps.append(dist.log_prob(a).sum(-1)), vals.append(value)
            masks.append(torch.as_tensor(alive)), dones.append(torch.as_tensor(term | trunc))
            rews.append(torch.as_tensor(reward, dtype=torch.float32))
            returns_seen.append(float(np.mean(reward)))
            x, alive = flat.flatten_batch(obs)
        with torch.no_grad():
            _, last = agent.dist_value(torch.as_tensor(x))
        # GAE per AR row, the swarm's team reward and episode end broadcast over its slots.
        adv = torch.zeros(t, b, p)
        gae = torch.zeros(b, p)
        for k in reversed(range(t)):
            nxt = last if k == t - 1 else vals[k + 1]
            keep = (~dones[k]).float()[:, None]
            delta = rews[k][:, None] + gamma * nxt * keep - vals[k]
            gae = delta + gamma * lam * keep * gae
            adv[k] = gae
        ret = adv + torch.stack(vals)
        m = torch.stack(masks)  # (t, b, p): rows that held an alive AR
        X, A = torch.as_tensor(np.stack(xs))[m], torch.stack(acts)[m]
        LP, ADV, RET = torch.stack(logps)[m], adv[m], ret[m]
        ADV = (ADV - ADV.mean()) / (ADV.std() + 1e-8)
        for _ in range(4):
            dist, value = agent.dist_value(X)
            ratio = (dist.log_prob(A).sum(-1) - LP).exp()
            loss = (-torch.min(ratio * ADV, ratio.clamp(1 - clip, 1 + clip) * ADV).mean()
                    + 0.5 * ((value - RET) ** 2).mean())
            opt.zero_grad()
            loss.backward()
            opt.step()
    venv.close()
    out = {"samples_per_iteration": float(m.sum()), "mean_team_reward": float(np.mean(returns_seen)),
           "last_loss": loss.item()}
    print(f"{args.iterations} iterations of {b} swarms x {t} steps: {out}")
    return out


if __name__ == "__main__":
    main()
