"""Learning at paper scale: the deep-sets extractor, behaviour cloning through the env, train.py's
new options (--extractor, --teacher, --checkpoint-every, --resume)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import swarm_env

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from swarm_env.baselines.deepsets import CloseARSetExtractor, extractor_kwargs  # noqa: E402
from swarm_env.baselines.imitation import clone, collect, teacher_factory  # noqa: E402

from swarm_env.wrappers.flatten import POLICY_KEYS, ObsFlattener  # noqa: E402

SMALL = dict(coverage_samples=500, n_agents=8)


@pytest.fixture(scope="module")
def flat():
    env = swarm_env.parallel_env(scenario="curriculum", **SMALL)
    obs, _ = env.reset(seed=0)
    f = ObsFlattener.from_env(env, keys=POLICY_KEYS)
    x = np.stack([f.flatten(obs[a]) for a in env.agents])
    return f, torch.as_tensor(x)


def _permute_close_rows(f, x, perm):
    y = x.clone()
    for key, a, b, shape in f.layout:
        if key.startswith("close_"):
            block = x[:, a:b].reshape(len(x), *shape)
            y[:, a:b] = block[:, perm].reshape(len(x), -1)
    return y


def test_deepsets_features_do_not_depend_on_the_closear_order(flat):
    f, x = flat
    torch.manual_seed(0)
    ex = CloseARSetExtractor(f.space, **extractor_kwargs(f.layout))
    assert ex(x).shape == (len(x), 128)
    perm = torch.randperm(ex.k)
    torch.testing.assert_close(ex(_permute_close_rows(f, x, perm)), ex(x), atol=1e-5, rtol=1e-5)
    # A padding row (mask 0) changes nothing, whatever it holds.
    mask_block = next((a, b) for k, a, b, _ in f.layout if k == "close_mask")
    padded = x.clone()
    rows = (padded[:, mask_block[0]:mask_block[1]] == 0).nonzero()
    assert len(rows), "the curriculum start should leave padding rows"
    rel = next((a, b) for k, a, b, _ in f.layout if k == "close_rel")
    r, c = rows[0]
    padded[r, rel[0] + 3 * c:rel[0] + 3 * c + 3] = 5.0
    torch.testing.assert_close(ex(padded), ex(x))


def test_deepsets_rejects_a_layout_without_closear_rows(flat):
    f, _ = flat
    layout = [(k, a, b, s) for k, a, b, s in f.layout if k != "close_mask"]
    with pytest.raises(ValueError, match=r"layout has no 'close_mask' block"):
        CloseARSetExtractor(f.space, **extractor_kwargs(layout))


def test_cloning_fits_the_teachers_actions(flat):
    from stable_baselines3 import PPO
    from swarm_env.baselines.vec_env import SwarmVecEnv

    f, _ = flat
    venv = SwarmVecEnv.from_config(1, scenario="curriculum", **SMALL)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, device="cpu", seed=0,
                policy_kwargs=dict(net_arch=[32, 32]))
    demos = collect(teacher_factory("concurrent"), f, "curriculum", 2, 30, seed=0, **SMALL)
    assert demos.obs.shape == (len(demos.actions), f.dim) and demos.actions.shape[1] == 5
    assert np.abs(demos.actions).max() <= 1.0 and len(demos.obs) == 2 * 30 * 8
    losses = clone(model, demos, epochs=30, batch_size=64, seed=0)
    assert losses[-1] < 0.7 * losses[0]


def test_teacher_names_are_checked():
    with pytest.raises(ValueError, match=r"teacher='nobody' is invalid: unknown policy .*module:Class"):
        teacher_factory("nobody")
    with pytest.raises(ValueError, match=r"teacher='no_such_mod:X' is invalid: .*could not be loaded"):
        teacher_factory("no_such_mod:X")


def test_train_with_deepsets_teacher_checkpoints_and_resume(tmp_path):
    from swarm_env import train

    out = tmp_path / "run"
    argv = ["--scenario", "curriculum", "--timesteps", "1024", "--n-steps", "64", "--batch-size", "256",
            "--n-epochs", "1", "--net-arch", "32,32", "--extractor", "deepsets", "--teacher",
            "concurrent", "--bc-steps", "20", "--bc-epochs", "2", "--checkpoint-every", "512",
            "--out", str(out)]
    assert train.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["extractor"] == "deepsets"
    assert summary["behaviour_cloning"]["samples"] == 20 * 8
    assert sorted(p.name for p in (out / "checkpoints").iterdir())
    from swarm_env.baselines.ppo import PPOPolicy

    pol = PPOPolicy(out / "model.zip")
    assert type(pol.model.policy.features_extractor).__name__ == "CloseARSetExtractor"
    env = swarm_env.parallel_env(scenario="curriculum")
    obs, _ = env.reset(seed=3)
    pol.reset(env, seed=3)
    acts = pol.act(obs)
    assert set(acts) == set(env.agents)
    again = tmp_path / "again"
    assert train.main(["--scenario", "curriculum", "--timesteps", "512", "--n-steps", "64",
                       "--resume", str(out / "model.zip"), "--out", str(again)]) == 0
    assert json.loads((again / "summary.json").read_text())["timesteps"] > 1024


@pytest.mark.parametrize("argv, message", [
    (["--extractor", "cnn"], "--extractor='cnn' is invalid: allowed 'mlp' or 'deepsets'"),
    (["--extractor", "deepsets", "--keys", "all"], "--extractor='deepsets' is invalid"),
    (["--resume", "/no/such/model.zip"], "--resume='/no/such/model.zip' is invalid"),
    (["--bc-steps", "0"], "--bc-steps=0 is invalid: allowed an integer >= 1"),
])
def test_train_new_options_are_validated(argv, message, tmp_path, capsys):
    from swarm_env import train

    assert train.main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_safety_layer_keeps_every_step_connected_under_random_moves():
    from swarm_env.baselines.random_policy import RandomPolicy
    from swarm_env.baselines.safety import SafetyLayer
    from swarm_env.policies import run_episode

    def run(pol):
        env = swarm_env.parallel_env(scenario="small-sphere", max_steps=300, terminate_on_cover=False)
        return [i["connected"] for i in run_episode(env, pol, seed=3)]

    assert not all(run(RandomPolicy()))  # random moves break the network here ...
    assert all(run(SafetyLayer(RandomPolicy())))  # ... and not through the layer


def test_keep_parent_links_projects_onto_the_parents_ball():
    from swarm_env.baselines.safety import keep_parent_links

    rng = np.random.default_rng(0)
    m = 200
    acts = rng.uniform(-1, 1, (m, 5))
    rel = np.zeros((m, 2, 3))
    rel[:, 0] = rng.uniform(-45, 45, (m, 3))
    ids = np.zeros((m, 2), int)
    ids[:20, 0] = -1
    speed = np.full(m, 5.0)
    out = keep_parent_links(acts, rel, ids, speed, r_sc=50.0, dt=1.0, noise=1.0, s_max=5.0)
    reach = 50.0 - (5 * np.sqrt(2) + 1) - 5.0
    step = out[:, :3].astype(np.float64) * 5.0
    d = rel[:, 0]
    inside = np.linalg.norm(d, axis=1) <= reach
    ok = np.linalg.norm(step - d, axis=1) <= reach + 1e-4
    assert ok[20:][inside[20:]].all()
    # Outside the ball, the AR closes in on its parent; without a parent it holds.
    far = np.flatnonzero(~inside)
    far = far[far >= 20]
    assert (np.linalg.norm(step[far] - d[far], axis=1) < np.linalg.norm(d[far], axis=1)).all()
    assert not out[:20, :3].any()
    np.testing.assert_array_equal(out[:, 3:], acts[:, 3:].astype(np.float32))
    assert (np.linalg.norm(out[:, :3], axis=1) <= 1 + 1e-6).all()


def test_vec_env_with_safety_keeps_random_moves_connected():
    from swarm_env.baselines.vec_env import SwarmVecEnv

    venv = SwarmVecEnv.from_config(2, scenario="small-sphere", max_steps=300, terminate_on_cover=False,
                                   safety=True)
    venv.seed(3)
    venv.reset()
    rng = np.random.default_rng(3)
    connected = []
    for _ in range(300):
        _, _, _, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 5)).astype(np.float32))
        connected += [infos[c * venv.n_slots]["team"]["connected"] for c in range(2)]
    assert all(connected)
