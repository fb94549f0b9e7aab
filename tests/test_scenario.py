"""Scenarios: a user's own task (mesh, timeline, reward) through evaluate.py and the vector env."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env import Event, Scenario, get_scenario, register_scenario, scenario_names

ROOT = Path(__file__).resolve().parents[1]

USER_MODULE = textwrap.dedent('''
    import trimesh

    from swarm_env import Box, Event, MeshShape, Scenario


    def ring():
        # A thick ring: the leader starts in its hole, outside the shape.
        return MeshShape(trimesh.creation.annulus(r_min=10.0, r_max=35.0, height=20.0))


    def box():
        return Box((40.0, 40.0, 20.0))


    class RingThenBox(Scenario):
        name = "ring-then-box"
        config = dict(shape=ring, n_agents=25, n_reserve=2, r_sc=20.0, noise=0.2,
                      init="rendezvoused", coverage_samples=2000, max_steps=3000)
        events = (Event("destroy", when=30.0, agents=(3,)),   # u_4 fails at t = 30 s
                  Event("shape", shape=box),                    # once the ring is formed
                  Event("add", count=2))                        # once the box is formed

        def reward(self, terms, core):
            return 2.0 * terms["reward_coverage"] + terms["reward_disconnect"]
''')


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_tasks.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_tasks", None)
    return tmp_path


def test_a_users_scenario_runs_through_evaluate_py(user_module):
    out = user_module / "out.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(user_module), str(ROOT)])}
    res = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "--policy", "paper", "--scenario",
                          "my_tasks:RingThenBox", "--json", str(out)], cwd=user_module, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rec = json.loads(out.read_text())["results"][0]
    assert rec["scenario"] == "ring-then-box" and rec["outcome"] == "formed"
    # The failure at t = 30 s and the two added ARs: 25 - 1 + 2.
    assert rec["n_alive"] == 26
    labels = [p["label"] for p in rec["phases"]]
    assert labels == ["initial", "shape", "add"]
    assert all(p["completion_time_s"] is not None for p in rec["phases"])
    assert rec["phases"][2]["added"] == 2 and rec["connected_all_steps"]


def test_timeline_reward_and_events_in_the_parallel_and_vector_envs(user_module):
    env = swarm_env.parallel_env(scenario="my_tasks:RingThenBox")
    assert env.core.scenario.name == "ring-then-box" and env.n_slots == 27
    env.reset(seed=1)
    venv = swarm_env.vector_env(2, scenario="my_tasks:RingThenBox")
    venv.reset(seed=1)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(32):
        acts = rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32)
        acts[..., 3] = np.where(acts[..., 3] > 0.9, 1.0, 0.0)  # some ARs deploy, none undeploy
        _, vrew, _, _, vinfo = venv.step(acts)
        _, rew, _, _, infos = env.step({a: acts[0, env.agent_name_mapping[a]] for a in env.agents})
        info = infos["u_1"]
        # The scenario's reward: twice the coverage term, no time term.
        assert rew["u_1"] == pytest.approx(2.0 * info["reward_coverage"] + info["reward_disconnect"])
        assert vrew[0] == np.float32(rew["u_1"])
        assert info["n_events"] == vinfo["n_events"][0] == len(env.events)
        seen.append((info["t"], env.events, venv.view(0).events))
    t, events, vevents = next(s for s in seen if s[1])
    assert t == 30.0 and events == vevents
    assert events[0]["kind"] == "destroy" and events[0]["destroyed"] == 1 and "phase" not in events[0]
    assert not env.core.world.alive[3] and not venv.view(1).alive[3]


def test_presets_are_scenarios_and_registration_checks_its_input():
    for name in ("paper-sphere", "paper-box", "paper-two-boxes", "tunnel", "small-sphere", "curriculum",
                 "shape-change", "failures"):
        assert name in scenario_names() and get_scenario(name).name == name
    assert [e.kind for e in get_scenario("shape-change").events] == ["shape", "shape"]
    register_scenario("test-tiny", Scenario("test-tiny", {"n_agents": 4, "coverage_samples": 500}))
    try:
        assert swarm_env.parallel_env(scenario="test-tiny").n_slots == 4
        with pytest.raises(ValueError, match="already registered"):
            register_scenario("test-tiny", Scenario())
    finally:
        from swarm_env import scenario as module

        module._REGISTRY.pop("test-tiny")
    with pytest.raises(ValueError, match="scenario='nope:Thing': module 'nope' could not be imported"):
        swarm_env.parallel_env(scenario="nope:Thing")
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['colour'\] in scenario 'bad'"):
        swarm_env.parallel_env(scenario=Scenario("bad", {"colour": "red"}))
    with pytest.raises(ValueError, match="Event kind='explode' is invalid"):
        Event("explode")
    with pytest.raises(ValueError, match="needs 0 < fraction <= 1 or agents"):
        Event("destroy")
    with pytest.raises(ValueError, match="when=-1 is invalid"):
        Event("add", when=-1, count=1)


def test_config_failures_are_timeline_events():
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=6, coverage_samples=500,
                                 failures=((2.0, 4),))
    env.reset(seed=0)
    zero = {a: np.zeros(5, np.float32) for a in env.agents}
    _, _, term, _, infos = env.step(zero)
    assert infos["u_1"]["n_events"] == 0 and env.events == [] and env.core.world.alive[4]
    _, _, term, _, infos = env.step(zero)
    (ev,) = env.events
    assert infos["u_1"]["n_events"] == 1
    assert ev["kind"] == "destroy" and ev["when"] == 2.0 and ev["destroyed"] == 1
    assert term["u_5"] and not env.core.world.alive[4]


def test_docs_scenario_example_runs():
    readme = (ROOT / "docs" / "scenarios.md").read_text()
    section = readme[readme.index("## Your own scenario"):]
    start = section.index("```python") + len("```python")
    code = section[start:section.index("```\n", start)]
    scope: dict = {}
    exec(compile(code, "docs/scenarios.md", "exec"), scope)
    env = scope["env"]
    assert env.core.scenario.name == "sphere-then-box"
    zero = {a: np.zeros(5, np.float32) for a in env.agents}
    for _ in range(20):
        _, _, _, _, infos = env.step(zero)
    assert env.events[0]["kind"] == "destroy" and not env.core.world.alive[5]


class _Doubled(Scenario):
    name = "doubled"
    config = dict(n_agents=6, coverage_samples=500, max_steps=20)

    def reward(self, terms, core):
        return 2.0 * terms["reward_coverage"] + terms["reward_disconnect"]


def test_a_scenarios_reward_reaches_the_training_adapters():
    # The adapters hand on the env's team reward (infos["reward"]), not a re-summed one.
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    from swarm_env.wrappers import CentralisedSwarmVectorEnv

    acts = np.zeros((1, 6, 5), np.float32)
    acts[..., 3] = 1.0  # every AR switches its sensor on: coverage is gained
    cvec = CentralisedSwarmVectorEnv(1, scenario=_Doubled())
    cvec.reset(seed=0)
    _, rew, _, _, info = cvec.step(acts)
    want = 2.0 * info["reward_coverage"][0] + info["reward_disconnect"][0]
    assert info["reward_coverage"][0] > 0 and rew[0] == pytest.approx(want)
    sb3 = SwarmVecEnv.from_config(1, scenario=_Doubled())
    sb3.seed(0)
    sb3.reset()
    _, srew, _, infos = sb3.step(acts[0])
    assert srew[0] == pytest.approx(2.0 * infos[0]["team"]["reward_coverage"]
                                    + infos[0]["team"]["reward_disconnect"])


# ----------------------------------------------------------------- versions
def test_every_preset_version_keeps_its_fingerprint():
    """A preset whose config or timeline changes needs a new version (``_preset(..., version=2)``)
    and a new line in tests/data/scenario_versions.json: published numbers name a version."""
    import json

    from swarm_env.scenario import PRESET_VERSIONS, scenario_fingerprint

    pinned = json.loads((ROOT / "tests" / "data" / "scenario_versions.json").read_text())
    current = {f"{n}-v{v}": scenario_fingerprint(f"{n}-v{v}") for n, v in PRESET_VERSIONS.items()}
    changed = sorted(k for k in current if pinned.get(k) not in (None, current[k]))
    assert not changed, f"presets changed without a version bump: {changed}"
    assert sorted(current) == sorted(pinned), "a preset version without a pinned fingerprint (or gone)"
    # The bare name is the latest version; the fingerprint sees a changed value.
    assert scenario_fingerprint("paper-sphere") == current["paper-sphere-v1"]
    changed_sc = get_scenario("paper-sphere").with_config({"r_sc": 51.0})
    assert scenario_fingerprint(changed_sc) != current["paper-sphere-v1"]


def test_gymnasium_ids_for_every_preset_with_a_step_limit():
    import gymnasium

    from swarm_env.scenario import PRESET_VERSIONS

    for name, v in PRESET_VERSIONS.items():
        spec = gymnasium.spec(f"swarm_env/{name}-v{v}")
        assert spec.max_episode_steps == swarm_env.parallel_env(scenario=name).config.max_steps
    assert gymnasium.spec("swarm_env/Centralised-v0").max_episode_steps == 20_000
    env = gymnasium.make("swarm_env/curriculum-v1")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.unwrapped.env.config.n_agents == 8
    env.close()
