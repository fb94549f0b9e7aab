"""evaluate.py: the episode loop, multi-phase scenarios, baseline guard and the CLI.

The CLI is driven in-process through ``evaluate.main(argv)`` (fast) and, where
the exit status and "no traceback" of a real process matter, by subprocess. A
small scripted policy defined here (:class:`LeaderFrontierPolicy`) stands in
for the project's controllers, so these tests do not depend on them; it is
passed to the CLI as ``--policy test_evaluate:LeaderFrontierPolicy``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from swarm_env.policies import Policy, make_actions, stack_observations

import swarm_env
from swarm_env import evaluate
from swarm_env.config import SwarmConfig, paper_box, paper_two_boxes
from swarm_env.geometry import Box
from swarm_env.network import build_network

ROOT = Path(__file__).resolve().parents[1]
TEST_POLICY = "test_evaluate:LeaderFrontierPolicy"
REQUIRED = {
    "scenario": str, "policy": str, "seed": int, "n_agents": int, "r_sc": float,
    "coverage": float, "coverage_stderr": float, "connected_all_steps": bool,
    "min_connected_fraction": float, "completion_time_s": (float, type(None)),
    "rendezvous_time_s": (float, type(None)), "ars_moved": int, "total_path_m": float,
    "steps": int, "wall_time_s": float,
}


class LeaderFrontierPolicy(Policy):
    """Scripted test double: idle ARs fly, one at a time, to the leader's frontierPts.

    The leader switches its sensor on; while it holds a frontierPt, the
    highest-numbered idle AR is sent from where it is by the leader's relative
    frontierPt vector, scaled by 0.9 to stay inside r_sc (its observation
    ``frontier_rel``). Exact only for ARs that start at the leader; elsewhere it
    still produces a valid, deterministic episode.
    """

    name = "leader-frontier"

    def reset(self, env, seed=None):
        super().reset(env, seed)
        self.mover: str | None = None
        self.remaining = np.zeros(3)

    def act(self, observations):
        agents, st = stack_observations(observations)
        n = len(agents)
        vel = np.zeros((n, 3))
        sensor = np.zeros(n)
        lead = agents.index("u_1")
        sensor[lead] = 1.0
        if self.mover not in agents:
            self.mover = None
            mask = st["frontier_mask"][lead] > 0
            idle = [k for k in range(n) if k != lead and st["self"][k, 2] == 0]
            if st["self"][lead, 2] and mask.any() and idle:
                self.mover = agents[idle[-1]]
                self.remaining = 0.9 * st["frontier_rel"][lead][np.flatnonzero(mask)[0]].astype(float)
        if self.mover is not None:
            k = agents.index(self.mover)
            d = np.linalg.norm(self.remaining)
            if d <= 1.0:
                vel[k] = self.remaining
                sensor[k] = 1.0
                self.mover = None
            else:
                vel[k] = self.remaining / d
                self.remaining = self.remaining - vel[k]
        return make_actions(agents, vel, sensor)


def _line_config(n_agents=5, **kw):
    """All ARs at the origin, a 60 x 10 x 10 box: two ARs placed 22.5 m out along x cover it."""
    cfg = dict(shape=Box((60.0, 10.0, 10.0)), r_sc=25.0, n_agents=n_agents, noise=0.0, init="given",
               init_positions=np.zeros((n_agents, 3)), coverage_samples=2000, max_steps=400)
    cfg.update(kw)
    return cfg


# ------------------------------------------------------------ episode loop
def test_run_episode_record_of_a_plain_formation():
    rec = evaluate.run_episode(LeaderFrontierPolicy(), _line_config(), seed=0)
    for key, kind in REQUIRED.items():
        assert isinstance(rec[key], kind), key
    assert rec["policy"] == "leader-frontier" and rec["scenario"] == "custom"
    assert rec["outcome"] == "formed" and rec["terminated"]
    # Leader on at t = 1, then two 22.5 m flights at 1 m/s (23 steps each).
    assert rec["completion_time_s"] == 47.0 and rec["steps"] == 47
    assert rec["ars_moved"] == 2 and rec["total_path_m"] == pytest.approx(45.0)
    assert rec["rendezvous_time_s"] == 0.0  # they start within eps of the leader
    assert rec["coverage"] == 1.0 and rec["connected_all_steps"]
    json.dumps(rec, allow_nan=False)  # JSON-ready as is


def test_failures_scenario_destroys_and_recovers():
    events = (evaluate.Event("destroy", fraction=0.2),)
    # (The env ends the episode once the timeline's last formation is complete.)
    sc = evaluate.Scenario("fail", _line_config(), events)
    rec = evaluate.run_episode(LeaderFrontierPolicy(), sc, seed=0)
    first, fail = rec["phases"]
    assert first["completion_time_s"] == 47.0
    # 20 % of the 3 deployed ARs, rounded: one of the two placed ARs (never the leader).
    assert fail["label"] == "failure" and fail["destroyed"] == 1 and not fail["failure_partitioned"]
    assert rec["n_alive"] == 4
    # A reserve AR from the leader refills the hole: one more 23-step flight.
    assert fail["completion_time_s"] == 70.0 and fail["ars_moved"] == 1
    assert fail["coverage"] == 1.0 and fail["connected_all_steps"]
    assert rec["completion_time_s"] == 70.0 and rec["outcome"] == "formed"
    assert rec["ars_moved"] == 3


def test_shape_change_scenario_covers_each_shape_in_turn():
    events = (evaluate.Event("shape", shape=Box((10.0, 10.0, 60.0))),)
    sc = evaluate.Scenario("change", _line_config(), events)
    out = evaluate.play_episode(LeaderFrontierPolicy(), sc, seed=0)
    first, second = out.record["phases"]
    assert second["label"] == "shape"
    assert first["coverage"] == 1.0 and second["coverage"] == 1.0
    assert second["completion_time_s"] == 93.0 and second["ars_moved"] == 2
    assert out.recorder.unwrapped.shape.bounds[1][2] == pytest.approx(30.0)  # the new box
    assert out.record["completion_time_s"] == 93.0


def test_multi_phase_episode_ends_truncated_when_a_phase_never_forms():
    events = (evaluate.Event("shape", shape=Box((10.0, 10.0, 60.0))),)
    # Only 3 ARs: the first box needs both followers, the second shape has none left.
    sc = evaluate.Scenario("short", _line_config(n_agents=3, max_steps=120), events)
    rec = evaluate.run_episode(LeaderFrontierPolicy(), sc, seed=0)
    assert rec["outcome"] == "truncated" and rec["steps"] == 120
    assert rec["phases"][0]["completion_time_s"] == 47.0
    assert rec["phases"][1]["completion_time_s"] is None
    assert rec["completion_time_s"] is None


def _chain_env(sensing_upto: int):
    """ARs on a line 20 m apart (r_sc = 25): 0 (leader) - 1 - 2 - 3 - 4 - 5."""
    pos = np.zeros((6, 3))
    pos[:, 0] = 20.0 * np.arange(6)
    env = swarm_env.parallel_env(shape=Box((300.0, 20.0, 20.0)), r_sc=25.0, n_agents=6, init="given",
                                 init_positions=pos, noise=0.0, coverage_samples=200)
    env.reset(seed=0)
    env.core.world.sensing[: sensing_upto + 1] = True
    return env


@pytest.mark.parametrize("fraction, expected", [(0.2, [5]), (0.5, [3, 4, 5])])
def test_choose_failures_keeps_the_survivors_connected(fraction, expected):
    env = _chain_env(sensing_upto=5)
    for seed in range(5):
        slots, ok = evaluate.choose_failures(env, fraction, np.random.default_rng(seed))
        assert ok and slots.tolist() == expected  # the only removals that keep one network
        alive = env.core.world.alive.copy()
        alive[slots] = False
        assert build_network(env.core.world.pos, alive, 25.0).n_components == 1


def test_choose_failures_reports_an_unavoidable_partition():
    # Deployed: 0, 1, 2; idle 3..5 hang behind 2, so removing 1 or 2 cuts them off.
    env = _chain_env(sensing_upto=2)
    slots, ok = evaluate.choose_failures(env, 0.2, np.random.default_rng(0), max_tries=50)
    assert not ok and len(slots) == 1 and slots[0] in (1, 2)


# --------------------------------------------------------------- scenarios
def test_event_scenarios_follow_the_paper():
    sc = evaluate.make_scenario("shape-change")
    assert [e.kind for e in sc.events] == ["shape", "shape"]
    # Shapes are made fresh for each episode (callables), as the paper's Sections 6.1.2-6.1.3.
    assert sc.events[0].shape().volume == pytest.approx(paper_box().volume)
    assert sc.events[1].shape().volume == pytest.approx(paper_two_boxes().volume, rel=1e-6)
    assert all(e.when == "formed" for e in sc.events)
    fail = evaluate.make_scenario("failures")
    assert fail.events == (evaluate.Event("destroy", fraction=0.2),)
    for name in evaluate.scenario_choices():
        SwarmConfig.from_kwargs(scenario=evaluate.make_scenario(name))
    with pytest.raises(evaluate.InputError, match="unknown scenario 'nope'"):
        evaluate.make_scenario("nope")


# ---------------------------------------------------------------- baseline
BASE = {"scenario": "s", "policy": "p", "seed": 0, "coverage": 0.995, "min_connected_fraction": 1.0,
        "connected_all_steps": True, "completion_time_s": 1000.0, "ars_moved": 50}


@pytest.mark.parametrize("change, metric", [
    ({"coverage": 0.97}, "coverage dropped"),
    ({"min_connected_fraction": 0.9}, "min_connected_fraction dropped"),
    ({"connected_all_steps": False}, "connected_all_steps became false"),
    ({"completion_time_s": 1100.0}, "completion_time_s grew"),
    ({"completion_time_s": None}, "completion_time_s is now None"),
    ({"ars_moved": 55}, "ars_moved grew"),
])
def test_baseline_names_each_regressed_metric(change, metric):
    lines, matched = evaluate.compare_to_baseline([{**BASE, **change}], [BASE], tolerance=0.02)
    assert matched == 1 and len(lines) == 1
    assert metric in lines[0] and "scenario=s policy=p seed=0" in lines[0]


def test_baseline_tolerates_small_changes_and_improvements():
    within = {**BASE, "coverage": 0.99, "completion_time_s": 1015.0, "ars_moved": 51}
    better = {**BASE, "coverage": 1.0, "completion_time_s": 500.0, "ars_moved": 10}
    assert evaluate.compare_to_baseline([within, better], [BASE, BASE], 0.02) == ([], 2)
    other_seed = {**BASE, "seed": 1, "coverage": 0.1}
    assert evaluate.compare_to_baseline([other_seed], [BASE], 0.02) == ([], 0)
    with pytest.raises(evaluate.InputError, match="tolerance"):
        evaluate.compare_to_baseline([BASE], [BASE], -1)


def test_results_table_puts_the_papers_figures_beside_ours():
    recs = [{**BASE, "scenario": "paper-sphere", "seed": s, "total_path_m": 10.0, "wall_time_s": 1.0}
            for s in range(2)]
    recs[1]["completion_time_s"] = None
    recs[1]["connected_all_steps"] = False
    table = evaluate.results_table(recs)
    row = table.splitlines()[2]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:3] == ["p", "paper-sphere", "2"]
    assert cells[4] == "1/2"  # connected at every step in one of two episodes
    assert cells[6] == "1000 (1/2 done)" and cells[7] == "4115"
    assert cells[9] == "66"


# --------------------------------------------------------------------- CLI
def _main(capsys, *argv):
    rc = evaluate.main(["--no-progress", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


SMALL = ["--policy", TEST_POLICY, "--scenario", "small-sphere", "--n-agents", "8", "--max-steps", "40"]


def test_cli_json_schema_and_markdown(capsys, tmp_path):
    jpath, mpath = tmp_path / "out.json", tmp_path / "table.md"
    rc, out, err = _main(capsys, *SMALL, "--episodes", "2", "--seed", "3", "--json", str(jpath),
                         "--markdown", str(mpath))
    assert rc == 0, err
    data = json.loads(jpath.read_text())
    assert [r["seed"] for r in data["results"]] == [3, 4]
    for r in data["results"]:
        for key, kind in REQUIRED.items():
            assert isinstance(r[key], kind), (key, r[key])
        assert r["policy"] == TEST_POLICY and r["scenario"] == "small-sphere"
        assert r["n_agents"] == 8 and r["steps"] == 40 and r["outcome"] == "truncated"
    table = mpath.read_text().strip()
    assert table in out and TEST_POLICY in table


def test_cli_plot_writes_pngs(capsys, tmp_path):
    import matplotlib.image

    png = tmp_path / "fig.png"
    rc, out, err = _main(capsys, *SMALL[:3], "small-sphere,paper-box", *SMALL[4:], "--plot", str(png))
    assert rc == 0, err
    for path in (png, tmp_path / "fig-coverage.png"):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        h, w = matplotlib.image.imread(path).shape[:2]
        assert h > 200 and w > 400  # two panels side by side


def test_cli_shape_from_an_stl_file(capsys, tmp_path):
    stl = tmp_path / "ico.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=30.0).export(stl)
    jpath = tmp_path / "o.json"
    rc, _, err = _main(capsys, "--policy", TEST_POLICY, "--shape", str(stl), "--rsc", "40",
                       "--n-agents", "3", "--max-steps", "5", "--json", str(jpath))
    assert rc == 0, err
    (r,) = json.loads(jpath.read_text())["results"]
    assert r["scenario"] == "mesh:ico.stl" and r["r_sc"] == 40.0 and r["outcome"] == "formed"
    # The leader's 40 m ball around the origin holds the whole 30 m icosphere.
    assert r["coverage"] == 1.0 and r["completion_time_s"] == 1.0


def _bad_stl_files(tmp_path):
    garbage = tmp_path / "garbage.stl"
    garbage.write_text("not a mesh at all")
    open_mesh = trimesh.creation.box((10.0, 10.0, 10.0))
    open_mesh.faces = open_mesh.faces[:-1]
    holed = tmp_path / "open.stl"
    open_mesh.export(holed)
    return garbage, holed


@pytest.mark.parametrize("argv, message", [
    (["--policy", "nope"], "unknown policy 'nope'"),
    (["--policy", "no_such_module_xyz:P"], "could not be loaded"),
    (["--scenario", "nope"], "unknown scenario 'nope'"),
    (["--shape", "MISSING"], "does not exist"),
    (["--shape", "GARBAGE"], "garbage.stl"),
    (["--shape", "OPEN"], "not watertight"),
    (["--scenario", "small-sphere", "--shape", "OPEN"], "either --scenario or --shape"),
    (["--n-agents", "0"], "n_agents=0 is invalid"),
    (["--rsc", "-5"], "r_sc=-5.0 is invalid"),
    (["--noise", "-1"], "noise=-1.0 is invalid"),
    (["--rsc", "1"], "rendezvous_eps=2.0 is invalid"),
    (["--episodes", "0"], "--episodes=0 is invalid"),
    (["--tolerance", "0.5"], "--tolerance needs --baseline"),
    (["--baseline", "MISSING"], "baseline file"),
    (["--config", "foo=1"], "unknown config key"),
    (["--config", "init_extent"], "KEY=VALUE"),
    (["--model", "MISSING"], "model file"),
])
def test_cli_input_errors_are_one_line(capsys, tmp_path, argv, message):
    garbage, holed = _bad_stl_files(tmp_path)
    subst = {"MISSING": str(tmp_path / "missing.file"), "GARBAGE": str(garbage), "OPEN": str(holed)}
    argv = [subst.get(a, a) for a in argv]
    if "--policy" not in argv:
        argv = ["--policy", TEST_POLICY, *argv]
    rc, out, err = _main(capsys, *argv)
    assert rc == 2
    assert err.startswith("evaluate.py: error: ") and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_undeployable_swarm_is_an_input_error(capsys):
    # r_sc = 5 m cannot connect 30 ARs spread over a 20 m cube (A3): reported, not raised.
    rc, _, err = _main(capsys, "--policy", TEST_POLICY, "--scenario", "small-sphere", "--rsc", "3")
    assert rc == 2 and "never gave a connected network" in err and "Traceback" not in err


def test_cli_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--n-agents", "many"])
    assert exc.value.code == 2
    assert "invalid int value" in capsys.readouterr().err


def test_cli_policy_all_skips_what_cannot_be_built(capsys, monkeypatch):
    from swarm_env import registry

    monkeypatch.setattr(registry, "POLICIES", {"lf": TEST_POLICY, "broken": "no_such_module_xyz:P",
                                               "ppo": "no_such_module_xyz:PPO"})
    rc, out, err = _main(capsys, *SMALL[:1], "all", *SMALL[2:])
    assert rc == 0, err
    assert "skipping: policy 'broken' could not be loaded" in err
    assert "skipping policy 'ppo' (needs --model PATH)" in err
    rows = [line for line in out.splitlines() if line.startswith("| lf ")]
    assert len(rows) == 1 and "small-sphere" in rows[0]


class _ModelPolicy(LeaderFrontierPolicy):
    def __init__(self, model):
        self.model = model


def test_resolve_policy_passes_the_model_file(monkeypatch):
    from swarm_env import registry

    monkeypatch.setattr(registry, "POLICIES", {"m": "test_evaluate:_ModelPolicy", "lf": TEST_POLICY})
    assert evaluate.resolve_policy("m", model="x.zip").model == "x.zip"
    with pytest.raises(evaluate.InputError, match="takes no model file"):
        evaluate.resolve_policy("lf", model="x.zip")
    with pytest.raises(evaluate.InputError, match="needs --model"):
        evaluate.resolve_policy("m")


def _subprocess(*argv):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)])}
    return subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "--no-progress", *argv],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)


def test_cli_process_unknown_policy_exits_nonzero_without_traceback():
    proc = _subprocess("--policy", "nope")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert "unknown policy 'nope'" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_process_baseline_regression_names_the_metrics(capsys, tmp_path):
    jpath = tmp_path / "run.json"
    rc, _, err = _main(capsys, *SMALL, "--json", str(jpath))
    assert rc == 0, err
    data = json.loads(jpath.read_text())
    rc, out, _ = _main(capsys, *SMALL, "--baseline", str(jpath))
    assert rc == 0 and "no regression" in out  # the same seeded run matches itself
    doctored = data["results"][0]
    doctored["coverage"] = min(1.0, doctored["coverage"] * 1.5 + 0.1)
    doctored["connected_all_steps"] = True
    doctored["min_connected_fraction"] = 1.0
    doctored["completion_time_s"] = 1.0
    (tmp_path / "doctored.json").write_text(json.dumps(data))
    proc = _subprocess(*SMALL, "--baseline", str(tmp_path / "doctored.json"))
    assert proc.returncode == 1, proc.stderr
    assert "REGRESSION" in proc.stderr and "coverage dropped" in proc.stderr
    assert "completion_time_s is now None" in proc.stderr
    assert "Traceback" not in proc.stderr
    rc, _, err = _main(capsys, *SMALL[:3], "paper-box", *SMALL[4:], "--baseline", str(jpath))
    assert rc == 2 and "no record of this run matches the baseline" in err


# ------------------------------------------------------ the paper's policy
def test_cli_paper_policy_against_the_committed_baseline(capsys):
    """Default run (paper-sphere) beside the paper's figures, guarded by tests/data/paper_baseline.json.

    Regenerate the file after an intentional change of the policy or env with
    ``python evaluate.py --policy paper --scenario all --json tests/data/paper_baseline.json``.
    """
    pytest.importorskip("swarm_env.policies.paper")
    baseline = ROOT / "tests" / "data" / "paper_baseline.json"
    if not baseline.exists():
        pytest.skip("tests/data/paper_baseline.json not generated yet")
    # 5 %: the guard should catch real regressions, not every retuning of the policy or env.
    rc, out, err = _main(capsys, "--policy", "paper", "--baseline", str(baseline), "--tolerance", "0.05")
    assert rc == 0, err
    row = next(line for line in out.splitlines() if line.startswith("| paper "))
    assert "paper-sphere" in row and "4115" in row and "| 66 " in row


# ------------------------------------------------ issue 15: hardened CLIs
@pytest.fixture
def nothing_runs(monkeypatch):
    """Fail the test if an episode starts: input errors must be found before any runs."""
    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran before the input error was reported")

    monkeypatch.setattr(evaluate.episodes, "play_episode", refuse)


def _one_line_error(err, message):
    assert err.startswith("evaluate.py: error: "), err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_config_values_are_used_not_dropped(capsys, tmp_path):
    jpath = tmp_path / "o.json"
    rc, _, err = _main(capsys, "--policy", TEST_POLICY, "--scenario", "small-sphere",
                       "--config", "n_agents=5", "--config", "r_sc=30", "--config", "noise=0",
                       "--config", "max_steps=3", "--json", str(jpath))
    assert rc == 0, err
    (r,) = json.loads(jpath.read_text())["results"]
    assert (r["n_agents"], r["r_sc"], r["noise"], r["steps"]) == (5, 30.0, 0.0, 3)
    # The same value both ways is fine; the flag alone still works.
    rc, _, err = _main(capsys, "--policy", TEST_POLICY, "--scenario", "small-sphere",
                       "--config", "n_agents=5", "--n-agents", "5", "--max-steps", "2",
                       "--json", str(jpath))
    assert rc == 0, err
    (r,) = json.loads(jpath.read_text())["results"]
    assert (r["n_agents"], r["steps"]) == (5, 2)


@pytest.mark.parametrize("argv, message", [
    (["--config", "n_agents=abc"], "n_agents='abc' is invalid: allowed an integer >= 1"),
    (["--config", "r_sc=\"20\""], "r_sc='20' is invalid"),
    (["--config", "noise=NaN"], "noise=nan is invalid"),
    (["--config", "max_steps=0"], "max_steps=0 is invalid"),
    (["--config", "n_agents=5", "--n-agents", "6"], "--n-agents 6 and --config n_agents=5 disagree"),
    (["--n-agents", "1000000000"], "memory_cap_gib=4 is exceeded"),
    (["--config", "sense_grid=100000"], "sense_grid=100000"),
    (["--scenario", ""], "--scenario '' names no scenario"),
    (["--scenario", ",,,"], "--scenario ',,,' names no scenario"),
    (["--json", "/proc/x"], "--json '/proc/x' cannot be written"),
    (["--json", "DIR"], "is a directory"),
    (["--json", "FILE/x.json"], "which is not a directory"),
    (["--markdown", "FILE/a/b.md"], "--markdown"),
    (["--plot", "DIR/x.unknownext"], "unknown image format '.unknownext'"),
    (["--plot", "FILE/x.png"], "--plot"),
    (["--baseline", "B_INTS"], "results[0] is int: allowed an object"),
    (["--baseline", "B_TYPES"], "results[0] coverage=\"high\" is invalid"),
    (["--baseline", "B_NAN"], "results[0] coverage=nan is invalid: allowed a finite number"),
    (["--baseline", "B_SEED"], "results[0] seed=\"0\" is invalid: allowed an integer"),
    (["--baseline", "B_CONN"], "connected_all_steps=1 is invalid"),
    (["--baseline", "B_DEEP"], "is not readable JSON: maximum recursion depth"),
])
def test_bad_inputs_are_one_line_before_anything_runs(capsys, tmp_path, nothing_runs, argv,
                                                       message):
    (tmp_path / "file").write_text("x")
    good = {"scenario": "small-sphere", "policy": TEST_POLICY, "seed": 0, "coverage": 0.5}
    files = {
        "B_INTS": '{"results": [1, 2, 3]}',
        "B_TYPES": json.dumps({"results": [{**good, "coverage": "high"}]}),
        "B_NAN": json.dumps({"results": [{**good, "coverage": float("nan")}]}),
        "B_SEED": json.dumps({"results": [{**good, "seed": "0"}]}),
        "B_CONN": json.dumps({"results": [{**good, "connected_all_steps": 1}]}),
        "B_DEEP": '{"results": ' + "[" * 100_000 + "]" * 100_000 + "}",
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    subst = {"DIR": str(tmp_path), "FILE": str(tmp_path / "file"),
             **{name: str(tmp_path / name) for name in files}}

    def expand(a):
        head, sep, tail = a.partition("/")
        return subst[head] + sep + tail if head in subst else a

    argv = [expand(a) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    rc, out, err = _main(capsys, "--policy", TEST_POLICY, "--scenario", "small-sphere", *argv)
    assert rc == 2
    _one_line_error(err, message)
    if "baseline file" in message or "results[0]" in message:
        assert "baseline file" in err and str(tmp_path) in err  # names the file
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_a_good_baseline_still_loads(tmp_path):
    rec = {"scenario": "s", "policy": "p", "seed": 1, "coverage": 0.9, "completion_time_s": None,
           "connected_all_steps": True, "ars_moved": 3}
    path = tmp_path / "b.json"
    path.write_text(json.dumps({"results": [rec]}))
    assert evaluate.load_results(str(path)) == [rec]


@pytest.mark.parametrize("script", ["evaluate.py", "train.py"])
@pytest.mark.parametrize("argv", [["--seed", "abc"], ["--episodes", "1.5"], ["--bogus"], ["--seed"]],
                         ids=["seed-abc", "float-int", "bogus", "missing-value"])
def test_argparse_errors_are_one_line_exit_2_in_both_scripts(script, argv):
    if script == "train.py" and argv[0] == "--episodes":
        argv = ["--timesteps", "1.5"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)])}
    proc = subprocess.run([sys.executable, str(ROOT / script), *argv], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{script}: error: "), proc.stderr
    assert argv[0].lstrip("-").split("-")[0] in lines[0] and "Traceback" not in proc.stderr


def test_policies_get_the_leader_context_not_the_hidden_state():
    from swarm_env.policies import LeaderContext, Policy

    class Peeker(Policy):
        def act(self, observations):
            assert isinstance(self.env, LeaderContext)
            assert self.env.config.r_sc == 25.0 and self.env.shape_version >= 1
            return {a: np.zeros(5, np.float32) for a in observations}

    rec = evaluate.run_episode(Peeker(), _line_config(max_steps=3), seed=0)
    assert rec["steps"] == 3

    class Cheater(Peeker):
        def act(self, observations):
            return self.env.core.world.pos

    with pytest.raises(AttributeError, match="a controller may not read env.core"):
        evaluate.run_episode(Cheater(), _line_config(max_steps=3), seed=0)


def test_console_script_runs_both_commands():
    from pathlib import Path

    script = Path(sys.executable).parent / "swarm-env"
    if not script.exists():
        pytest.skip("swarm-env console script not installed (pip install -e . creates it)")
    ok = subprocess.run([str(script), "evaluate", "--help"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and "--scenario" in ok.stdout
    bad = subprocess.run([str(script), "nope"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown command 'nope'" in bad.stderr


@pytest.mark.slow
def test_event_scenarios_against_the_committed_baseline(capsys):
    # The timelines now run inside the env (swarm_env.scenario): the shape change and the
    # failures must still give the committed records (every guarded metric exactly).
    baseline = ROOT / "tests" / "data" / "paper_baseline.json"
    rc, out, err = _main(capsys, "--policy", "paper", "--scenario", "shape-change,failures",
                         "--baseline", str(baseline), "--tolerance", "0")
    assert rc == 0, err
    assert "2 record(s) matched, no regression" in out + err
