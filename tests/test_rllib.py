"""train.py --backend rllib (RLlib PPO, new API stack) and evaluate.py --policy rllib on its checkpoint.

`make setup` installs RLlib's dependencies (the ``rllib`` extra), so in CI
(``CI`` set) a missing RLlib fails these tests instead of skipping them.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from swarm_env.baselines import train

from swarm_env import evaluate

if not os.environ.get("CI"):
    pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[rllib]')")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("rllib")
    # (An AR fails at t = 1 s: RLlib trains through the paper's Section 5 event.)
    rc = train.main(["--backend", "rllib", "--scenario", "curriculum", "--timesteps", "2000", "--seed", "0",
                     "--config", "failures=[(1.0, 3)]", "--out", str(out)])
    assert rc == 0
    return out


def test_train_rllib_writes_a_checkpoint_curve_and_summary(trained):
    summary = json.loads((trained / "summary.json").read_text())
    # 2000 agent-steps asked; one batch is n_steps (256) x 8 ARs, so one iteration.
    assert summary["backend"] == "rllib" and summary["timesteps"] >= 2000
    assert summary["episodes"] >= 1 and 0.0 <= summary["final_coverage_mean"] <= 1.0
    rows = (trained / "progress.csv").read_text().splitlines()
    assert rows[0].startswith("episode,timesteps,env_steps") and len(rows) >= 2
    assert (trained / "curve.png").stat().st_size > 0
    assert (trained / "checkpoint" / "swarm_obs_settings.json").is_file()


def test_rllib_policy_scores_the_checkpoint(capsys, trained):
    jpath = trained / "eval.json"
    rc = evaluate.main(["--no-progress", "--policy", "rllib", "--model", str(trained / "checkpoint"),
                        "--scenario", "curriculum", "--config", "max_steps=30", "--json", str(jpath)])
    assert rc == 0, capsys.readouterr().err
    (rec,) = json.loads(jpath.read_text())["results"]
    assert rec["policy"] == "rllib" and rec["steps"] == 30


def test_rllib_policy_acts_like_the_trained_module(trained):
    from ray.rllib.core.columns import Columns
    from swarm_env.baselines.rllib import RLlibPolicy, SwarmRLlibEnv

    import swarm_env
    from swarm_env.wrappers.flatten import POLICY_KEYS

    policy = RLlibPolicy(trained)  # OUT itself finds OUT/checkpoint
    assert policy.keys == tuple(POLICY_KEYS)
    env = swarm_env.parallel_env(scenario="curriculum")
    obs, _ = env.reset(seed=3)
    policy.reset(env, seed=3)
    actions = policy.act(obs)
    # The same flat observation RLlib's env runners saw, through the module's own forward pass.
    rl_env = SwarmRLlibEnv({"scenario": "curriculum", "keys": list(POLICY_KEYS)})
    flat, _ = rl_env.reset(seed=3)
    import torch

    x = torch.as_tensor(np.stack([flat[a] for a in env.agents]))
    logits = policy.module.forward_inference({Columns.OBS: x})[Columns.ACTION_DIST_INPUTS].detach().numpy()
    mean = np.clip(logits[:, :5], -1, 1)
    np.testing.assert_allclose(np.stack([actions[a] for a in env.agents]), mean, rtol=1e-5, atol=1e-6)


def test_rllib_policy_rejects_a_folder_without_a_checkpoint(capsys, tmp_path):
    rc = evaluate.main(["--no-progress", "--policy", "rllib", "--model", str(tmp_path),
                        "--scenario", "curriculum"])
    err = capsys.readouterr().err
    assert rc == 2 and "no RLlib checkpoint" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, message", [
    (["--backend", "tf"], "--backend='tf' is invalid"),
    (["--num-env-runners", "1"], "--num-env-runners needs --backend rllib"),
    (["--backend", "rllib", "--n-copies", "2"], "use --num-env-runners"),
])
def test_train_backend_errors_are_one_line(capsys, tmp_path, argv, message):
    rc = train.main([*argv, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1, err

