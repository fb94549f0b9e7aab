"""The benchmark scripts run and print their figures (smoke tests: nothing here is timed)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _run(script: str, *args: str, path: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    # (A script's own directory, not the cwd, heads sys.path: this checkout's package first.)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([*path, str(ROOT)])}
    return subprocess.run([sys.executable, str(BENCH / script), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, env=env)


def test_bench_env_prints_every_row_and_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    res = _run("bench_env.py", "--sizes", "10", "--repeats", "1", "--steps", "3", "--no-peer",
               "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "swarm N=   10 random" in res.stdout and "PettingZoo dict API alone" in res.stdout
    data = json.loads(out.read_text())
    assert {r["regime"] for r in data["swarm"]} == {"random", "motion"}
    assert data["api_floor_steps_per_s_n100"] > 0 and data["peak_traced_mib_n1000"] > 0
    # Skipped on purpose: said in the JSON, no warning.
    assert data["mpe2_simple_spread"] is None and data["peer_missing"] == "--no-peer"
    assert "warning" not in res.stderr


@pytest.mark.skipif(importlib.util.find_spec("mpe2") is None, reason="mpe2 (the dev extra) not installed")
def test_bench_env_times_the_mpe2_peer_of_this_mpe2_version(tmp_path):
    # mpe2 1.2 renamed simple_spread_v3 to _v4: the peer is found under either name.
    name = next(n for n in ("simple_spread_v4", "simple_spread_v3")
                if importlib.util.find_spec(f"mpe2.{n}") is not None)
    out = tmp_path / "bench.json"
    res = _run("bench_env.py", "--sizes", "10", "--repeats", "1", "--steps", "3", "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "MPE2 simple_spread N=100" in res.stdout and "warning" not in res.stderr
    data = json.loads(out.read_text())
    assert data["mpe2_simple_spread"]["module"] == f"mpe2.{name}" and data["peer_missing"] is None
    assert data["mpe2_simple_spread"]["env_steps_per_s"] > 0


def test_bench_env_says_loudly_when_the_peer_is_missing(tmp_path):
    # An mpe2 without either simple_spread module (a future rename).
    fake = tmp_path / "fake" / "mpe2"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('__version__ = "9.0"\n')
    out = tmp_path / "bench.json"
    res = _run("bench_env.py", "--sizes", "10", "--repeats", "1", "--steps", "3", "--json", str(out),
               path=(str(fake.parent),))
    assert res.returncode == 0, res.stderr
    why = "mpe2 9.0 has none of simple_spread_v4, simple_spread_v3"
    assert res.stderr.strip() == (f"warning: the MPE2 simple_spread peer was not timed: {why} "
                                  "(pass --no-peer to skip it on purpose)")
    data = json.loads(out.read_text())
    assert data["mpe2_simple_spread"] is None and data["peer_missing"] == why


def test_bench_step_regimes_runs_each_regime():
    res = _run("bench_step_regimes.py", "--repeats", "1", "--steps", "3", "--coverage-samples", "500")
    assert res.returncode == 0, res.stderr
    for regime in ("random", "motion", "one-mover"):
        assert regime in res.stdout


def test_coverage_accuracy_reports_errors_per_count(tmp_path):
    out = tmp_path / "acc.json"
    res = _run("coverage_accuracy.py", "--trials", "2", "--counts", "500,1000", "--json", str(out))
    assert res.returncode == 0, res.stderr
    rows = json.loads(out.read_text())
    assert {r["samples"] for r in rows} == {500, 1000}
    assert all(0.0 <= r["mean_abs_error"] <= r["max_abs_error"] <= 1.0 for r in rows)


def test_bench_recorder_prints_its_overhead():
    res = _run("bench_recorder.py", "--steps", "3", "--repeats", "1")
    assert res.returncode == 0, res.stderr
    assert "recorder:" in res.stdout and "us per step" in res.stdout


def test_profile_step_accounts_for_the_kernels():
    res = _run("profile_step.py", "--n-agents", "20", "--steps", "5")
    assert res.returncode == 0, res.stderr
    assert "move_refresh" in res.stdout and "kernels together" in res.stdout
    res = _run("profile_step.py", "--n-agents", "20", "--steps", "5", "--unfused")
    assert res.returncode == 0, res.stderr
    assert "frontier_update" in res.stdout and "move_refresh" not in res.stdout


@pytest.mark.parametrize("script, args", [
    ("profile_step.py", ["--steps", "0"]),
    ("bench_env.py", ["--repeats", "0"]),
    ("bench_cold_start.py", ["--repeats", "0"]),
    ("bench_recorder.py", ["--steps", "0"]),
    ("bench_cold_start.py", ["--against", "/nonexistent"]),
    ("bench_step_regimes.py", ["--coverage-samples", "5"]),
    ("coverage_accuracy.py", ["--counts", "a,b"]),
])
def test_benchmarks_reject_bad_arguments_without_a_traceback(script, args):
    res = _run(script, *args)
    assert res.returncode == 2 and "error:" in res.stderr and "Traceback" not in res.stderr


def test_bench_render_times_frames_and_writes_json(tmp_path):
    out = tmp_path / "render.json"
    res = _run("bench_render.py", "--sizes", "10", "--repeats", "1", "--before-repeats", "1", "--steps", "5",
               "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "N =    10" in res.stdout and "ms/frame" in res.stdout
    row = json.loads(out.read_text())["results"][0]
    assert row["n_agents"] == 10 and row["steps"] == 5 and row["after_ms"] > 0
    # The old renderer is timed where git has its revision (not in a shallow clone).
    assert ("before_ms" in row) != ("not available" in res.stderr)


def test_bench_vector_and_bench_scale_print_their_rows(tmp_path):
    out = tmp_path / "vec.json"
    res = _run("bench_vector.py", "--repeats", "1", "--steps", "1", "--batches", "1,2", "--no-peer",
               "--no-rss", "--ceiling", "--rounds", "2", "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "vector_env B=   2" in res.stdout and "single parallel_env" in res.stdout
    assert "kernels alone at B=2" in res.stdout and "round 2 of 2" in res.stdout
    assert "medians of 2 rounds" in res.stdout and "% of the bound" in res.stdout
    figures = json.loads(out.read_text())
    assert figures["rounds"] == 2 and figures["vector_of_bound"] > 0
    assert [r["num_envs"] for r in figures["vector"]] == [1, 2]
    ceiling = figures["kernels_only"]
    assert ceiling["num_envs"] == 2 and ceiling["kernel_us_alone"] > 0
    assert ceiling["kernel_us_all_cores"] > 0 and ceiling["kernels_only_agent_steps_per_s"] > 0
    res = _run("bench_scale.py", "--sizes", "20,40", "--steps", "1", "--repeats", "1")
    assert res.returncode == 0, res.stderr
    assert "vector   N=    40" in res.stdout and "time per step at N=40 / N=20" in res.stdout


def test_learned_paper_scale_scores_coverage_with_connectivity(tmp_path):
    out, md = tmp_path / "scores.json", tmp_path / "scores.md"
    res = _run("learned_paper_scale.py", "--policies", "lloyd,gas", "--scenario", "small-sphere",
               "--episodes", "2", "--max-steps", "25", "--json", str(out), "--markdown", str(md))
    assert res.returncode == 0, res.stderr
    for r in json.loads(out.read_text())["results"]:
        eps = r["episodes"]
        assert len(eps) == 2 and [e["seed"] for e in eps] == [1000, 1001]
        # An episode that lost the network at any step counts 0.
        want = sum(e["coverage"] for e in eps if e["connected_all_steps"]) / 2
        assert r["coverage_connected_mean"] == pytest.approx(want)
        assert r["connected_episodes"] == sum(e["connected_all_steps"] for e in eps)
    assert "coverage with connectivity" in md.read_text() and "coverage with connectivity" in res.stdout


def test_liveness_tabulates_outcomes_and_resumes(tmp_path):
    jsonl, summary = tmp_path / "live.jsonl", tmp_path / "live.json"
    args = ("--seeds", "1", "--policies", "concurrent", "--scenarios", "torus,hollow-box",
            "--jsonl", str(jsonl), "--summary", str(summary))
    res = _run("liveness.py", *args)
    assert res.returncode == 0, res.stderr
    assert "| concurrent | torus | 1 |" in res.stdout and "2 episodes" in res.stdout
    rows = json.loads(summary.read_text())["rows"]
    assert [(r["scenario"], r["outcomes"]) for r in rows] == [("hollow-box", {"formed": 1}),
                                                              ("torus", {"formed": 1})]
    # --resume runs nothing new and keeps the table.
    res = _run("liveness.py", *args, "--resume")
    assert res.returncode == 0 and "concurrent torus seed 0" not in res.stdout
    assert len(jsonl.read_text().splitlines()) == 2


def test_liveness_refuses_an_unknown_scenario_in_one_line():
    res = _run("liveness.py", "--scenarios", "no-such")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_bench_kernels_replays_its_recordings_and_refuses_bad_sizes(tmp_path):
    res = _run("bench_kernels.py", "--sizes", "12", "--steps", "3", "--repeats", "1",
               "--regimes", "random", "--cache", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "random-n12-split-0+3" in res.stdout and "frontier_rows" in res.stdout
    assert "random-n12-engine-0+3" in res.stdout and "move_refresh" in res.stdout
    assert "every result and argument after every call identical" in res.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["random-n12-engine-0+3.npz",
                                                          "random-n12-split-0+3.npz"]
    bad = _run("bench_kernels.py", "--sizes", "x")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
