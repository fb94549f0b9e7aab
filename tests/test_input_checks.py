"""Everything a user passes to the envs is checked before any state changes (seeds, options,
timeline events, shapes, actions, world events), with a message naming the bad value: a refused
step or event leaves every property of the swarm's view, its state() and its generator as
they were."""

from __future__ import annotations

import numpy as np
import pytest
from swarm_checks import Hollow, assert_same, snapshot, tiny_mesh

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
    # (set_shape refused these only when the event fired: after the step's moves.)
    (Event("shape", when=0.5, shape=Sphere(1e7)),
     r"Event\('shape'\) shape: memory_cap_gib=4 is exceeded: .*shape \(extent 2e\+07 m\)"),
    (Event("shape", shape=Hollow(30.0)), r"Event\('shape'\) shape: could not sample 500 points"),
])
def test_timeline_events_that_cannot_happen_fail_at_construction(ev, match):
    with pytest.raises(ValueError, match=match):
        swarm_env.parallel_env(**SMALL, scenario=Scenario("bad", {}, (ev,)))
    with pytest.raises(ValueError, match=match):
        swarm_env.vector_env(2, **SMALL, scenario=Scenario("bad", {}, (ev,)))


def test_a_microscopic_mesh_in_a_timeline_is_an_error_at_construction():
    # (It raised ValueError when the event fired, after the ARs of that step had moved.)
    ev = Event("shape", when=0.5, shape=tiny_mesh())
    with pytest.raises(ValueError, match=r"Event\('shape'\) shape: could not sample 500 points "
                                         r"inside MeshShape"):
        swarm_env.parallel_env(**SMALL, scenario=Scenario("tiny", {}, (ev,)))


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


@pytest.mark.parametrize("hook, value, shown", [
    ("reward", "high", "'high'"), ("reward", True, "True"), ("reward", np.array([1.0]), r"array\(\[1\.\]\)"),
    ("reward", None, "None"), ("reward", float("inf"), "inf"),
    ("covered", "yes", "'yes'"), ("covered", 1, "1"), ("covered", None, "None"),
])
def test_a_scenario_hook_returning_what_the_env_cannot_use_is_named(hook, value, shown):
    # float() read "1.5", True and one-element arrays as rewards; bool() ended a formation on "no".
    from swarm_env.scenario import ScenarioError

    sc = type("Odd", (Scenario,), {hook: lambda self, info, core: value})("odd")
    env = swarm_env.parallel_env(**SMALL, scenario=sc)
    env.reset(seed=0)
    allowed = "a finite number" if hook == "reward" else "a bool"
    pattern = rf"scenario 'odd': {hook}\(\) returned {shown}; allowed {allowed}"
    with pytest.raises(ScenarioError, match=pattern):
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
    # Its containment test finds no inside point at this scale, where its volume says half of
    # its bounding box: the first draw of the interior sampling tells (not millions of points).
    tiny = tiny_mesh()
    with pytest.raises(ValueError, match=r"could not sample 500 points inside MeshShape.*: its "
                                         r"containment test finds 0 of 2048 points .* makes about "
                                         r"10\d\d\. Is its mesh not watertight at this scale"):
        env = swarm_env.parallel_env(**SMALL, shape=tiny)
        env.reset(seed=0)


def test_interior_sampling_of_a_shape_without_inside_or_volume_is_bounded():
    from swarm_env.geometry import sample_interior

    class Nothing(Hollow):
        @property
        def volume(self) -> float:
            raise NotImplementedError

    with pytest.raises(ValueError, match=r"could not sample 100 points inside .*: 0 of \d+ points "
                                         r"drawn .* Is its volume \(near\) zero"):
        sample_interior(Nothing(1.0), 100, np.random.default_rng(0))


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


# --- a step or world event either applies completely or raises before changing anything ---

GOOD = np.zeros(5, np.float32)
# (name, call on a ParallelEnv built with SMALL + n_reserve=2, reset, then u_6 destroyed
# and one step taken, so u_6 is dead, u_7 / u_8 are reserves never added).
PARALLEL_BAD = [
    ("actions not a dict", lambda env: env.step([GOOD] * 5)),
    ("actions None", lambda env: env.step(None)),
    ("unknown agent", lambda env: env.step({**_all(env), "u_99": GOOD})),
    ("int agent key", lambda env: env.step({**_all(env), 3: GOOD})),
    ("dead agent", lambda env: env.step({**_all(env), "u_6": GOOD})),
    ("reserve agent", lambda env: env.step({**_all(env), "u_7": GOOD})),
    ("missing agent", lambda env: env.step({a: GOOD for a in env.agents[:-1]})),
    ("empty dict", lambda env: env.step({})),
    ("short action", lambda env: env.step({**_all(env), "u_2": np.zeros(4)})),
    ("2-d action", lambda env: env.step({**_all(env), "u_2": np.zeros((1, 5))})),
    ("scalar action", lambda env: env.step({**_all(env), "u_2": 0.5})),
    ("NaN", lambda env: env.step({**_all(env), "u_3": np.array([0, np.nan, 0, 0, 0])})),
    ("inf in the message", lambda env: env.step({**_all(env), "u_1": np.array([0, 0, 0, 0, np.inf])})),
    ("bool dtype", lambda env: env.step({**_all(env), "u_2": np.zeros(5, bool)})),
    ("str dtype", lambda env: env.step({**_all(env), "u_2": np.array(["0"] * 5)})),
    ("complex", lambda env: env.step({**_all(env), "u_2": np.zeros(5, complex)})),
    ("object None", lambda env: env.step({**_all(env), "u_2": [None] * 5})),
    ("int beyond float", lambda env: env.step({**_all(env), "u_2": [2**1024, 0, 0, 0, 0]})),
    ("destroy unknown name", lambda env: env.destroy(["u_2", "u_99"])),
    ("destroy slot out of range", lambda env: env.destroy([2, 99])),
    ("destroy negative slot", lambda env: env.destroy([-1])),
    ("destroy the leader", lambda env: env.destroy(["u_3", "u_1"])),
    ("destroy leader slot", lambda env: env.destroy(0)),
    ("destroy float slot", lambda env: env.destroy([2.0])),
    ("destroy bool", lambda env: env.destroy([True])),
    ("destroy None", lambda env: env.destroy(None)),
    ("destroy a dict", lambda env: env.destroy({"u_2": 1})),
    ("destroy a reserve", lambda env: env.destroy(["u_2", "u_7"])),
    ("add 0", lambda env: env.add_agents(0)),
    ("add -1", lambda env: env.add_agents(-1)),
    ("add beyond the reserve", lambda env: env.add_agents(3)),
    ("add 1.0", lambda env: env.add_agents(1.0)),
    ("add True", lambda env: env.add_agents(True)),
    ("add '1'", lambda env: env.add_agents("1")),
    ("shape None", lambda env: env.set_shape(None)),
    ("shape 42", lambda env: env.set_shape(42)),
    ("shape missing file", lambda env: env.set_shape("/no/such/mesh.stl")),
    ("shape beyond the memory cap", lambda env: env.set_shape(Sphere(1e7))),
    ("shape with nothing inside", lambda env: env.set_shape(Hollow(30.0))),
]


def _all(env) -> dict:
    return {a: GOOD for a in env.agents}


@pytest.fixture
def stepped_env():
    env = swarm_env.parallel_env(**{**SMALL, "max_steps": 50}, n_reserve=2, memory_cap_gib=0.5)
    env.reset(seed=3)
    env.destroy(["u_6"])
    env.step(_all(env))
    assert "u_6" not in env.agents and len(env.agents) == 5
    return env


@pytest.mark.parametrize("name, call", PARALLEL_BAD, ids=[c[0] for c in PARALLEL_BAD])
def test_a_refused_step_or_event_changes_nothing_in_the_parallel_env(name, call, stepped_env):
    env = stepped_env
    before = snapshot(env.view, env.state(), env.core), list(env.agents)
    with pytest.raises((ValueError, TypeError)):
        call(env)
    after = snapshot(env.view, env.state(), env.core), list(env.agents)
    assert_same(before[0], after[0])
    assert before[1] == after[1]
    # And the env goes on as if the call had never been made.
    _, _, terms, truncs, _ = env.step(_all(env))
    assert set(terms) == set(before[1])


def test_a_refused_call_leaves_a_fixed_agents_env_unchanged():
    env = swarm_env.parallel_env(**SMALL, n_reserve=1, fixed_agents=True)
    env.reset(seed=0)
    for bad in ({**{a: GOOD for a in env.possible_agents}, "u_9": GOOD},
                {**{a: GOOD for a in env.possible_agents}, "u_2": np.full(5, np.nan)},
                {**{a: GOOD for a in env.possible_agents}, "u_3": np.zeros(3)},
                {a: GOOD for a in env.possible_agents[:3]}):
        before = snapshot(env.view, env.state(), env.core)
        with pytest.raises(ValueError):
            env.step(bad)
        assert_same(before, snapshot(env.view, env.state(), env.core))
    # The inactive reserve's action is ignored, whatever it holds.
    env.step({**{a: GOOD for a in env.possible_agents}, "u_7": np.full(5, np.nan)})
    assert env.view.step_count == 1


def _vector_all(venv) -> np.ndarray:
    return np.zeros((venv.num_envs, venv.n_slots, 5), np.float32)


def _nan_alive(venv) -> np.ndarray:
    arr = _vector_all(venv)
    arr[1, 2, 0] = np.nan
    return arr


VECTOR_BAD = [
    ("actions 2-d", lambda v: v.step(np.zeros((v.num_envs, v.n_slots * 5)))),
    ("actions one slot short", lambda v: v.step(np.zeros((v.num_envs, v.n_slots - 1, 5)))),
    ("actions of one env", lambda v: v.step(np.zeros((1, v.n_slots, 5)))),
    ("actions None", lambda v: v.step(None)),
    ("actions a dict", lambda v: v.step({"u_1": GOOD})),
    ("NaN in an alive row", lambda v: v.step(_nan_alive(v))),
    ("inf in an alive row", lambda v: v.step(np.where(_nan_alive(v) != _nan_alive(v), np.inf, 0.0))),
    ("bool dtype", lambda v: v.step(_vector_all(v).astype(bool))),
    ("str dtype", lambda v: v.step(_vector_all(v).astype(str))),
    ("complex dtype", lambda v: v.step(_vector_all(v).astype(complex))),
    ("object dtype", lambda v: v.step(_vector_all(v).astype(object))),
    ("destroy in env -1", lambda v: v.destroy(-1, ["u_2"])),
    ("destroy in env B", lambda v: v.destroy(v.num_envs, ["u_2"])),
    ("destroy in env 1.0", lambda v: v.destroy(1.0, ["u_2"])),
    ("destroy in env True", lambda v: v.destroy(True, ["u_2"])),
    ("destroy unknown agent", lambda v: v.destroy(1, ["u_2", "u_99"])),
    ("destroy the leader", lambda v: v.destroy(1, ["u_1"])),
    ("destroy a reserve", lambda v: v.destroy(0, ["u_8"])),
    ("destroy float slot", lambda v: v.destroy(0, [1.5])),
    ("add beyond the reserve", lambda v: v.add_agents(1, 3)),
    ("add 0", lambda v: v.add_agents(1, 0)),
    ("add 1.5", lambda v: v.add_agents(1, 1.5)),
    ("add in env 2", lambda v: v.add_agents(2, 1)),
    ("shape None", lambda v: v.set_shape(0, None)),
    ("shape missing file", lambda v: v.set_shape(1, "/no/such/mesh.stl")),
    ("shape beyond the memory cap", lambda v: v.set_shape(1, Sphere(1e7))),
    ("shape with nothing inside", lambda v: v.set_shape(1, Hollow(30.0))),
]


@pytest.fixture
def stepped_venv():
    venv = swarm_env.vector_env(2, **{**SMALL, "max_steps": 50}, n_reserve=2, memory_cap_gib=0.5)
    venv.reset(seed=5)
    venv.destroy(0, ["u_6"])
    venv.step(_vector_all(venv))
    return venv


def _vectorsnapshot(venv) -> list:
    return [snapshot(venv.view(k), venv.sub_env(k).state(), venv.batch.cores[k])
            for k in range(venv.num_envs)] + [venv._needs_reset.copy()]


@pytest.mark.parametrize("name, call", VECTOR_BAD, ids=[c[0] for c in VECTOR_BAD])
def test_a_refused_step_or_event_changes_nothing_in_the_vector_env(name, call, stepped_venv):
    venv = stepped_venv
    before = _vectorsnapshot(venv)
    with pytest.raises((ValueError, TypeError)):
        call(venv)
    after = _vectorsnapshot(venv)
    for b, a in zip(before[:-1], after[:-1]):
        assert_same(b, a)
    np.testing.assert_array_equal(before[-1], after[-1])
    venv.step(_vector_all(venv))
