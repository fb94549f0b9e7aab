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
    from swarm_env.baselines import train

    out = tmp_path / "run"
    argv = ["--scenario", "curriculum", "--timesteps", "1024", "--n-steps", "64", "--batch-size", "256",
            "--config", "reward_disconnect=5;noise=0.1", "--max-steps", "40",
            "--n-epochs", "1", "--net-arch", "32,32", "--extractor", "deepsets", "--teacher",
            "concurrent", "--bc-steps", "20", "--bc-epochs", "2", "--checkpoint-every", "512",
            "--out", str(out)]
    assert train.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["extractor"] == "deepsets"
    import csv

    with open(out / "progress.csv", newline="") as fh:
        assert {int(r["length"]) for r in csv.DictReader(fh)} == {40}  # --max-steps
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


def test_train_on_a_mix_of_scenarios_then_resume_with_other_copies(tmp_path):
    from swarm_env.baselines import train

    out = tmp_path / "mix"
    common = ["--timesteps", "800", "--n-steps", "4", "--batch-size", "200", "--n-epochs", "1",
              "--net-arch", "16", "--max-steps", "10"]
    assert train.main(["--scenario", "paper-sphere, paper-box", "--n-copies", "3", *common,
                       "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["copies"] == ["paper-sphere", "paper-box", "paper-sphere"]
    again = tmp_path / "again"  # a model trained on 3 copies goes on with 4
    assert train.main(["--scenario", "paper-sphere,paper-box,paper-two-boxes", "--n-copies", "4",
                       *common, "--resume", str(out / "model.zip"), "--out", str(again)]) == 0
    summary = json.loads((again / "summary.json").read_text())
    assert summary["copies"] == ["paper-sphere", "paper-box", "paper-two-boxes", "paper-sphere"]
    assert summary["timesteps"] > 800


@pytest.mark.parametrize("argv, message", [
    (["--extractor", "cnn"], "--extractor='cnn' is invalid: allowed 'mlp' or 'deepsets'"),
    (["--extractor", "deepsets", "--keys", "all"], "--extractor='deepsets' is invalid"),
    (["--resume", "/no/such/model.zip"], "--resume='/no/such/model.zip' is invalid"),
    (["--bc-steps", "0"], "--bc-steps=0 is invalid: allowed an integer >= 1"),
    (["--config", "reward_disconnect=-1"], "--config: reward_disconnect=-1 is invalid"),
    (["--config", "bogus=1"], "--config: unknown config key(s) ['bogus']"),
    (["--config", "novalue"], "--config 'novalue' is invalid: allowed KEY=VALUE"),
    (["--max-steps", "-1"], "--max-steps=-1 is invalid: allowed an integer >= 0"),
    (["--scenario", "paper-sphere,nope", "--n-copies", "2"],
     "or module:Class, comma-separated ('nope' is not)"),
    (["--scenario", "paper-sphere,paper-sphere-rsc70", "--n-copies", "2"],
     "must share n_slots and r_sc"),
    (["--scenario", "paper-sphere,paper-box"], "--n-copies must be at least that (got 1)"),
    (["--scenario", "paper-sphere,paper-box", "--backend", "rllib"],
     "needs --backend sb3"),
])
def test_train_new_options_are_validated(argv, message, tmp_path, capsys):
    from swarm_env.baselines import train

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


def test_keep_links_holds_each_step_within_reach_of_every_anchor():
    from swarm_env.baselines.safety import keep_links

    rng = np.random.default_rng(0)
    m, e, reach = 300, 4, 40.0
    acts = rng.uniform(-1, 1, (m, 5))
    anchors = rng.uniform(-30, 30, (m, e, 3))
    valid = rng.random((m, e)) < 0.6
    valid[:20, 0] = False  # no parent: holds
    speed = np.full(m, 5.0)
    out = keep_links(acts, anchors, valid, np.ones(m, bool), speed, dt=1.0, reach=reach)
    step = out[:, :3].astype(np.float64) * 5.0
    dist_after = np.linalg.norm(step[:, None, :] - anchors, axis=2)
    dist_now = np.linalg.norm(anchors, axis=2)
    ok_now = (~valid | (dist_now <= reach)).all(axis=1)
    # Every anchor within reach before stays within reach after (or the AR holds).
    assert (~valid[ok_now] | (dist_after[ok_now] <= reach + 1e-4)).all()
    assert not out[:20, :3].any()
    # An anchor other than the parent already too far: the AR holds still.
    far_other = (valid[:, 1:] & (dist_now[:, 1:] > reach)).any(axis=1)
    assert not out[far_other, :3].any()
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


def test_the_shipped_paper_scale_model_loads_and_acts():
    from pathlib import Path

    from swarm_env.models import model_path
    from swarm_env.registry import make_policy

    model = model_path("paper-sphere-bc")
    assert model.is_file() and Path(swarm_env.__file__).parent in model.parents
    env = swarm_env.parallel_env(scenario="paper-sphere", max_steps=3)
    obs, _ = env.reset(seed=1000)
    for name in ("ppo", "ppo-safe"):
        pol = make_policy(name, model=str(model))
        pol.reset(env, seed=1000)
        acts = pol.act(obs)
        assert set(acts) == set(env.agents)
        assert all(a.shape == (5,) and np.isfinite(a).all() for a in acts.values())
    assert type(pol.inner.model.policy.features_extractor).__name__ == "CloseARSetExtractor"


def test_the_shipped_residual_model_loads_and_acts():
    from swarm_env.models import model_path
    from swarm_env.registry import make_policy

    env = swarm_env.parallel_env(scenario="paper-box", max_steps=3)
    obs, _ = env.reset(seed=1000)
    # By name (a shipped model) as by path.
    for model in ("paper-residual-lloyd", str(model_path("paper-residual-lloyd"))):
        pol = make_policy("ppo-residual", model=model)
        assert pol.base_name == "lloyd"
        pol.reset(env, seed=1000)
        acts = pol.act(obs)
        assert list(acts) == env.agents
        assert all(a.shape == (5,) and np.isfinite(a).all() and np.abs(a).max() <= 1 for a in acts.values())
    for _ in range(2):
        obs, *_ = env.step(acts)
        acts = pol.act(obs)
        assert list(acts) == env.agents
    # The 8-AR curriculum model (a plain ppo model) loads too.
    small = make_policy("ppo", model="curriculum-ppo")
    small.reset(env, seed=1)
    assert set(small.act(obs)) == set(env.agents)


def test_every_shipped_model_has_a_model_card_and_is_package_data():
    from pathlib import Path

    from swarm_env.models import MODELS_DIR, model_names, model_path

    tomllib = pytest.importorskip("tomllib")

    assert model_names() == ["curriculum-ppo", "paper-residual-lloyd", "paper-sphere-bc"]
    for name in model_names():
        card = (MODELS_DIR / name / "README.md").read_text()
        for section in ("## What", "## How it was trained", "## Held-out results", "episode cap"):
            assert section in card, (name, section)
        assert (MODELS_DIR / name / "results.json").is_file()
    data = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert "*/model.zip" in data["tool"]["setuptools"]["package-data"]["swarm_env.models"]
    with pytest.raises(ValueError, match="is not a shipped model"):
        model_path("nope")


def test_residual_combine_clips():
    from swarm_env.baselines.residual import combine

    out = combine(np.array([[0.9, -0.9, 0.0, 1.0, 0.0]]), np.array([[0.5, -0.5, 0.2, 0.5, -2.0]]))
    np.testing.assert_allclose(out, [[1.0, -1.0, 0.2, 1.0, -1.0]])
    assert out.dtype == np.float32


def test_residual_vec_env_with_zero_corrections_follows_the_base_controller():
    # Zero policy actions: each swarm moves exactly as the base controller drives it.
    from swarm_env.baselines.vec_env import SwarmVecEnv
    from swarm_env.policies import VectorPolicy

    from swarm_env.registry import policy_class

    cfg = dict(scenario="small-sphere", max_steps=30)
    venv = SwarmVecEnv.from_config(2, base=policy_class("lloyd"), **cfg)
    venv.seed(7)
    venv.reset()
    ref = swarm_env.vector_env(2, autoreset_mode="same_step", **cfg)
    # (SB3 seeds sub-env i with 7 + i: copy c's swarm gets 7 + c * n_slots.)
    obs, infos = ref.reset(seed=[7, 7 + venv.n_slots])
    pol = VectorPolicy(policy_class("lloyd"))
    pol.reset(ref, seed=7)
    zero = np.zeros((venv.num_envs, 5), np.float32)
    for _ in range(12):
        venv.step(zero)
        obs, _, _, _, infos = ref.step(pol.act(obs, infos))
        for k in range(ref.num_envs):
            np.testing.assert_array_equal(venv.vector.view(k).pos, ref.view(k).pos)
    assert any(np.abs(ref.view(k).path_length).sum() > 0 for k in range(ref.num_envs))


def test_residual_policy_trains_records_its_base_and_acts(tmp_path, capsys):
    import torch
    from swarm_env.baselines import train
    from swarm_env.baselines.residual import ResidualPPOPolicy

    from swarm_env.registry import policy_class

    out = tmp_path / "res"
    assert train.main(["--scenario", "small-sphere", "--residual", "lloyd", "--n-copies", "2",
                       "--timesteps", "400", "--n-steps", "4", "--batch-size", "100",
                       "--n-epochs", "1", "--net-arch", "16", "--max-steps", "10",
                       "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["residual"] == "lloyd"
    # Resumed, it needs the same base controller.
    again = ["--scenario", "small-sphere", "--n-copies", "2", "--timesteps", "100",
             "--max-steps", "10", "--resume", str(out / "model.zip"), "--out", str(tmp_path / "again")]
    for extra, told in (([], "trained with --residual lloyd"),
                        (["--residual", "gas"], "trained with --residual lloyd")):
        assert train.main([*again, *extra]) == 2
        assert told in capsys.readouterr().err
    assert train.main([*again, "--residual", "lloyd"]) == 0
    capsys.readouterr()
    pol = ResidualPPOPolicy(out / "model.zip")
    assert pol.base_name == "lloyd"
    with torch.no_grad():  # a zero correction: the residual policy is its base controller
        pol.learned.model.policy.action_net.weight.zero_()
        pol.learned.model.policy.action_net.bias.zero_()
    env = swarm_env.parallel_env(scenario="small-sphere")
    obs, _ = env.reset(seed=2)
    pol.reset(env, seed=2)
    base = policy_class("lloyd")()
    base.reset(env, seed=2)
    for _ in range(5):
        got, want = pol.act(obs), base.act(obs)
        assert list(got) == list(want)
        np.testing.assert_array_equal(np.stack(list(got.values())),
                                      np.clip(np.stack(list(want.values())), -1, 1))
        obs, *_ = env.step(got)


def test_residual_options_are_checked(tmp_path, capsys):
    from swarm_env.baselines import train

    assert train.main(["--residual", "lloyd", "--teacher", "concurrent", "--out", str(tmp_path)]) == 2
    assert "do not go together" in capsys.readouterr().err
    assert train.main(["--residual", "nope", "--out", str(tmp_path)]) == 2
    assert "--residual:" in capsys.readouterr().err
    from swarm_env.baselines.residual import ResidualPPOPolicy

    with pytest.raises(ValueError, match="records no base controller"):
        ResidualPPOPolicy("paper-sphere-bc")
    # No model given: the shipped one, with the base controller it records.
    assert ResidualPPOPolicy().base_name == "lloyd"


def test_resume_takes_the_ppo_settings_given_and_keeps_the_others(tmp_path):
    from swarm_env.baselines import train
    from swarm_env.baselines.ppo import load_ppo

    out = tmp_path / "run"
    common = ["--scenario", "curriculum", "--max-steps", "10", "--net-arch", "16"]
    assert train.main([*common, "--timesteps", "256", "--n-steps", "16", "--batch-size", "64",
                       "--n-epochs", "1", "--learning-rate", "0.001", "--out", str(out)]) == 0
    again = tmp_path / "again"
    assert train.main(["--scenario", "curriculum", "--max-steps", "10", "--timesteps", "256",
                       "--learning-rate", "0.0001", "--n-steps", "8", "--resume", str(out / "model.zip"),
                       "--out", str(again)]) == 0
    summary = json.loads((again / "summary.json").read_text())
    # Given: replaced; not given: the model's, not train.py's defaults (3e-4, 256, 512, 5).
    assert summary["ppo"]["learning_rate"] == 0.0001
    assert summary["ppo"]["n_steps"] == 8
    assert summary["ppo"]["batch_size"] == 64 and summary["ppo"]["n_epochs"] == 1
    model = load_ppo(again / "model.zip")
    assert model.learning_rate == 0.0001 and model.lr_schedule(1.0) == 0.0001
    assert json.loads((again / "args.json").read_text())["given"] == sorted(
        ["scenario", "max_steps", "timesteps", "learning_rate", "n_steps", "resume", "out"])
    first = json.loads((out / "summary.json").read_text())["ppo"]
    assert first["learning_rate"] == 0.001 and first["n_steps"] == 16


def test_resume_refuses_a_new_network(tmp_path, capsys):
    from swarm_env.baselines import train

    out = tmp_path / "run"
    common = ["--scenario", "curriculum", "--max-steps", "10", "--timesteps", "64", "--n-steps", "8",
              "--batch-size", "32", "--n-epochs", "1"]
    assert train.main([*common, "--net-arch", "16", "--out", str(out)]) == 0
    capsys.readouterr()
    for flag in (["--net-arch", "32"], ["--extractor", "deepsets"], ["--log-std-init", "-1"]):
        assert train.main([*common, *flag, "--resume", str(out / "model.zip"),
                           "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert f"{flag[0]}=" in err and "is invalid with --resume: the resumed model keeps" in err
        assert "Traceback" not in err
    assert train.main([*common, "--residual", "lloyd", "--resume", str(out / "model.zip"),
                       "--out", str(tmp_path / "o")]) == 2
    assert "the model was trained without --residual" in capsys.readouterr().err
    # The model's own values may be given again (the same command line, plus --resume).
    assert train.main([*common, "--net-arch", "16", "--log-std-init", "-0.5", "--resume",
                       str(out / "model.zip"), "--out", str(tmp_path / "same")]) == 0
