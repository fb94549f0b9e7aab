"""Sweeps of evaluate.py: --workers N on Ray, --resume of a killed sweep, --grid cells.

The Ray tests start a local Ray instance of 2 CPUs. `make setup` installs Ray
(the ``ray`` extra), so in CI (``CI`` set) a missing Ray fails them instead of
skipping them.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_env import evaluate

ROOT = Path(__file__).resolve().parents[1]
# 2 policies x 2 scenarios x 2 seeds, small N: seconds.
SWEEP = ["--policy", "paper,random", "--scenario", "small-sphere,curriculum", "--episodes", "2",
         "--config", "n_agents=8", "--config", "max_steps=50"]


def _ray():
    if os.environ.get("CI"):
        import ray  # installed by `make setup`: its absence is a failure in CI

        return ray
    return pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")


def _main(capsys, *argv):
    rc = evaluate.main(["--no-progress", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _records(path: Path, drop=("wall_time_s",)) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in drop}
            for r in json.loads(path.read_text())["results"]]


def test_workers_2_on_ray_gives_the_serial_records(capsys, tmp_path):
    _ray()
    serial, parallel = tmp_path / "serial.json", tmp_path / "parallel.json"
    rc, _, err = _main(capsys, *SWEEP, "--json", str(serial))
    assert rc == 0, err
    rc, out, err = _main(capsys, *SWEEP, "--json", str(parallel), "--workers", "2")
    assert rc == 0, err
    a, b = _records(serial), _records(parallel)
    assert len(a) == 8
    # Same records in the same (policy, scenario, seed) order, whatever order the tasks ended in.
    assert [(r["policy"], r["scenario"], r["seed"]) for r in b] == \
        [(p, s, seed) for p in ("paper", "random") for s in ("small-sphere", "curriculum") for seed in (0, 1)]
    assert a == b
    assert not (tmp_path / "parallel.json.part").exists()
    assert "| random | curriculum" in out


def test_a_killed_sweep_resumes_to_the_uninterrupted_records(capsys, tmp_path):
    # random's episodes (first in the order) take about a second each at max_steps=400.
    argv = ["--policy", "random,paper", "--scenario", "small-sphere", "--episodes", "4",
            "--config", "n_agents=8", "--config", "max_steps=400"]
    whole, killed = tmp_path / "whole.json", tmp_path / "killed.json"
    rc, _, err = _main(capsys, *argv, "--json", str(whole))
    assert rc == 0, err
    part = Path(str(killed) + ".part")
    proc = subprocess.Popen([sys.executable, str(ROOT / "evaluate.py"), "--no-progress", *argv,
                             "--json", str(killed)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        # The header line and two records: two episodes done, six to go.
        while not (part.exists() and part.read_text().count("\n") >= 3):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline, "no record written in 120 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert not killed.exists()
    lines = part.read_text().splitlines()
    assert "sweep" in json.loads(lines[0]) and 2 <= len(lines) - 1 < 8
    # A record cut short by the kill is dropped and its episode run again.
    with open(part, "a", encoding="utf-8") as fh:
        fh.write('{"scenario": "small-sph')
    rc, _, err = _main(capsys, *argv, "--json", str(killed), "--resume")
    assert rc == 0, err
    assert _records(killed) == _records(whole)
    assert not part.exists()
    # The first run's records were kept, not run again: their wall times are those of the part file.
    done = {(r["policy"], r["seed"]): r["wall_time_s"] for r in map(json.loads, lines[1:])}
    again = {(r["policy"], r["seed"]): r["wall_time_s"] for r in _records(killed, drop=())}
    assert all(again[k] == v for k, v in done.items())


def test_resume_of_a_finished_sweep_runs_only_the_new_seeds(capsys, tmp_path, monkeypatch):
    base = ["--policy", "random", "--scenario", "curriculum", "--config", "n_agents=5",
            "--config", "max_steps=20", "--json", str(tmp_path / "o.json")]
    assert _main(capsys, *base, "--episodes", "2")[0] == 0
    first = _records(tmp_path / "o.json", drop=())
    ran = []
    real = evaluate.play_episode
    monkeypatch.setattr(evaluate.episodes, "play_episode", lambda *a, **k: ran.append(a[2]) or real(*a, **k))
    assert _main(capsys, *base, "--episodes", "3", "--resume")[0] == 0
    assert ran == [2]
    after = _records(tmp_path / "o.json", drop=())
    assert after[:2] == first and [r["seed"] for r in after] == [0, 1, 2]
    # Other settings for the same scenario: refused, naming the key.
    rc, _, err = _main(capsys, *base[:-6], "--config", "n_agents=6", *base[-4:], "--resume")
    assert rc == 2 and "n_agents" in err and err.count("\n") == 1


def test_grid_gives_one_cell_per_value(capsys, tmp_path):
    jpath = tmp_path / "g.json"
    rc, out, err = _main(capsys, "--policy", "random", "--scenario", "curriculum", "--config", "n_agents=5",
                         "--config", "max_steps=20", "--grid", "noise=0,0.5", "--grid", "r_sc=20,30",
                         "--json", str(jpath))
    assert rc == 0, err
    recs = _records(jpath)
    assert [r["scenario"] for r in recs] == ["curriculum[noise=0,r_sc=20]", "curriculum[noise=0,r_sc=30]",
                                             "curriculum[noise=0.5,r_sc=20]", "curriculum[noise=0.5,r_sc=30]"]
    assert [(r["noise"], r["r_sc"]) for r in recs] == [(0, 20), (0, 30), (0.5, 20), (0.5, 30)]
    assert "curriculum[noise=0.5,r_sc=30]" in out


@pytest.mark.parametrize("argv, message", [
    (["--grid", "noise"], "KEY=V1,V2"),
    (["--grid", "noise=0,0"], "repeats a value"),
    (["--grid", "noise=0,1", "--noise", "1"], "--grid noise and a fixed noise"),
    (["--grid", "noise=-1,1"], "noise"),
    (["--resume"], "--resume needs --json"),
    (["--workers", "0"], "--workers=0"),
    (["--ray-address", "auto"], "--ray-address needs --workers"),
    (["--workers", "2", "--plot", "PLOT"], "--plot needs every episode run here"),
])
def test_sweep_input_errors_are_one_line(capsys, tmp_path, argv, message):
    argv = [str(tmp_path / "p.png") if a == "PLOT" else a for a in argv]
    rc, _, err = _main(capsys, "--policy", "random", "--scenario", "curriculum", *argv)
    assert rc == 2 and message in err and err.count("\n") == 1, err


def test_workers_without_ray_says_how_to_install_it(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    rc, _, err = _main(capsys, "--policy", "random", "--scenario", "curriculum", "--workers", "2")
    assert rc == 2 and "pip install -e '.[ray]'" in err and err.count("\n") == 1, err


def test_bench_sweep_prints_the_speed_up_of_identical_records(tmp_path):
    _ray()
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_sweep.py"), "--policy", "random",
                           "--scenario", "curriculum", "--episodes", "2", "--max-steps", "20",
                           "--json", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "speed-up:" in proc.stdout and "records identical" in proc.stdout
    data = json.loads(out.read_text())
    assert data["records_identical"] and data["serial_s"] > 0 and data["parallel_s"] > 0


def test_resume_on_ray_runs_only_the_missing_episodes(capsys, tmp_path):
    _ray()
    whole, part_run = tmp_path / "whole.json", tmp_path / "resumed.json"
    assert _main(capsys, *SWEEP, "--json", str(whole))[0] == 0
    data = json.loads(whole.read_text())
    # What a sweep killed after three episodes leaves: the header and three records.
    lines = [json.dumps({"sweep": data["sweep"]}), *(json.dumps(r) for r in data["results"][:3])]
    Path(str(part_run) + ".part").write_text("\n".join(lines) + "\n")
    rc, _, err = _main(capsys, *SWEEP, "--json", str(part_run), "--resume", "--workers", "2")
    assert rc == 0, err
    resumed = json.loads(part_run.read_text())["results"]
    assert resumed[:3] == data["results"][:3]  # kept as they were, wall times included
    assert _records(part_run) == _records(whole)
