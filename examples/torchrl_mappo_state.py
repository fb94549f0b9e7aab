"""MAPPO on the swarm, its critic fed the centralised ``env.state()`` (TorchRL + BenchMARL).

Neither library is a dependency of swarm-env; install them in a venv of their own:

    python -m venv venv-marl
    venv-marl/bin/pip install torch==2.13.0   # a CPU wheel here; an unpinned torch pulls a CUDA build
    venv-marl/bin/pip install -e . "torchrl==0.11.1" "tensordict==0.11.0" hydra-core tqdm
    venv-marl/bin/pip install --no-deps benchmarl==1.5.2

BenchMARL 1.5.2 needs torchrl < 0.12. ``--no-deps`` because its torchvision
and av requirements, unused here, made pip replace the CPU torch with a CUDA
build. The TorchRL part alone (``--torchrl-only``) also runs with torchrl 0.15.

Run from the repository root:

    venv-marl/bin/python examples/torchrl_mappo_state.py [--torchrl-only]

It checks the TorchRL env (``check_env_specs``, a 40-step random rollout) and
runs two short MAPPO iterations, on 8 ARs and 2 reserve slots with one AR
destroyed after 1 s (``failures``): every episode goes through the failure.
``examples/torchrl_events.py`` goes through every kind of world event.

What the env is built with for these libraries:

* ``fixed_agents=True``: TorchRL's ``PettingZooWrapper`` reads the infos of
  every possible agent, so every slot, reserves included, stays an agent all
  episode (``infos[agent]["active"]`` says which hold an AR; inactive ones get
  zero observations and their actions are ignored). ARs destroyed by the
  timeline and reserves added later then need nothing special.
* The infos hold numbers only (``n_events`` counts a step's timeline events,
  whose records are ``env.events``), so ``PettingZooWrapper`` can make a
  tensor of every entry.
* BenchMARL's MAPPO does not read an activity mask: inactive ARs' zero
  observations stay in the actor's batch.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from typing import Any

import torch

import swarm_env
from swarm_env.wrappers import FlattenObservation

try:
    from benchmarl.environments.common import TaskClass
    from torchrl.data import Composite
except ImportError:  # TorchRL without BenchMARL: --torchrl-only still runs
    TaskClass, Composite = object, Any

# Small and quick: 8 ARs and 2 reserve slots, one AR destroyed after 1 s.
CONFIG: dict[str, Any] = dict(scenario="small-sphere", n_agents=8, n_reserve=2, max_steps=30,
                              coverage_samples=500, failures=[(1.0, 3)], fixed_agents=True)


def make_env(config: dict[str, Any], seed: int | None = None, device: str = "cpu"):
    """The swarm as a TorchRL env: flat observations per AR, ``"state"`` beside them."""
    from torchrl.envs import PettingZooWrapper

    return PettingZooWrapper(FlattenObservation(swarm_env.parallel_env(**config)),
                             return_state=True, seed=seed, device=device)


def check_torchrl(config: dict[str, Any]) -> None:
    """Spec check and one random rollout through the failure: the state is a fixed-length vector
    inside its spec, and the ``active`` info shows the destroyed AR and the unused reserve slots."""
    from torchrl.envs.utils import check_env_specs

    env = make_env(config, seed=0)
    check_env_specs(env)
    td = env.rollout(40, break_when_any_done=False)
    state = td["next", "state"]
    assert env.observation_spec["state"].is_in(state)
    # With fixed_agents every slot is an agent; "active" (an info) says which hold an AR.
    active = td["next", "u", "info", "active"]
    assert active.shape == (40, config["n_agents"] + config["n_reserve"]) and not active.all()
    print(f"state: {tuple(state.shape)} {state.dtype}; timeline events in the rollout: "
          f"{int(td['next', 'u', 'info', 'n_events'][:, 0].sum())}; active slots at the last step: "
          f"{active[-1].int().tolist()}")


class SwarmTask(TaskClass):
    """BenchMARL's view of the swarm: one group ``u``, continuous actions, a state."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        cfg = copy.deepcopy(self.config)
        return lambda: make_env(cfg, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return self.config["max_steps"]

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    def state_spec(self, env) -> Composite:
        # What makes MAPPO's critic centralised: it reads this key.
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_mask_spec(self, env) -> None:
        return None

    def observation_spec(self, env) -> Composite:
        spec = env.observation_spec.clone()
        del spec["state"]
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != "observation":
                    del spec[group][key]
        return spec

    def info_spec(self, env) -> None:
        return None

    def action_spec(self, env) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "swarm_env"


def run_mappo(config: dict[str, Any]) -> None:
    """Two BenchMARL MAPPO iterations whose centralised critic reads ``"state"``."""
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    exp_cfg = ExperimentConfig.get_from_yaml()
    # Two short iterations (an episode of each env per iteration: the failure in each), no
    # evaluation, rendering or loggers.
    exp_cfg.max_n_iters = 2
    exp_cfg.on_policy_collected_frames_per_batch = 60
    exp_cfg.on_policy_n_envs_per_worker = 2
    exp_cfg.on_policy_n_minibatch_iters = 1
    exp_cfg.on_policy_minibatch_size = 30
    exp_cfg.evaluation = exp_cfg.render = exp_cfg.create_json = False
    exp_cfg.loggers = []
    # BenchMARL writes its run folder into the working directory unless told otherwise.
    exp_cfg.save_folder = tempfile.mkdtemp(prefix="swarm_mappo_")
    experiment = Experiment(task=SwarmTask(name="SWARM", config=config),
                            algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=exp_cfg)
    experiment.run()
    critic = experiment.losses["u"].critic_network
    print(f"MAPPO: {experiment.n_iters_performed} iterations, {experiment.total_frames} frames, "
          f"mean return {experiment.mean_return:.3f}; critic reads {critic.in_keys}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--torchrl-only", action="store_true", help="skip the BenchMARL iterations")
    args = parser.parse_args()
    torch.set_num_threads(1)  # small networks: threads cost more than they give
    check_torchrl(CONFIG)
    if not args.torchrl_only:
        run_mappo(CONFIG)


if __name__ == "__main__":
    main()
