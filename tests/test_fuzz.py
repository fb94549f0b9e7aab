"""Property-based fuzz (issues 15 and 25): configs, actions, events, outputs, user code, meshes.

Invariants: a config is either refused with a ``ValueError``/``TypeError``
whose message names a config key, or it builds an env whose reset and first
steps give finite observations inside their spaces. Values are drawn from a
mix of good ones and the kinds of bad ones the issues found (huge ints, values
beyond float32, strings, bools, Decimals, arrays), on a small base config.

The families of issue 25 end each case in a clear error or a correct result:
timeline events and world events (refused when built, or applied as asked;
a refused call changes nothing), the evaluate CLI's output paths and
``--resume`` files (exit 2 with one line and the files as they were, or every
record written), a user's policy or scenario module (exit 3 for their code,
2 for a bad name, 0 only when nothing is wrong), and meshes from 1e-7 to 1e7 m,
open, flat, inverted or with NaN vertices. No raw traceback, no hang (an alarm
per case), no silent accept, no lost record. Examples are derandomized and
counted so that the file stays well under two minutes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import signal
from decimal import Decimal

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
import trimesh  # noqa: E402
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from swarm_checks import Hollow, assert_same, snapshot, tiny_mesh  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env import Event, Scenario  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402
from swarm_env.geometry import Box, Sphere  # noqa: E402

KEYS = {f.name for f in dataclasses.fields(SwarmConfig)} | {"max_cycles"}
BASE = dict(scenario="small-sphere", n_agents=4, coverage_samples=200, max_steps=5,
            init_extent=10.0)

# Values every key may meet: the bad kinds of issue 15.
JUNK = st.sampled_from([None, True, False, "2.0", b"3", Decimal("2"), 1 + 2j, [1, 2], (),
                        float("nan"), float("inf"), -1.0, 0, 2**64 + 1, 10**400, 1e39, 1e300,
                        np.array(["a", "b"]), np.zeros(3, bool), {"a": 1}])
SMALL_INT = st.integers(min_value=-3, max_value=8)
BIG_INT = st.sampled_from([10**9, 2**63, 2**70])
REAL = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False) | st.sampled_from([1e29, 1e31])

VALUES = {
    "n_agents": SMALL_INT | BIG_INT,
    "n_reserve": SMALL_INT | BIG_INT,
    "r_sc": REAL,
    "dt": REAL,
    "max_speed": REAL | st.lists(st.floats(0.1, 5.0), min_size=4, max_size=4),
    "noise": REAL,
    "max_steps": SMALL_INT | st.sampled_from([10**30, 1e6]),
    "max_cycles": SMALL_INT,
    "sense_grid": SMALL_INT | BIG_INT | st.sampled_from([12, 20]),
    "k_close": SMALL_INT | BIG_INT,
    "coverage_samples": st.sampled_from([99, 100, 300]) | BIG_INT,
    "coverage_target": REAL,
    "init": st.sampled_from(["paper", "rendezvoused", "given", "random"]),
    "init_positions": st.sampled_from([np.zeros((4, 3)), np.zeros((4, 3), bool),
                                       [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0],
                                        [3.0, 0.0, 0.0]]]),
    "init_extent": REAL,
    "rendezvous_eps": REAL,
    "render_size": st.sampled_from([(64, 64), (10, 10), "big"]),
    "shape": st.sampled_from([Sphere(30.0), Box((40.0, 20.0, 20.0)), Sphere(1e4), 42]),
    "obstacles": st.sampled_from([(), [Sphere(3.0, (30.0, 30.0, 30.0))], [Sphere(5.0)], 5]),
    "failures": st.sampled_from([(), [(2.0, 1)], ["12"], [(1.0, 2.5)], [(-1.0, 2)]]),
    "reward_coverage": REAL,
    "reward_time": REAL,
    "scenario": st.sampled_from(["small-sphere", "curriculum", "nope", ["small-sphere"]]),
    "memory_cap_gib": st.sampled_from([4.0, 1e-6, 0.0]),
}

CONFIGS = st.dictionaries(st.sampled_from(sorted(VALUES)), st.none(), max_size=4).flatmap(
    lambda keys: st.fixed_dictionaries(
        {k: st.one_of(VALUES[k], JUNK) for k in keys}))


def _check_observations(env, obs):
    for a in env.agents:
        space = env.observation_space(a)
        for key, arr in obs[a].items():
            assert np.all(np.isfinite(arr)), (a, key)
            assert space[key].contains(np.asarray(arr)), (a, key)


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(CONFIGS, st.integers(0, 2**31 - 1))
def test_a_config_is_refused_naming_a_key_or_runs_finite(overrides, seed):
    kwargs = {**BASE, **overrides}
    try:
        env = swarm_env.parallel_env(**kwargs)
        obs, _ = env.reset(seed=seed)
    except (ValueError, TypeError) as exc:
        message = str(exc)
        assert any(key in message for key in KEYS), message
        return
    _check_observations(env, obs)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        assert all(np.isfinite(r) for r in rewards.values())
        _check_observations(env, obs)
    env.close()


BAD_ACTIONS = st.sampled_from([[2**1024, 0, 0, 0, 0], [1j, 0, 0, 0, 0], ["0.5"] * 5,
                               [True, 0, 0, 0, 0], np.zeros(5, bool), np.array(["a"] * 5),
                               np.zeros(4), [[0] * 5], None, "abcde", np.array([None] * 5),
                               [float("nan")] * 5])


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(1, 4), BAD_ACTIONS)
def test_a_bad_action_is_refused_naming_the_agent_and_changes_nothing(k, action):
    env = swarm_env.parallel_env(**BASE)
    env.reset(seed=0)
    pos = env.core.world.pos.copy()
    agent = f"u_{k}"
    actions = {a: np.zeros(5, np.float32) for a in env.agents}
    actions[agent] = action
    with pytest.raises(ValueError, match=rf"{agent}"):
        env.step(actions)
    np.testing.assert_array_equal(env.core.world.pos, pos)
    assert env.core.step_count == 0


# ============================================================ issue 25's families
FUZZ = dict(deadline=None, derandomize=True, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@contextlib.contextmanager
def _no_hang(seconds: int):
    """Fail the case when it runs past ``seconds`` (SIGALRM; a flag, so no handler can swallow it)."""
    fired = []

    def on_alarm(signum, frame):
        fired.append(True)
        raise TimeoutError(f"no result after {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        assert not fired, f"a hang: no result after {seconds} s"


def _open_mesh() -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=20.0)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[:-3], process=False)


# ------------------------------------------------------------------ events
EVENT_SHAPES = [Sphere(20.0), Box((30.0, 20.0, 20.0)), "/no/such/mesh.stl", 42, Hollow(20.0),
                Sphere(1e7), functools.partial(Sphere, 25.0), functools.partial(int, 42), "tests",
                tiny_mesh(), _open_mesh(), "  ", np.zeros(3)]
WHEN = st.just("formed") | st.floats(0.0, 8.0)
# An event of each kind as a user would write it, then (half the time) one field replaced by a
# value of the wrong kind or range.
GOOD_EVENTS = st.one_of(
    st.fixed_dictionaries({"kind": st.just("destroy"), "when": WHEN,
                           "agents": st.lists(st.integers(1, 7), min_size=1, max_size=2).map(tuple)}),
    st.fixed_dictionaries({"kind": st.just("destroy"), "when": WHEN, "fraction": st.floats(0.05, 1.0)}),
    st.fixed_dictionaries({"kind": st.just("add"), "when": WHEN, "count": st.integers(1, 3)}),
    st.fixed_dictionaries({"kind": st.just("shape"), "when": WHEN, "shape": st.sampled_from(EVENT_SHAPES)}),
)
JUNK_FIELDS = {
    "kind": st.sampled_from(["explode", "", "Destroy", None, 3, np.array(["add", "shape"]), ("add",)]),
    "when": st.sampled_from([-1.0, float("nan"), float("inf"), 1e300, True, "5", None, 10**400,
                             np.float32(2.0), np.int64(3), Decimal("1"), "Formed", [1.0],
                             np.array([1.0, 2.0]), np.array(3.0)]),
    "fraction": st.sampled_from([-0.1, 1.5, float("nan"), True, "0.5", None, np.float64(0.3), 0.0]),
    "agents": st.sampled_from([(2.7,), (True,), ("u_2",), "12", 5, None, ((1,),), np.array([1, 2]),
                               np.array([1.0]), (np.int64(3),), [2, 2], (0,), (-1,), (99,)]),
    "count": st.sampled_from([True, 1.0, "1", None, 2**70, np.int32(1), 0, -1, 3]),
    "shape": st.sampled_from([None, *EVENT_SHAPES]),
}
EVENT_KWARGS = st.tuples(GOOD_EVENTS, st.none() | st.sampled_from(sorted(JUNK_FIELDS)).flatmap(
    lambda key: st.tuples(st.just(key), JUNK_FIELDS[key]))).map(
    lambda pair: pair[0] if pair[1] is None else {**pair[0], pair[1][0]: pair[1][1]})


def _moves(n_envs: int | None, n: int, rng: np.random.Generator) -> np.ndarray:
    """Actions that move the ARs with their sensors on (events then meet a changing swarm)."""
    shape = (n, 5) if n_envs is None else (n_envs, n, 5)
    acts = rng.uniform(-1.0, 1.0, shape).astype(np.float32)
    acts[..., 3] = 1.0
    return acts


@settings(max_examples=80, **FUZZ)
@given(EVENT_KWARGS, st.sampled_from([0, 2]), st.booleans())
@example({"kind": "destroy", "when": 2.0, "agents": (999,)}, 0, False)
@example({"kind": "destroy", "when": 10**400, "fraction": 0.5}, 0, False)
@example({"kind": "destroy", "when": np.array([1.0, 2.0]), "fraction": 0.5}, 0, False)
@example({"kind": "destroy", "when": 2.0, "agents": (2.7,)}, 0, False)
@example({"kind": "add", "count": True}, 2, True)
@example({"kind": "shape", "when": 1.0, "shape": tiny_mesh()}, 0, False)
@example({"kind": "shape", "when": 1.0, "shape": Sphere(1e7)}, 0, True)
@example({"kind": "add", "when": 3.0, "count": 2}, 2, True)
def test_a_timeline_event_is_refused_when_built_or_happens_as_asked(kwargs, n_reserve, vector):
    try:
        ev = Event(**kwargs)
    except (ValueError, TypeError) as exc:
        assert str(exc).startswith("Event"), exc
        return
    cfg = dict(n_agents=6, n_reserve=n_reserve, coverage_samples=500, max_steps=10,
               terminate_on_cover=False, scenario=Scenario("fuzz", {}, (ev,)))
    rng = np.random.default_rng(0)
    with _no_hang(60):
        try:
            env = swarm_env.vector_env(2, **cfg) if vector else swarm_env.parallel_env(**cfg)
        except ValueError as exc:  # an event that could not happen: named now, not when it fires
            assert "Event(" in str(exc) or "timeline" in str(exc), exc
            return
        env.reset(seed=0)
        views = [env.view(k) for k in range(2)] if vector else [env.view]
        records: list[list[dict]] = [[] for _ in views]  # (view.events: the last step's)
        versions = [view.shape_version for view in views]
        for _ in range(10):
            if vector:
                env.step(_moves(2, env.n_slots, rng))
            elif env.agents:
                env.step(dict(zip(env.agents, _moves(None, len(env.agents), rng))))
            for seen, view in zip(records, views):
                seen.extend(view.events)
    for seen, view, version in zip(records, views, versions):
        if not ev.at_time or ev.when > view.t:
            continue
        # Due: applied, recorded, and doing what it says (not dropped, not coerced).
        (rec,) = [r for r in seen if r["kind"] == ev.kind]
        if ev.kind == "add":
            assert rec["added"] == ev.count
        elif ev.kind == "shape":
            assert view.shape_version == version + 1
        elif ev.agents:
            assert not any(view.alive[i] for i in ev.agents if i < 6)


DESTROY_ARGS = st.lists(st.sampled_from(["u_1", "u_2", "u_5", "u_7", "u_99", 0, 1, 3, 7, 99, -1, 2.0,
                                         True, None, "x", np.int64(2)]), max_size=3) \
    | st.sampled_from([None, "u_3", 4, {}, np.array([2, 3]), np.array([[1]]), 2.5, b"u_2"])
ADD_ARGS = st.sampled_from([0, 1, 2, 3, -1, 1.0, True, "1", None, np.int64(1), 2**70])
SHAPE_ARGS = st.sampled_from([s for s in EVENT_SHAPES if not callable(s)] + [None, Box((1e-3,) * 3)])
BAD_VALUES = {"good": np.zeros(5, np.float32), "nan": np.full(5, np.nan), "short": np.zeros(4),
              "str": np.array(["0"] * 5), "bool": np.zeros(5, bool), "none": None,
              "inf": np.array([0, 0, np.inf, 0, 0]), "big": [2**1024, 0, 0, 0, 0],
              "complex": np.zeros(5, complex)}
STEP_ARGS = st.tuples(st.sampled_from(sorted(BAD_VALUES)),
                      st.sampled_from(["all", "missing", "extra", "dead"]))
OPS = st.lists(st.one_of(st.tuples(st.just("destroy"), DESTROY_ARGS), st.tuples(st.just("add"), ADD_ARGS),
                         st.tuples(st.just("shape"), SHAPE_ARGS), st.tuples(st.just("step"), STEP_ARGS)),
               min_size=1, max_size=6)


def _step_actions(env, value: str, who: str) -> tuple[dict, bool]:
    """An action dict with ``value`` for the last agent, and ``who`` else odd; whether it is good."""
    acts = {a: np.zeros(5, np.float32) for a in env.agents}
    acts[env.agents[-1]] = BAD_VALUES[value]
    stray = [a for a in env.possible_agents if a not in env.agents]
    if who == "missing" and len(acts) > 1:
        acts.pop(env.agents[0])
    elif who == "extra":
        acts["u_99"] = np.zeros(5, np.float32)
    elif who == "dead":
        acts.update({a: np.zeros(5, np.float32) for a in stray})
    good = value == "good" and (who == "all" or (who == "dead" and not stray)
                                or (who == "missing" and len(env.agents) == 1))
    return acts, good


def _vector_actions(env, value: str) -> tuple[np.ndarray, bool]:
    """(B, n_slots, 5) actions with ``value`` in the leader's row of swarm 0; whether they are good."""
    acts = np.zeros((env.num_envs, env.n_slots, 5), np.float32)
    if value in ("nan", "inf"):
        acts[0, 0, 2] = np.nan if value == "nan" else np.inf
    elif value == "short":
        acts = acts[:, :, :4]
    elif value == "none":
        acts = None
    elif value == "big":
        acts = acts.astype(object)
        acts[0, 0, 0] = 2**1024
    elif value != "good":
        acts = acts.astype({"str": str, "bool": bool, "complex": complex}[value])
    return acts, value == "good"


def _destroyed_slots(env, arg) -> list[int]:
    """The slots a successful ``destroy(arg)`` named (names or non-bool ints only)."""
    items = [arg] if isinstance(arg, (str, int, np.integer)) else list(np.asarray(arg).ravel()) \
        if isinstance(arg, np.ndarray) else list(arg)
    slots = []
    for a in items:
        assert isinstance(a, (str, int, np.integer)) and not isinstance(a, (bool, np.bool_)), \
            f"destroy accepted {a!r}"
        slots.append(env.agent_name_mapping[a] if isinstance(a, str) else int(a))
    return slots


@settings(max_examples=40, **FUZZ)
@given(OPS, st.sampled_from([None, 0, 1, 2, -1, 1.0, True]))
@example([("destroy", ["u_2", "u_99"]), ("step", ("good", "all"))], None)
@example([("destroy", ["u_2"]), ("step", ("good", "dead")), ("step", ("nan", "all"))], None)
@example([("shape", Hollow(20.0)), ("add", 3), ("destroy", [True]), ("step", ("inf", "all"))], 1)
def test_a_world_event_or_step_applies_completely_or_changes_nothing(ops, k):
    """``k`` None: the ParallelEnv; else the vector env's swarm ``k`` (a bad ``k`` is refused)."""
    cfg = dict(n_agents=6, n_reserve=2, coverage_samples=500, max_steps=50, memory_cap_gib=1.0)
    vector = k is not None
    env = swarm_env.vector_env(2, **cfg) if vector else swarm_env.parallel_env(**cfg)
    env.reset(seed=1)
    good_k = vector and isinstance(k, int) and not isinstance(k, bool) and 0 <= k < 2

    def state():
        if vector:
            return [snapshot(env.view(j), env.sub_env(j).state(), env.batch.cores[j]) for j in range(2)]
        return [snapshot(env.view, env.state(), env.core)]

    view = env.view(k if good_k else 0) if vector else env.view
    with _no_hang(60):
        for op, arg in ops:
            before, steps, alive = state(), view.step_count, int(view.alive.sum())
            version, good = view.shape_version, None
            try:
                if op == "step":
                    acts, good = _vector_actions(env, arg[0]) if vector else _step_actions(env, *arg)
                    env.step(acts)
                else:
                    call = {"destroy": "destroy", "add": "add_agents", "shape": "set_shape"}[op]
                    out = getattr(env, call)(k, arg) if vector else getattr(env, call)(arg)
            except (ValueError, TypeError, RuntimeError):
                for b, a in zip(before, state()):
                    assert_same(b, a)
                assert not good, f"refused a good step: {op} {arg}"
                continue
            # Applied: completely, and only what is allowed.
            assert op == "step" or not vector or good_k, f"env_index={k!r} accepted"
            if op == "step":
                assert good, f"a bad step accepted: {arg}"
                assert view.step_count == steps + 1
            elif op == "destroy":
                slots = _destroyed_slots(view, arg)
                assert view.alive[0] and not view.alive[slots].any()
            elif op == "add":
                assert isinstance(arg, (int, np.integer)) and not isinstance(arg, bool)
                assert len(out) == arg and int(view.alive.sum()) == alive + arg
            else:
                assert view.shape_version == version + 1
