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
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
import trimesh  # noqa: E402
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from swarm_checks import Hollow, assert_same, snapshot, tiny_mesh  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env import Event, Scenario, evaluate  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402
from swarm_env.geometry import Box, Sphere  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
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
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                   HealthCheck.function_scoped_fixture])  # (capsys: read per case)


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


@settings(max_examples=300, **FUZZ)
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


@settings(max_examples=150, **FUZZ)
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


# ------------------------------------------------------------------ outputs
TINY_CLI = ["--no-progress", "--policy", "random", "--scenario", "small-sphere", "--n-agents", "5",
            "--max-steps", "3"]


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """evaluate.main in-process: (exit status, stdout, stderr); argparse's SystemExit counts."""
    try:
        rc = evaluate.main(argv)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("evaluate.py: error: "), err
    assert "Traceback" not in err


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not p.is_symlink()}


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, str]:
    """The --json text (and .part lines) of a few real runs: seed 0, seed 5, 6 ARs."""
    root = tmp_path_factory.mktemp("written")
    out = {}
    for name, extra in (("seed0", []), ("seed5", ["--seed", "5"]), ("n6", ["--n-agents", "6"])):
        path = root / f"{name}.json"
        assert evaluate.main([*TINY_CLI, *extra, "--json", str(path)]) == 0
        out[name] = path.read_text()
    data = json.loads(out["seed0"])
    out["part"] = json.dumps({"sweep": data["sweep"]}) + "\n" + json.dumps(data["results"][0]) + "\n"
    return out


JSON_KINDS = ["none", "file", "nested", "link", "dir", "under_file", "proc", "empty"]
MD_KINDS = ["none", "file", "dir", "under_file", "same_as_json", "lock_of_json", "part_of_json", "empty",
            "proc"]
RESUME_KINDS = [None, "absent", "valid_same", "valid_other_seed", "part_only", "part_cut", "truncated",
                "garbage", "binary", "list", "no_results", "missing_field", "wrong_type", "other_config",
                "null_record", "part_garbage"]
# (What --resume must refuse: not its file, or records of another config.)
BAD_RESUME = {"truncated", "garbage", "binary", "list", "no_results", "missing_field", "wrong_type",
              "other_config", "null_record", "part_garbage"}
NEEDED = ["coverage", "ars_moved", "seed", "scenario", "policy", "wall_time_s"]


def _resume_file(kind: str, path: Path, written: dict, cut: float, field: str) -> None:
    data = json.loads(written["seed0"])
    rec = data["results"][0]
    text = {"valid_same": written["seed0"], "valid_other_seed": written["seed5"],
            "other_config": written["n6"], "garbage": "not json {", "list": "[]",
            "no_results": json.dumps({"sweep": data["sweep"]}),
            "truncated": written["seed0"][:max(1, int(cut * len(written["seed0"])))],
            "missing_field": json.dumps({**data, "results": [{k: v for k, v in rec.items() if k != field}]}),
            "wrong_type": json.dumps({**data, "results": [{**rec, field: "high"}]}),
            "null_record": json.dumps({**data, "results": [None]})}.get(kind)
    if kind == "binary":
        path.write_bytes(b"\x00\xff\xfe{")
    elif text is not None:
        path.write_text(text)
    part = Path(str(path) + ".part")
    if kind == "part_only":
        part.write_text(written["part"])
    elif kind == "part_cut":  # killed while writing its second record
        part.write_text(written["part"] + written["part"].splitlines()[1][:int(cut * 50)])
    elif kind == "part_garbage":
        part.write_text(written["part"] + "{oops\n" + written["part"].splitlines()[1] + "\n")


@settings(max_examples=200, **FUZZ)
@given(json_kind=st.sampled_from(JSON_KINDS), md_kind=st.sampled_from(MD_KINDS),
       resume=st.sampled_from(RESUME_KINDS), episodes=st.integers(1, 2), cut=st.floats(0.05, 0.95),
       field=st.sampled_from(NEEDED))
@example(json_kind="file", md_kind="lock_of_json", resume=None, episodes=1, cut=0.5, field="seed")
@example(json_kind="file", md_kind="same_as_json", resume=None, episodes=1, cut=0.5, field="seed")
@example(json_kind="empty", md_kind="none", resume=None, episodes=1, cut=0.5, field="seed")
@example(json_kind="file", md_kind="none", resume="valid_other_seed", episodes=2, cut=0.5, field="seed")
@example(json_kind="file", md_kind="file", resume="missing_field", episodes=1, cut=0.5, field="coverage")
@example(json_kind="link", md_kind="part_of_json", resume="truncated", episodes=1, cut=0.3, field="seed")
def test_outputs_and_resume_files_end_in_one_line_or_every_record(json_kind, md_kind, resume, episodes,
                                                                 cut, field, written, capsys):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "afile").write_text("x")
        (root / "adir").mkdir()
        (root / "link.json").symlink_to(root / "real.json")
        if resume is None:
            (root / "real.json").write_text("{}")  # (else the resume file is written through it)
        jpath = {"none": None, "file": root / "o.json", "nested": root / "a" / "b" / "o.json",
                 "link": root / "link.json", "dir": root / "adir", "under_file": root / "afile" / "o.json",
                 "proc": Path("/proc/fuzz.json"), "empty": ""}[json_kind]
        base = jpath if jpath else root / "t"
        mpath = {"none": None, "file": root / "t.md", "dir": root / "adir",
                 "under_file": root / "afile" / "t.md", "same_as_json": base,
                 "lock_of_json": Path(os.path.realpath(base) + ".lock"),
                 "part_of_json": Path(str(base) + ".part"), "empty": "", "proc": Path("/proc/t.md")}[md_kind]
        argv = [*TINY_CLI, "--episodes", str(episodes)]
        if jpath is not None:
            argv += ["--json", str(jpath)]
        if mpath is not None:
            argv += ["--markdown", str(mpath)]
        if resume is not None:
            argv.append("--resume")
            if json_kind in ("file", "nested", "link"):
                jpath.parent.mkdir(parents=True, exist_ok=True)
                _resume_file(resume, jpath, written, cut, field)
        before = _files(root)
        bad = (json_kind in ("dir", "under_file", "proc", "empty")
               or md_kind in ("dir", "under_file", "proc", "empty")
               or (jpath is not None and md_kind in ("same_as_json", "lock_of_json", "part_of_json"))
               or (resume is not None and json_kind == "none")
               or (resume in BAD_RESUME and json_kind in ("file", "nested", "link"))
               # (A link to a file that does not exist: refused.)
               or (json_kind == "link" and resume in ("absent", "part_only", "part_cut")))
        with _no_hang(120):
            rc, out, err = _cli(argv, capsys)
        if bad:
            assert rc == 2, (argv, rc, out, err)
            _one_error_line(err)
            assert _files(root) == before  # nothing written, nothing lost
            return
        assert rc == 0, (argv, err)
        left = [p for p in _files(root) if p.endswith((".lock", ".part")) and root / p != mpath]
        assert not left, left
        if jpath is not None:
            results = json.loads(jpath.read_text())["results"]
            seeds = {(r["scenario"], r["policy"], r["seed"]) for r in results}
            asked = {("small-sphere", "random", s) for s in range(episodes)}
            kept = {("small-sphere", "random", 5)} if resume == "valid_other_seed" else set()
            assert seeds == asked | kept  # none lost, none of another config
        if mpath is not None:
            n = episodes + (resume == "valid_other_seed")  # (one row per policy and scenario)
            assert re.search(rf"^\| random +\| small-sphere +\| {n} +\|", Path(mpath).read_text(), re.M)


# ---------------------------------------------------------------- user code
ACTS = {
    "good": "pass",
    "zero_div": "return 1 / 0",
    "key_error": "return {}['x']",
    "base": "raise Boom('mine')",
    "exit0": "raise SystemExit(0)",
    "exit_str": "sys.exit('bye')",
    "none": "return None",
    "list": "return [np.zeros(5)] * len(self.env.agents)",
    "str_values": "return {a: 'abcde' for a in self.env.agents}",
    "nan": "return {a: np.full(5, np.nan) for a in self.env.agents}",
    "short": "return {a: np.zeros(4) for a in self.env.agents}",
    "missing": "return {a: np.zeros(5) for a in self.env.agents[1:]}",
    "extra": "return {**{a: np.zeros(5) for a in self.env.agents}, 'u_99': np.zeros(5)}",
    "int_keys": "return {i: np.zeros(5) for i, _ in enumerate(self.env.agents)}",
    "bools": "return {a: np.zeros(5, bool) for a in self.env.agents}",
    "objects": "return {a: object() for a in self.env.agents}",
    "recursion": "return self.act(observations)",
    "late": "if self.n > 2:\n            raise RuntimeError('step 3')",
    "seed1": "if self.seed == 1:\n            raise RuntimeError('seed 1')",
}
HOOKS = {  # the user scenario's methods
    "good": "",
    "reward_nan": "def reward(self, terms, core):\n        return float('nan')",
    "reward_str": "def reward(self, terms, core):\n        return 'high'",
    "reward_bool": "def reward(self, terms, core):\n        return True",
    "reward_raises": "def reward(self, terms, core):\n        return terms['nope']",
    "covered_str": "def covered(self, info, core):\n        return 'yes'",
    "covered_raises": "def covered(self, info, core):\n        raise LookupError('covered')",
    "init_raises": "def __init__(self):\n        raise RuntimeError('scenario init')",
    "config_bad": "config = dict(n_agents='x')",
}
MODULE_TEMPLATE = '''
import sys

import numpy as np

from swarm_env import Scenario, Sphere
{import_line}

class Boom(BaseException):
    pass


class P:
    name = "fuzzed"

    def __init__(self{init_args}):
        {init_body}

    def reset(self, env, seed=None):
        {reset_body}
        self.env, self.seed, self.n = env, seed, 0

    def act(self, observations):
        {act_body}
        self.n += 1
        return {{a: np.zeros(5, np.float32) for a in self.env.agents}}


NOT_A_CLASS = 3


class S(Scenario):
    name = "fuzzed-scenario"
    # (A shape these ARs can span: else the episode ends before its first step, as unreachable.)
    config = dict(shape=Sphere(20.0), n_agents=5, r_sc=25.0, max_steps=3, coverage_samples=500)

    {hooks}
{tail}'''
MODULE_KINDS = {"ok": ("", ""), "syntax": ("", "def broken(:\n"),
                "import_raises": ("", "raise RuntimeError('at import')\n"),
                "import_missing": ("import no_such_module_of_the_fuzz", "")}
_modules = itertools.count()


def _expected_user_status(module, act, reset, init, name, hooks, user_policy) -> set[int]:
    """The exit statuses a case may end with: each problem's own (all, when there are several)."""
    if module != "ok":
        return {3}
    problems = set()
    if hooks == "config_bad":
        problems.add(2)
    if hooks not in ("good", "config_bad"):
        problems.add(3)
    if user_policy:
        if name != "P" or init == "needs_arg":
            problems.add(2)
        if init == "raises" or reset == "raises" or act != "good":
            problems.add(3)
    return problems or {0}


@settings(max_examples=200, **FUZZ)
@given(module=st.sampled_from(sorted(MODULE_KINDS)), act=st.sampled_from(sorted(ACTS)),
       reset=st.sampled_from(["good", "raises"]), init=st.sampled_from(["good", "raises", "needs_arg"]),
       name=st.sampled_from(["P", "P", "P", "Missing", "NOT_A_CLASS"]),
       hooks=st.sampled_from([None, *sorted(HOOKS)]), user_policy=st.booleans())
@example(module="ok", act="base", reset="good", init="good", name="P", hooks=None, user_policy=True)
@example(module="ok", act="exit0", reset="good", init="good", name="P", hooks=None, user_policy=True)
@example(module="ok", act="good", reset="good", init="good", name="P", hooks="reward_str",
         user_policy=False)
@example(module="ok", act="good", reset="good", init="good", name="P", hooks="covered_str",
         user_policy=True)
@example(module="ok", act="seed1", reset="good", init="good", name="P", hooks=None, user_policy=True)
@example(module="syntax", act="good", reset="good", init="good", name="P", hooks=None, user_policy=True)
@example(module="ok", act="good", reset="good", init="good", name="P", hooks="good", user_policy=True)
def test_user_code_ends_in_exit_3_2_or_0_never_a_raw_traceback(module, act, reset, init, name, hooks,
                                                               user_policy, capsys):
    if not user_policy and hooks is None:
        hooks = "good"  # (something of the user's runs in every case)
    import_line, tail = MODULE_KINDS[module]
    text = MODULE_TEMPLATE.format(
        import_line=import_line, tail=tail, init_args=", speed" if init == "needs_arg" else "",
        init_body="raise OSError('policy init')" if init == "raises" else "pass",
        reset_body="raise ValueError('no reset')" if reset == "raises" else "pass",
        act_body=ACTS[act], hooks=HOOKS.get(hooks or "good") or "pass")
    stem = f"fuzz_user_{next(_modules)}"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{stem}.py"
        path.write_text(text)
        jpath = Path(tmp) / "o.json"
        argv = ["--no-progress", "--episodes", "2", "--json", str(jpath),
                "--policy", f"{path}:{name}" if user_policy else "random",
                "--scenario", f"{path}:S" if hooks else "small-sphere"]
        if not hooks:
            argv += ["--n-agents", "5", "--max-steps", "3"]
        try:
            with _no_hang(120):
                rc, out, err = _cli(argv, capsys)
        finally:
            sys.modules.pop(stem, None)
        expected = _expected_user_status(module, act, reset, init, name, hooks or "good", user_policy)
        assert rc in expected, (expected, rc, err, text)
        lines = err.strip().splitlines()
        if rc == 0:
            assert err == "" and len(json.loads(jpath.read_text())["results"]) == 2
        elif rc == 2:
            _one_error_line(err)
        else:
            assert lines[0].startswith("evaluate.py: error: "), err
            assert re.search(r"user code raised|returned bad actions|scenario '[^']+': \w+\(\) returned",
                             lines[0]), err
            assert err.count("Traceback") <= 1 and len(lines) <= 12, err
            assert "Traceback (most recent" not in err and "/swarm_env/" not in err, err
            if act == "seed1" and user_policy and expected == {3}:
                # The first episode's record survives the second's failure.
                assert "the 1 finished episode(s) are kept in" in lines[0], err
                part = Path(str(jpath) + ".part").read_text().splitlines()
                assert len(part) == 2 and json.loads(part[1])["seed"] == 0


# ------------------------------------------------------------------- meshes
def _base_mesh(kind: str) -> trimesh.Trimesh:
    return {"icosphere": lambda: trimesh.creation.icosphere(subdivisions=2, radius=1.0),
            "box": lambda: trimesh.creation.box(extents=(2.0, 1.0, 0.5)),
            "cylinder": lambda: trimesh.creation.cylinder(radius=1.0, height=2.0, sections=16),
            "torus": lambda: trimesh.creation.torus(major_radius=1.0, minor_radius=0.3,
                                                    major_sections=16, minor_sections=8),
            "capsule": lambda: trimesh.creation.capsule(height=1.0, radius=0.5)}[kind]()


def _defect(mesh: trimesh.Trimesh, defect: str) -> trimesh.Trimesh:
    v, f = np.array(mesh.vertices), np.array(mesh.faces)
    if defect == "open":
        f = f[:-2]
    elif defect in ("nan_vertex", "inf_vertex"):
        v[0, 1] = np.nan if defect == "nan_vertex" else np.inf
    elif defect == "flat":
        v[:, 2] = 0.0
    elif defect == "inverted":
        f = f[:, ::-1]
    elif defect == "overlap":  # two copies, the second shifted by half its size: one solid
        shift = 0.5 * (v.max(axis=0) - v.min(axis=0))
        f = np.vstack([f, f + len(v)])
        v = np.vstack([v, v + shift])
    elif defect == "far":
        v = v + 1e9
    elif defect == "degenerate":
        f = np.vstack([f, [[0, 0, 1]]])
    elif defect == "one_triangle":
        f = f[:1]
    return trimesh.Trimesh(v, f, process=False)


@settings(max_examples=150, **FUZZ)
@given(kind=st.sampled_from(["icosphere", "box", "cylinder", "torus", "capsule"]),
       exponent=st.floats(-7.0, 7.0), defect=st.sampled_from(
           ["none", "none", "open", "nan_vertex", "inf_vertex", "flat", "inverted", "overlap", "far",
            "degenerate", "one_triangle"]),
       via=st.sampled_from(["trimesh", "stl", "obj", "cli"]), r_sc=st.sampled_from(["scaled", 50.0]))
@example(kind="icosphere", exponent=-6.0, defect="none", via="trimesh", r_sc=50.0)
@example(kind="icosphere", exponent=-6.0, defect="none", via="cli", r_sc="scaled")
@example(kind="box", exponent=6.0, defect="none", via="trimesh", r_sc=50.0)
@example(kind="torus", exponent=0.0, defect="nan_vertex", via="stl", r_sc=50.0)
@example(kind="capsule", exponent=2.0, defect="open", via="cli", r_sc="scaled")
def test_a_mesh_at_any_scale_is_refused_in_one_line_or_runs_finite(kind, exponent, defect, via, r_sc,
                                                                    capsys):
    scale = 10.0**exponent
    mesh = _defect(_base_mesh(kind).apply_scale(scale), defect)
    rsc = 0.8 * scale if r_sc == "scaled" else r_sc
    with tempfile.TemporaryDirectory() as tmp, _no_hang(60):
        shape = mesh
        if via != "trimesh":
            shape = str(Path(tmp) / f"m.{'stl' if via == 'cli' else via}")
            mesh.export(shape)
        if via == "cli":
            rc, out, err = _cli([*TINY_CLI[:3], "--shape", shape, "--rsc", repr(rsc),
                                 "--n-agents", "4", "--max-steps", "2"], capsys)
            assert rc in (0, 2), (rc, err)
            if rc == 2:
                _one_error_line(err)
            return
        try:
            env = swarm_env.parallel_env(shape=shape, r_sc=rsc, n_agents=4, coverage_samples=200,
                                         max_steps=2)
            obs, _ = env.reset(seed=0)
        except ValueError as exc:
            message = str(exc)
            assert len(message.splitlines()) == 1 and any(k in message for k in KEYS), message
            return
        _check_observations(env, obs)
        for _ in range(2):
            if env.agents:
                obs, rewards, *_ = env.step({a: np.zeros(5, np.float32) for a in env.agents})
                assert all(np.isfinite(r) for r in rewards.values())
                _check_observations(env, obs)
        assert 0.0 <= env.view.coverage <= 1.0


@pytest.mark.slow
@settings(max_examples=4, **FUZZ)
@given(act=st.sampled_from(sorted(ACTS)), hooks=st.sampled_from([None, *sorted(HOOKS)]))
@example(act="exit0", hooks=None)
@example(act="base", hooks=None)
def test_user_code_as_a_process_exits_with_its_status_and_no_raw_traceback(act, hooks):
    """The same as a real process: its exit status, and nothing else on stderr (interpreter exit)."""
    text = MODULE_TEMPLATE.format(import_line="", tail="", init_args="", init_body="pass",
                                  reset_body="pass", act_body=ACTS[act],
                                  hooks=HOOKS.get(hooks or "good") or "pass")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "user_module.py"
        path.write_text(text)
        argv = ["--no-progress", "--policy", f"{path}:P",
                "--scenario", f"{path}:S" if hooks else "small-sphere"]
        if not hooks:
            argv += ["--n-agents", "5", "--max-steps", "3"]
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *argv], capture_output=True,
                              text=True, cwd=tmp, env=env, timeout=300)
    expected = _expected_user_status("ok", act, "good", "good", "P", hooks or "good", True)
    assert proc.returncode in expected, (proc.returncode, proc.stderr)
    assert "Traceback (most recent" not in proc.stderr, proc.stderr
