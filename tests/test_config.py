"""Config: validation messages for every parameter, unknown keys, scenario presets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import swarm_env
from swarm_env.config import SCENARIOS, SwarmConfig, scenario_names
from swarm_env.geometry import Box, Sphere, Union

INT_GE = "allowed an integer >= {}"
NUM_GT = r"allowed a finite number > {}"
NUM_GE = r"allowed a finite number >= {}"
FAIL_RANGE = r"allowed \(time_s >= 0, agent_index in 1\.\.{}\) pairs"

# (parameter, bad value, the allowed-range text the message must carry, extra keys)
BAD_VALUES = [
    ("n_agents", 0, INT_GE.format(1), {}),
    ("n_agents", -3, INT_GE.format(1), {}),
    ("n_agents", 2.5, INT_GE.format(1), {}),
    ("n_agents", "10", INT_GE.format(1), {}),
    ("n_agents", True, INT_GE.format(1), {}),
    ("n_reserve", -1, INT_GE.format(0), {}),
    ("n_reserve", 1.5, INT_GE.format(0), {}),
    ("r_sc", 0.0, NUM_GT.format(0.0), {}),
    ("r_sc", -5.0, NUM_GT.format(0.0), {}),
    ("r_sc", float("inf"), NUM_GT.format(0.0), {}),
    ("r_sc", float("nan"), NUM_GT.format(0.0), {}),
    ("r_sc", "50", NUM_GT.format(0.0), {}),
    ("dt", 0.0, NUM_GT.format(0.0), {}),
    ("dt", -1.0, NUM_GT.format(0.0), {}),
    ("max_speed", 0.0, r"allowed a number > 0 or 100 numbers > 0 \(one per AR slot\)", {}),
    ("max_speed", -1.0, r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", float("nan"), r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", [1.0, 2.0], r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", "fast", r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", [1.0] * 5 + [0.0], r"allowed a number > 0 or 6 numbers > 0", {"n_agents": 6}),
    ("noise", -0.1, NUM_GE.format(0.0), {}),
    ("noise", float("inf"), NUM_GE.format(0.0), {}),
    ("station_noise", 1, r"allowed True or False", {}),
    ("station_noise", "yes", r"allowed True or False", {}),
    ("max_steps", 0, INT_GE.format(1), {}),
    ("max_steps", 10.5, INT_GE.format(1), {}),
    ("render_mode", "rgb", r"allowed None, 'human' or 'rgb_array'", {}),
    ("render_mode", 3, r"allowed None, 'human' or 'rgb_array'", {}),
    ("render_size", (10, 10), r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", (640,), r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", (640.5, 480), r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", "big", r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", ("a", "b"), r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", (None, None), r"allowed \(width, height\) integers >= 64", {}),
    ("sense_grid", 1, INT_GE.format(2), {}),
    ("sense_grid", 2.5, INT_GE.format(2), {}),
    ("k_close", 0, INT_GE.format(1), {}),
    ("init", "random", r"allowed 'paper', 'rendezvoused' or 'given'", {}),
    ("init_extent", 0.0, NUM_GT.format(0.0), {}),
    ("init_extent", -70.0, NUM_GT.format(0.0), {}),
    ("rendezvous_eps", 0.0, NUM_GT.format(0.0), {}),
    ("rendezvous_eps", 50.0, r"allowed > 0 and < r_sc \(50\)", {}),
    ("coverage_samples", 99, INT_GE.format(100), {}),
    ("coverage_samples", 1000.5, INT_GE.format(100), {}),
    ("coverage_target", 0.0, r"allowed a finite number > 0.0 and <= 1.0", {}),
    ("coverage_target", 1.5, r"allowed a finite number > 0.0 and <= 1.0", {}),
    ("terminate_on_cover", "no", r"allowed True or False", {}),
    ("reward_coverage", -1.0, NUM_GE.format(0.0), {}),
    ("reward_disconnect", -1.0, NUM_GE.format(0.0), {}),
    ("reward_time", -0.01, NUM_GE.format(0.0), {}),
    ("reward_time", float("nan"), NUM_GE.format(0.0), {}),
    ("failures", 5, r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0,)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0, 2.5)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(-1.0, 2)], FAIL_RANGE.format(99), {}),
    ("failures", [(5.0, 0)], FAIL_RANGE.format(99) + r"; the leader \(index 0\) cannot fail", {}),
    ("failures", [(5.0, 100)], FAIL_RANGE.format(99), {}),
    ("failures", [(5.0, 102)], FAIL_RANGE.format(101), {"n_reserve": 2}),
    ("obstacles", 5, r"allowed a sequence of Shape objects or watertight mesh paths", {}),
]


@pytest.mark.parametrize("name, value, allowed, extra", BAD_VALUES,
                         ids=[f"{b[0]}={b[1]!r}" for b in BAD_VALUES])
def test_bad_values_raise_naming_the_parameter_and_its_range(name, value, allowed, extra):
    with pytest.raises(ValueError, match=rf"^{name}=.* is invalid: {allowed}"):
        SwarmConfig.from_kwargs(**{name: value}, **extra)
    # The env constructor reports the same error.
    with pytest.raises(ValueError, match=rf"^{name}="):
        swarm_env.parallel_env(**{name: value}, **extra)


def test_every_parameter_has_a_bad_value_case():
    covered = {b[0] for b in BAD_VALUES} | {"shape", "scenario", "init_positions"}
    assert covered == {f.name for f in dataclasses.fields(SwarmConfig)}


def test_bad_shapes_and_obstacles_name_the_parameter(tmp_path):
    with pytest.raises(ValueError, match=r"^shape must be a Shape .* got int"):
        SwarmConfig.from_kwargs(shape=42)
    with pytest.raises(ValueError, match=r"^shape: shape file .*missing.stl.* does not exist"):
        SwarmConfig.from_kwargs(shape=str(tmp_path / "missing.stl"))
    with pytest.raises(ValueError, match=r"^obstacles: shape file .* does not exist"):
        SwarmConfig.from_kwargs(obstacles=[str(tmp_path / "missing.stl")])
    with pytest.raises(ValueError, match=r"^obstacles must be a Shape"):
        SwarmConfig.from_kwargs(obstacles=[Sphere(1.0), 3.0])


def test_unknown_keys_are_rejected_with_the_allowed_list():
    with pytest.raises(ValueError,
                       match=r"unknown config key\(s\) \['n_robots'\]; allowed keys: .*'n_agents'"):
        SwarmConfig.from_kwargs(n_robots=10)
    with pytest.raises(ValueError, match=r"unknown config key"):
        swarm_env.parallel_env(radius=3)


def test_unknown_scenario_lists_the_names():
    with pytest.raises(ValueError, match=r"scenario='paper-cube' is unknown; allowed: \[.*'paper-sphere'"):
        SwarmConfig.from_kwargs(scenario="paper-cube")


def test_defaults_follow_the_paper():
    cfg = SwarmConfig.from_kwargs()
    assert (cfg.n_agents, cfg.r_sc, cfg.dt, cfg.max_speed, cfg.noise) == (100, 50.0, 1.0, 1.0, 1.0)
    assert cfg.sense_grid == 20 and cfg.init == "paper" and cfg.init_extent == 70.0
    assert isinstance(cfg.shape, Sphere) and cfg.shape.radius == 100.0
    np.testing.assert_array_equal(cfg.shape.center, 0.0)


def test_paper_scenarios_match_section_6():
    s = SwarmConfig.from_kwargs(scenario="paper-sphere")
    assert isinstance(s.shape, Sphere) and s.shape.radius == 100.0
    assert (s.r_sc, s.n_agents, s.noise) == (50.0, 100, 1.0)
    assert SwarmConfig.from_kwargs(scenario="paper-sphere-rsc70").r_sc == 70.0
    box = SwarmConfig.from_kwargs(scenario="paper-box").shape
    assert isinstance(box, Box)
    np.testing.assert_allclose(box.extents, [300.0, 200.0 / 3.0, 200.0 / 3.0])
    two = SwarmConfig.from_kwargs(scenario="paper-two-boxes").shape
    assert isinstance(two, Union)
    a = 200.0 / 3.0
    # Both boxes are centred on the origin: the overlap is a x a x a.
    assert two.volume == pytest.approx(300 * a * a + a * a * 200 - a**3, rel=1e-6)


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_presets_are_applied_and_overridden(name):
    preset = {k: (v() if callable(v) else v) for k, v in SCENARIOS[name].items()}
    cfg = SwarmConfig.from_kwargs(scenario=name)
    for key, value in preset.items():
        if key != "shape":
            assert getattr(cfg, key) == value, key
    over = SwarmConfig.from_kwargs(scenario=name, r_sc=33.0, n_agents=7, shape=Box((5.0, 5.0, 5.0)),
                                   rendezvous_eps=1.0)
    assert (over.r_sc, over.n_agents) == (33.0, 7)
    assert isinstance(over.shape, Box)
    # Untouched preset keys survive the override.
    for key, value in preset.items():
        if key not in ("shape", "r_sc", "n_agents", "rendezvous_eps"):
            assert getattr(over, key) == value, key


def test_config_is_frozen_and_values_are_normalised():
    cfg = SwarmConfig.from_kwargs(n_agents=np.int64(5), r_sc=np.float32(20.0), max_speed=[1, 2, 3, 4, 5],
                                  failures=[(np.float64(3), np.int32(2))], render_size=(320.0, 240))
    assert type(cfg.n_agents) is int and type(cfg.r_sc) is float
    assert cfg.max_speed == (1.0, 2.0, 3.0, 4.0, 5.0)
    np.testing.assert_array_equal(cfg.max_speeds(), [1, 2, 3, 4, 5])
    assert cfg.failures == ((3.0, 2),) and cfg.render_size == (320, 240)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.r_sc = 10.0


def test_describe_documents_every_parameter():
    rows = SwarmConfig.describe()
    assert [r[0] for r in rows] == [f.name for f in dataclasses.fields(SwarmConfig)]
    assert all(doc for _, _, doc in rows)


def test_init_positions_wrong_shape_is_rejected():
    with pytest.raises(ValueError,
                       match=r"init_positions is invalid: allowed a finite array of shape \(3, 3\)"):
        SwarmConfig.from_kwargs(n_agents=3, init="given", init_positions=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"init_positions is invalid"):
        SwarmConfig.from_kwargs(n_agents=2, init="given", init_positions=[[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(ValueError, match=r"init_positions is invalid"):
        SwarmConfig.from_kwargs(n_agents=2, init="given")  # no positions at all


def test_disconnected_init_positions_fail_at_reset_naming_a3():
    pos = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [100.0, 0.0, 0.0]]
    env = swarm_env.parallel_env(n_agents=3, r_sc=20.0, init="given", init_positions=pos,
                                 coverage_samples=100)
    with pytest.raises(ValueError, match=r"init_positions give a network of 2 components: assumption A3"):
        env.reset(seed=0)
    # Connected positions are accepted and used as given.
    pos[2] = [25.0, 0.0, 0.0]
    env = swarm_env.parallel_env(n_agents=3, r_sc=20.0, init="given", init_positions=pos,
                                 coverage_samples=100)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.world.pos[:3], pos)
