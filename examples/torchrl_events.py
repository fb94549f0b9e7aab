"""TorchRL through the paper's world events: a failure, a destroy, reserve ARs added, a shape change.

TorchRL is not a dependency of swarm-env; install it in a venv of its own (see
``examples/torchrl_mappo_state.py`` for the pinned versions), then run

    venv-marl/bin/python examples/torchrl_events.py

The env is wrapped unmodified: ``PettingZooWrapper(FlattenObservation(env),
return_state=True)`` with ``fixed_agents=True``, so every slot (the 6 ARs and
the 4 reserve slots) is a TorchRL agent all episode. The timeline is the
config's timed failure (slot 3 at t = 1 s) and the scenario's events (slot 4
destroyed at 2 s, two reserve ARs added at 3 s, a new shape at 3.5 s), all
applied inside ``env.step``, so TorchRL never has to call anything between
steps. The script checks the specs (``check_env_specs``), rolls out 40 random
steps and checks, step by step, the ``n_events`` info, the ``active`` flags and
the zero observations of the inactive slots.
"""

from __future__ import annotations

import time

import torch

import swarm_env
from swarm_env import Event, Scenario, Sphere
from swarm_env.wrappers import FlattenObservation

# dt is 1 s: the events of t = 1, 2, 3 and 3.5 s land in steps 1, 2, 3 and 4.
SCENARIO = Scenario(
    "events",
    # terminate_on_cover=False: one 40-step episode, not a few covered ones.
    {"shape": Sphere(150.0), "terminate_on_cover": False},
    events=(Event("destroy", when=2.0, agents=(4,)),
            Event("add", when=3.0, count=2),
            Event("shape", when=3.5, shape=Sphere(30.0))))
CONFIG = dict(scenario=SCENARIO, n_agents=6, n_reserve=4, max_steps=40, coverage_samples=500,
              failures=[(1.0, 3)], fixed_agents=True)
# Slots holding an AR after each step: slot 3 fails, slot 4 is destroyed, slots 6 and 7 join.
ACTIVE = {1: [0, 1, 2, 4, 5], 2: [0, 1, 2, 5], 3: [0, 1, 2, 5, 6, 7], 4: [0, 1, 2, 5, 6, 7]}


def make_env(seed: int = 0):
    from torchrl.envs import PettingZooWrapper

    return PettingZooWrapper(FlattenObservation(swarm_env.parallel_env(**CONFIG)),
                             return_state=True, seed=seed)


def main() -> None:
    from torchrl.envs.utils import check_env_specs

    torch.set_num_threads(1)
    env = make_env()
    t0 = time.perf_counter()
    check_env_specs(env)
    td = env.rollout(40, break_when_any_done=False)
    elapsed = time.perf_counter() - t0
    nxt = td["next"]
    info = nxt["u", "info"]
    n_slots = CONFIG["n_agents"] + CONFIG["n_reserve"]
    assert info["active"].shape == (40, n_slots)
    assert env.observation_spec["state"].is_in(nxt["state"])
    # One episode of 40 steps: truncated at the last one only.
    done = nxt["done"].squeeze(-1)
    assert not done[:-1].any() and done[-1], done.int().tolist()
    n_events = info["n_events"][:, 0].int().tolist()  # the same team value for every agent
    assert n_events[:4] == [1, 1, 1, 1] and not any(n_events[4:]), n_events
    for step, slots in ACTIVE.items():
        active = info["active"][step - 1]
        assert active.nonzero().flatten().tolist() == slots, (step, active.tolist())
        # Inactive slots see zeros; the active ones do not.
        obs = nxt["u", "observation"][step - 1]
        zero = obs.abs().sum(-1) == 0
        assert torch.equal(zero, active == 0), (step, zero.tolist())
    assert info["n_alive"][-1, 0] == len(ACTIVE[4])
    print(f"check_env_specs and a 40-step rollout in {elapsed:.2f} s; events per step "
          f"{n_events[:5]}...; active slots after each event: {list(ACTIVE.values())}")


if __name__ == "__main__":
    main()
