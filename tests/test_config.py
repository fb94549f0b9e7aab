"""Config: validation messages for every parameter, unknown keys, scenario presets."""

from __future__ import annotations

import dataclasses
import math
import time
from decimal import Decimal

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
    ("sense_noise", -0.1, NUM_GE.format(0.0), {}),
    ("sense_noise", "0.5", NUM_GE.format(0.0), {}),
    ("sense_noise_bearing", 4.0, NUM_GE.format(0.0) + r" and <= 3.14159", {}),
    ("message_loss", 1.0, r"allowed a finite number >= 0 and < 1 \(a probability\)", {}),
    ("message_loss", -0.01, r"allowed a finite number >= 0 and < 1", {}),
    ("broadcast_loss", float("nan"), r"allowed a finite number >= 0 and < 1", {}),
    ("broadcast_loss", True, r"allowed a finite number >= 0 and < 1", {}),
    ("message_delay", 1.5, INT_GE.format(0), {}),
    ("message_delay", -1, INT_GE.format(0), {}),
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
    ("render_size", (10**400, 480), r"allowed \(width, height\) integers >= 64 and <= 16384", {}),
    ("render_size", (10**9, 10**9), r"allowed \(width, height\) integers >= 64 and <= 16384", {}),
    ("render_size", (True, 480), r"allowed \(width, height\) integers >= 64", {}),
    ("render_size", ("640", "480"), r"allowed \(width, height\) integers >= 64", {}),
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
    ("fixed_agents", 1, r"allowed True or False", {}),
    ("missing_actions", "skip", r"allowed 'error' or 'zero'", {}),
    ("reward_coverage", -1.0, NUM_GE.format(0.0), {}),
    ("reward_disconnect", -1.0, NUM_GE.format(0.0), {}),
    ("reward_time", -0.01, NUM_GE.format(0.0), {}),
    ("reward_time", float("nan"), NUM_GE.format(0.0), {}),
    ("agent_reward", "best", "allowed 'team' or 'difference'", {}),
    ("agent_reward", 1, "allowed 'team' or 'difference'", {}),
    ("failures", 5, r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0,)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0, 2.5)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(-1.0, 2)], FAIL_RANGE.format(99), {}),
    ("failures", [(5.0, 0)], FAIL_RANGE.format(99) + r"; the leader \(index 0\) cannot fail", {}),
    ("failures", [(5.0, 100)], FAIL_RANGE.format(99), {}),
    ("failures", [(5.0, 102)], FAIL_RANGE.format(101), {"n_reserve": 2}),
    ("obstacles", 5, r"allowed a sequence of Shape objects or watertight mesh paths", {}),
    ("memory_cap_gib", 0.0, NUM_GT.format(0.0), {}),
    ("memory_cap_gib", "4", NUM_GT.format(0.0), {}),
    # Loose types are refused, not converted (issue 15).
    ("max_speed", "2.0", r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", b"3", r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", True, r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", Decimal("2"), r"allowed a number > 0 or 100 numbers > 0", {}),
    ("max_speed", [True] * 4, r"allowed a number > 0 or 4 numbers > 0", {"n_agents": 4}),
    ("max_speed", ["1"] * 4, r"allowed a number > 0 or 4 numbers > 0", {"n_agents": 4}),
    ("r_sc", Decimal("50"), NUM_GT.format(0.0), {}),
    ("r_sc", b"50", NUM_GT.format(0.0), {}),
    ("dt", True, NUM_GT.format(0.0), {}),
    ("n_agents", Decimal(5), INT_GE.format(1), {}),
    ("failures", ["12"], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", "12", r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [("1", 2)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0, True)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("failures", [(1.0, 10**400)], r"allowed a sequence of \(time_s, agent_index\) pairs", {}),
    ("render_mode", np.array(["human", "rgb_array"]), r"allowed None, 'human' or 'rgb_array'", {}),
    ("init", np.array(["paper", "given"]), r"allowed 'paper', 'rendezvoused' or 'given'", {}),
    ("init", 3, r"allowed 'paper', 'rendezvoused' or 'given'", {}),
    # Finite in float64 but beyond float32 observations: refused with the key named.
    ("max_speed", 1e39, r"allowed a number > 0 .* each <= 1e\+30", {}),
    ("dt", 1e300, NUM_GT.format(0.0) + r" and <= 1e\+30", {}),
    ("noise", 1e200, NUM_GE.format(0.0) + r" and <= 1e\+30", {}),
    ("r_sc", 1e308, NUM_GT.format(0.0) + r" and <= 1e\+30", {}),
    ("init_extent", 1e31, NUM_GT.format(0.0) + r" and <= 1e\+30", {}),
    ("reward_coverage", 1e35, NUM_GE.format(0.0) + r" and <= 1e\+30", {}),
    # Vehicle dynamics (tests/test_dynamics.py has the rest).
    ("dynamics", "mujoco-ish", r"allowed 'kinematic' or 'double-integrator'", {}),
    ("max_accel", -0.5, r"allowed a number >= 0 and <= 1e\+30, or inf", {}),
    ("max_accel", float("nan"), r"allowed a number >= 0 and <= 1e\+30, or inf", {}),
    ("drag", -1.0, NUM_GE.format(0.0), {}),
    ("body_radius", "0.3", NUM_GE.format(0.0), {}),
    ("current", (1.0, 2.0), r"allowed None, 3 finite numbers \(m/s\) or a field", {}),
    ("current", "east", r"allowed None, 3 finite numbers \(m/s\) or a field", {}),
    ("medium", "oil", r"allowed 'water' or 'air'", {}),
    ("physics_timestep", 0.0, NUM_GT.format(0.0), {}),
    # Ints beyond 2**64 (and beyond float64) name the key instead of numpy's isfinite TypeError.
    ("r_sc", 10**400, NUM_GT.format(0.0), {}),
    ("noise", -(2**70), NUM_GE.format(0.0), {}),
    ("n_agents", -(2**70), INT_GE.format(1), {}),
]


@pytest.mark.parametrize("name, value, allowed, extra", BAD_VALUES,
                         ids=[f"{b[0]}={b[1]!r}"[:60] for b in BAD_VALUES])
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
    with pytest.raises(ValueError, match=r"scenario='paper-cube' is unknown; allowed: .*paper-sphere.*"):
        SwarmConfig.from_kwargs(scenario="paper-cube")


def test_defaults_follow_the_paper():
    cfg = SwarmConfig.from_kwargs()
    assert (cfg.n_agents, cfg.r_sc, cfg.dt, cfg.max_speed, cfg.noise) == (100, 50.0, 1.0, 1.0, 1.0)
    assert cfg.sense_grid == 20 and cfg.init == "paper" and cfg.deployment_extent() == 70.0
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
    np.testing.assert_array_equal(env.core.world.pos[:3], pos)


# ------------------------------------------------------- issue 15: hardening
@pytest.mark.parametrize("kwargs, keys", [
    (dict(n_agents=10**9), r"n_agents=1000000000"),
    (dict(n_reserve=10**9), r"n_reserve=1000000000"),
    (dict(n_agents=2**70), r"n_agents=~10\*\*21"),
    (dict(n_agents=10**400), r"n_agents=~10\*\*400"),
    (dict(sense_grid=100_000), r"sense_grid=100000"),
    (dict(sense_grid=2**63), r"sense_grid=~10\*\*18"),
    (dict(k_close=10**9), r"k_close=1000000000"),
    (dict(coverage_samples=10**9), r"coverage_samples=1000000000"),
    (dict(coverage_samples=10**400), r"coverage_samples=~10\*\*400"),  # (found by the fuzz suite)
    (dict(shape=Sphere(1e4), r_sc=20.0), r"shape \(extent 20000 m\), r_sc=20.0"),
])
def test_memory_estimate_refuses_what_cannot_fit_naming_the_keys(kwargs, keys):
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=rf"^memory_cap_gib=4 is exceeded: .*{keys}.*"
                                         r"lower those keys or raise memory_cap_gib"):
        SwarmConfig.from_kwargs(**kwargs)
    with pytest.raises(ValueError, match=r"^memory_cap_gib=4 is exceeded"):
        swarm_env.parallel_env(**kwargs)
    assert time.perf_counter() - t0 < 5.0  # refused before allocating, not after a MemoryError


def test_memory_cap_is_a_key_and_the_defaults_are_far_below_it():
    for name in scenario_names():
        cfg = SwarmConfig.from_kwargs(scenario=name)
        assert sum(cfg.estimate_memory().values()) < 0.01 * 2**30, name
    # A cap below the default estimate refuses the default config; raising it admits more.
    with pytest.raises(ValueError, match=r"^memory_cap_gib=0.001 is exceeded"):
        SwarmConfig.from_kwargs(memory_cap_gib=0.001)
    big = dict(shape=Sphere(1e4), r_sc=20.0)
    assert SwarmConfig.from_kwargs(**big, memory_cap_gib=64.0).r_sc == 20.0


def test_memory_estimate_follows_the_coverage_grid_of_the_shape():
    from swarm_env.engine.frontier import CoverageTracker

    cfg = SwarmConfig.from_kwargs(shape=Sphere(400.0), r_sc=20.0, coverage_samples=500)
    tracker = CoverageTracker(cfg.shape, cfg.r_sc, cfg.coverage_samples, np.random.default_rng(0), 1)
    cells = len(tracker._cell_start) - 1
    est = cfg.estimate_memory()[("shape", "r_sc")] / 16
    # The estimate uses the bounding box; the sample spans slightly less of it.
    assert cells <= est <= 1.3 * cells


def test_huge_max_steps_is_allowed_and_kept_exact():
    # The README allows any max_steps >= 1; it allocates nothing, so it has no cap.
    cfg = SwarmConfig.from_kwargs(max_steps=10**30)
    assert cfg.max_steps == 10**30 and type(cfg.max_steps) is int
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=4, max_steps=10**30,
                                 coverage_samples=100, missing_actions="zero")
    env.reset(seed=0)
    _, _, _, trunc, _ = env.step({})
    assert not any(trunc.values())
    assert SwarmConfig.from_kwargs(max_steps=1e6).max_steps == 1_000_000


def test_max_speed_times_dt_must_stay_in_float32_range():
    with pytest.raises(ValueError, match=r"^max_speed \* dt = 1e\+40 m is invalid: .*dt=1e\+20"):
        SwarmConfig.from_kwargs(max_speed=1e20, dt=1e20)


def test_max_cycles_is_the_pettingzoo_alias_of_max_steps():
    assert SwarmConfig.from_kwargs(max_cycles=7).max_steps == 7
    assert SwarmConfig.from_kwargs(max_cycles=7, max_steps=7).max_steps == 7
    with pytest.raises(ValueError, match=r"^max_cycles=7 and max_steps=8 disagree"):
        SwarmConfig.from_kwargs(max_cycles=7, max_steps=8)
    with pytest.raises(ValueError, match=r"^max_steps=0 is invalid"):
        swarm_env.parallel_env(max_cycles=0)


def test_pettingzoo_max_cycles_test_passes():
    from pettingzoo.test import max_cycles_test

    max_cycles_test(swarm_env)


@pytest.mark.parametrize("value", [[1, 2], ("paper-sphere",), {"a": 1}, 3])
def test_scenario_of_a_wrong_type_names_the_key(value):
    with pytest.raises(ValueError, match=r"^scenario=.* is invalid: allowed a registered name"):
        SwarmConfig.from_kwargs(scenario=value)
    with pytest.raises(ValueError, match=r"^scenario="):
        SwarmConfig(scenario=value)


def test_init_positions_must_be_real_numbers():
    good = np.zeros((2, 3))
    good[1, 0] = 1.0
    with pytest.raises(ValueError, match=r"^init_positions is invalid: .*not real numbers"):
        SwarmConfig.from_kwargs(n_agents=2, init_positions=good.astype(bool))
    with pytest.raises(ValueError, match=r"^init_positions is invalid: .*not real numbers"):
        SwarmConfig.from_kwargs(n_agents=2, init_positions=[[True, False, False], [0, 0, 0]])
    with pytest.raises(ValueError, match=r"^init_positions is invalid: .*not real numbers"):
        SwarmConfig.from_kwargs(n_agents=2, init_positions=good.astype(str))
    with pytest.raises(ValueError, match=r"^init_positions is invalid: .*<= 1e\+30"):
        SwarmConfig.from_kwargs(n_agents=2, init_positions=good * 1e39)
    cfg = SwarmConfig.from_kwargs(n_agents=2, init_positions=good.astype(np.int32))
    assert cfg.init == "given" and cfg.init_positions.dtype == np.float64


def test_init_conflicting_with_init_positions_is_an_error():
    pos = np.zeros((2, 3))
    pos[1, 0] = 1.0
    for init in ("rendezvoused", "paper"):
        with pytest.raises(ValueError, match=rf"^init='{init}' conflicts with init_positions"):
            SwarmConfig.from_kwargs(n_agents=2, init=init, init_positions=pos)
    with pytest.raises(ValueError, match=r"^init='rendezvoused' is invalid: allowed 'given'"):
        SwarmConfig(n_agents=2, init="rendezvoused", init_positions=pos)
    # A preset's init gives way to explicit positions, like any preset key.
    cfg = SwarmConfig.from_kwargs(scenario="curriculum", n_agents=2, init_positions=pos)
    assert cfg.init == "given"
    assert SwarmConfig.from_kwargs(n_agents=2, init="given", init_positions=pos).init == "given"


@pytest.mark.parametrize("init, extra", [
    ("paper", {}),
    ("rendezvoused", {}),
    ("given", {"init_positions": [[50.0, 0.0, 0.0], [60.0, 0.0, 0.0]]}),
])
def test_an_obstacle_holding_the_leaders_start_names_obstacles(init, extra):
    start = extra["init_positions"][0] if extra else [0.0, 0.0, 0.0]
    wall = Box((10.0, 10.0, 10.0), center=start)
    with pytest.raises(ValueError, match=r"^obstacles is invalid: obstacle 1 contains the "
                                         r"leader's start"):
        SwarmConfig.from_kwargs(n_agents=2, init=init, obstacles=[Sphere(1.0, (500.0, 0, 0)), wall],
                                **extra)
    # Beside the start it is fine.
    SwarmConfig.from_kwargs(n_agents=2, init=init, obstacles=[wall.translated((0.0, 30.0, 0.0))],
                            **extra)


def test_bad_value_messages_stay_short_for_huge_ints():
    with pytest.raises(ValueError) as exc:
        SwarmConfig.from_kwargs(r_sc=10**400)
    assert len(str(exc.value)) < 200
    assert not math.isnan(SwarmConfig.from_kwargs(r_sc=2**70, rendezvous_eps=1.0).r_sc)


def test_the_docs_configuration_table_lists_every_key():
    # docs/configuration.md's table is generated by the docs hook from SwarmConfig's fields.
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "_hooks" / "generate.py"
    spec = importlib.util.spec_from_file_location("docs_generate", path)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert "<!-- gen: config-table -->" in (path.parents[1] / "configuration.md").read_text()
    rows = [line.split("|")[1].strip().strip("`") for line in gen.config_table().splitlines()
            if line.startswith("| `")]
    assert rows == [f.name for f in dataclasses.fields(SwarmConfig)]


def test_set_shape_is_held_to_the_memory_cap():
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=4, coverage_samples=500)
    env.reset(seed=0)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"^memory_cap_gib=4 is exceeded: .*shape"):
        env.set_shape(Sphere(1e4))
    assert time.perf_counter() - t0 < 5.0
    # The episode goes on with the old shape.
    env.step({a: np.zeros(5, np.float32) for a in env.agents})
