"""Everything a user passes to the envs is checked before any state changes (seeds, options,
timeline events, shapes), with a message naming the bad value."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from swarm_env import Event, Scenario, Sphere

SMALL = dict(n_agents=6, coverage_samples=500, max_steps=5)


@pytest.mark.parametrize("seed", [True, -1, 1.5, "3", [1, 2]])
def test_bad_seeds_are_refused_by_both_envs(seed):
    env = swarm_env.parallel_env(**SMALL)
    with pytest.raises(ValueError, match=r"seed=.* is invalid: allowed None or an int >= 0"):
        env.reset(seed=seed)
    venv = swarm_env.vector_env(2, **SMALL)
    with pytest.raises(ValueError, match=r"seed=.* is invalid"):
        venv.reset(seed=seed if not isinstance(seed, list) else [1, -2])


def test_reset_options_must_be_a_dict_and_change_nothing():
    env = swarm_env.parallel_env(**SMALL)
    obs, _ = env.reset(seed=0)
    # (PettingZoo's API test passes a dict; no key is read.)
    again, _ = env.reset(seed=0, options={"max_steps": 3})
    assert env.config.max_steps == 5
    np.testing.assert_array_equal(obs["u_2"]["close_rel"], again["u_2"]["close_rel"])
    with pytest.raises(ValueError, match=r"reset\(options=3\) is invalid: allowed None or a dict"):
        env.reset(seed=0, options=3)
    with pytest.raises(ValueError, match="allowed None or a dict"):
        swarm_env.vector_env(2, **SMALL).reset(seed=0, options=["x"])


def test_vector_env_observe_before_reset_says_so():
    with pytest.raises(RuntimeError, match=r"observe\(\) called before reset\(\)"):
        swarm_env.vector_env(2, **SMALL).observe()


@pytest.mark.parametrize("kw, match", [
    (dict(kind="destroy", agents=(2.7,)), r"agents=\(2.7,\) is invalid: allowed a sequence of slot"),
    (dict(kind="destroy", agents=(0,)), r"the leader, slot 0, cannot be destroyed"),
    (dict(kind="add", count=True), r"count=True is invalid: allowed an int >= 1"),
    (dict(kind="destroy", when=float("nan"), agents=(1,)), r"when=nan is invalid"),
    (dict(kind="destroy", fraction=True), r"fraction=True is invalid"),
])
def test_events_with_bad_values_are_refused_when_built(kw, match):
    with pytest.raises(ValueError, match=match):
        Event(**kw)


@pytest.mark.parametrize("ev, match", [
    (Event("destroy", when=0.5, agents=(999,)), r"slots \[999\] do not exist \(allowed 1..5\)"),
    (Event("add", when=0.5, count=2), r"count=2 needs n_reserve >= 2 \(the config has n_reserve=0\)"),
    (Event("shape", when=0.5, shape="/no/such/mesh.stl"), r"does not exist"),
])
def test_timeline_events_that_cannot_happen_fail_at_construction(ev, match):
    with pytest.raises(ValueError, match=match):
        swarm_env.parallel_env(**SMALL, scenario=Scenario("bad", {}, (ev,)))
    with pytest.raises(ValueError, match=match):
        swarm_env.vector_env(2, **SMALL, scenario=Scenario("bad", {}, (ev,)))


def test_a_shape_changed_by_the_caller_afterwards_leaves_the_env_alone():
    sphere = Sphere(40.0, center=np.zeros(3))
    env = swarm_env.parallel_env(**SMALL, shape=sphere)
    env.reset(seed=0)
    sphere.radius = 1.0
    sphere.center[:] = 500.0
    assert env.shape.radius == 40.0 and np.all(env.shape.center == 0.0)
    box_center = np.array([1.0, 2.0, 3.0])
    env.set_shape(swarm_env.Box((10.0, 10.0, 10.0), box_center))
    box_center[:] = 0.0
    assert env.shape.center.tolist() == [1.0, 2.0, 3.0]


def test_a_scenario_reward_that_is_not_finite_is_an_error():
    class NanReward(Scenario):
        def reward(self, terms, core):
            return float("nan")

    env = swarm_env.parallel_env(**SMALL, scenario=NanReward("nan-reward"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"scenario 'nan-reward': reward\(\) returned nan"):
        env.step({a: np.zeros(5, np.float32) for a in env.agents})


def test_an_alive_agent_without_an_action_is_named_before_anything_moves():
    env = swarm_env.parallel_env(**SMALL)
    env.reset(seed=0)
    pos = env.view.pos.copy()
    with pytest.raises(ValueError, match=r"actions missing for 5 alive agent\(s\): 'u_2', 'u_3'"):
        env.step({"u_1": np.ones(5, np.float32)})
    with pytest.raises(ValueError, match=r"actions missing for 6 alive agent\(s\)"):
        env.step({})
    np.testing.assert_array_equal(env.view.pos, pos)
    assert env.view.step_count == 0
    # A bad action is named first; the documented option keeps the others still.
    with pytest.raises(ValueError, match=r"action for 'u_1' contains NaN"):
        env.step({"u_1": np.full(5, np.nan, np.float32)})
    zero = swarm_env.parallel_env(**SMALL, missing_actions="zero")
    zero.reset(seed=0)
    zero.step({"u_1": np.zeros(5, np.float32)})
    assert zero.view.step_count == 1


def test_a_microscopic_mesh_is_an_error_instead_of_a_hang_in_reset():
    import trimesh

    # Its containment test finds no inside point at this scale: the interior sampling used to
    # test millions of points 64 times over; now its bounded search ends with a clear error.
    tiny = trimesh.creation.icosphere(subdivisions=3, radius=1e-6)
    with pytest.raises(ValueError, match=r"could not sample \d+ points inside .*volume \(near\) zero"):
        env = swarm_env.parallel_env(**SMALL, shape=tiny)
        env.reset(seed=0)


def test_a_timed_failure_after_the_formation_is_applied_not_dropped():
    # One AR at the leader over a shape it covers alone: formed at once.
    cfg = dict(shape=Sphere(5.0), r_sc=25.0, n_agents=2, init="given", noise=0.0,
               init_positions=[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], coverage_samples=500,
               max_steps=100)
    env = swarm_env.parallel_env(**cfg, failures=[(3.0, 1)])
    env.reset(seed=0)
    on = {a: np.array([0.0, 0.0, 0.0, 1.0, 0.0], np.float32) for a in env.agents}
    steps = 0
    while env.agents:
        _, _, terms, truncs, infos = env.step({a: on[a] for a in env.agents})
        steps += 1
    assert infos["u_1"]["t"] >= 3.0 and not env.view.alive[1]  # the failure happened
    assert terms["u_1"] and steps < 100
    # Without it the same swarm ends as soon as it is formed.
    plain = swarm_env.parallel_env(**cfg)
    plain.reset(seed=0)
    _, _, terms, _, infos = plain.step(on)
    assert terms["u_1"] and infos["u_1"]["t"] < 3.0
