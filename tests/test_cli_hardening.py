"""evaluate.py hardened (issues 24 and 25): results never lost or mixed, exit codes, user files.

Each test builds a tiny bad case (a few ARs, a few steps) and matches the
message. The CLI runs in-process (``evaluate.main``) where only its output
matters, and as a process where the exit status, a signal or the current
directory does.
"""

from __future__ import annotations

import functools
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import trimesh

from swarm_env import evaluate
from swarm_env.evaluate import cli, outputs, sweep

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--policy", "random", "--scenario", "small-sphere", "--n-agents", "5", "--max-steps", "5"]

# A user's own file: a policy that is fine, one that raises, ones that return bad actions, a scenario.
USER_MODULE = textwrap.dedent('''
    import numpy as np
    from swarm_env import Scenario
    from swarm_env.geometry import Sphere


    class MyPolicy:
        name = "mine"

        def reset(self, env, seed=None):
            self.env = env

        def act(self, observations):
            return {a: np.zeros(5, np.float32) for a in self.env.agents}


    def helper():
        return 1 / 0


    class Raises(MyPolicy):
        def act(self, observations):
            return helper()


    class WrongShape(MyPolicy):
        def act(self, observations):
            return {a: np.zeros(4) for a in self.env.agents}


    class Missing(MyPolicy):
        def act(self, observations):
            return {a: np.zeros(5) for a in self.env.agents[:1]}


    class NaNs(MyPolicy):
        def act(self, observations):
            return {a: np.full(5, np.nan) for a in self.env.agents}


    class NeedsArgs(MyPolicy):
        def __init__(self, speed):
            self.speed = speed


    class WithModel(MyPolicy):
        def __init__(self, model):
            self.model = model


    class NoAct:
        def reset(self, env, seed=None):
            pass


    class Empty:
        pass


    NOT_A_CLASS = 3


    class SecondEpisodeRaises(MyPolicy):
        def reset(self, env, seed=None):
            if seed == 1:
                raise RuntimeError("seed 1 is not my day")
            super().reset(env, seed)


    class MyScenario(Scenario):
        def __init__(self):
            super().__init__("my-scenario", {"shape": Sphere(20.0), "n_agents": 5, "r_sc": 25.0,
                                             "max_steps": 4, "coverage_samples": 500})
''')


@pytest.fixture
def user_dir(tmp_path):
    """A folder holding ``my_file.py`` (the module above), not on the Python path."""
    (tmp_path / "my_file.py").write_text(USER_MODULE)
    yield tmp_path
    sys.modules.pop("my_file", None)


@pytest.fixture
def nothing_runs(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran before the error was reported")

    monkeypatch.setattr(evaluate.episodes, "play_episode", refuse)


def _main(capsys, *argv):
    rc = evaluate.main(["--no-progress", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _proc(*argv, cwd=ROOT, entry=None, timeout=120):
    """evaluate.py as a process; PYTHONPATH holds neither the tests nor ``cwd``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = entry or [sys.executable, str(ROOT / "evaluate.py")]
    return subprocess.run([*cmd, "--no-progress", *argv], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


def _one_line(err: str, pattern: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(pattern, lines[0]), err


# ------------------------------------------------ results never lost or mixed
def test_a_second_run_on_a_held_json_is_refused(capsys, tmp_path, nothing_runs):
    jpath = tmp_path / "o.json"
    with outputs.OutputLocks([("--json", str(jpath))]):
        rc, _, err = _main(capsys, *TINY, "--json", str(jpath))
    assert rc == 2
    _one_line(err, r"--json '.*o\.json' is being written by another run \(pid \d+, lock .*o\.json\.lock'\)")
    assert not jpath.exists() and not Path(str(jpath) + ".part").exists()


def test_two_runs_on_one_json_keep_every_record(capsys, tmp_path):
    jpath = tmp_path / "o.json"
    argv = ["--policy", "random", "--scenario", "small-sphere", "--n-agents", "8", "--max-steps", "300",
            "--episodes", "4", "--json", str(jpath)]
    first = subprocess.Popen([sys.executable, str(ROOT / "evaluate.py"), "--no-progress", *argv],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = Path(str(jpath) + ".part")
    deadline = time.monotonic() + 120
    while not part.exists():
        assert first.poll() is None and time.monotonic() < deadline, first.communicate()
        time.sleep(0.02)
    rc, _, err = _main(capsys, *argv)  # the second run, while the first is writing
    assert rc == 2 and "is being written by another run" in err
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert [r["seed"] for r in json.loads(jpath.read_text())["results"]] == [0, 1, 2, 3]
    assert not part.exists() and not Path(str(jpath) + ".lock").exists()


def test_a_json_through_a_symbolic_link_is_one_path(capsys, tmp_path):
    real, link = tmp_path / "real.json", tmp_path / "link.json"
    real.write_text("{}")
    link.symlink_to(real)
    with outputs.OutputLocks([("--json", str(real))]):
        rc, _, err = _main(capsys, *TINY, "--json", str(link))
    assert rc == 2 and "is being written by another run" in err
    assert _main(capsys, *TINY, "--json", str(link))[0] == 0
    assert link.is_symlink() and json.loads(real.read_text())["results"][0]["policy"] == "random"


def test_json_and_markdown_on_one_path_are_refused(capsys, tmp_path, nothing_runs):
    path = tmp_path / "out"
    rc, _, err = _main(capsys, *TINY, "--json", str(path), "--markdown", str(tmp_path / "." / "out"))
    assert rc == 2
    _one_line(err, r"--json and --markdown name the same file")
    assert list(tmp_path.iterdir()) == []


def test_resume_refuses_another_mesh_of_the_same_file_name(capsys, tmp_path):
    stl, jpath = tmp_path / "part.stl", tmp_path / "o.json"
    trimesh.creation.icosphere(subdivisions=2, radius=30.0).export(stl)
    argv = ["--policy", "random", "--shape", str(stl), "--rsc", "40", "--n-agents", "3",
            "--max-steps", "3", "--json", str(jpath)]
    assert _main(capsys, *argv)[0] == 0
    assert _main(capsys, *argv, "--episodes", "2", "--resume")[0] == 0  # the same mesh: resumed
    trimesh.creation.icosphere(subdivisions=2, radius=20.0).export(stl)  # same name, other mesh
    rc, _, err = _main(capsys, *argv, "--episodes", "3", "--resume")
    assert rc == 2
    _one_line(err, r"ran scenario 'mesh:part\.stl' with other settings \(shape\)")
    assert len(json.loads(jpath.read_text())["results"]) == 2


def test_sweep_settings_hash_a_mesh_by_content_not_file_name(tmp_path):
    from swarm_env.geometry import as_shape

    a, b = tmp_path / "a.stl", tmp_path / "b.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=30.0).export(a)
    trimesh.creation.icosphere(subdivisions=2, radius=30.0).export(b)
    sa, sb = (sweep.sweep_settings({"shape": as_shape(str(p), "--shape")}) for p in (a, b))
    assert sa == sb and re.fullmatch(r"<MeshShape [0-9a-f]{16}>", sa["shape"])
    trimesh.creation.icosphere(subdivisions=2, radius=31.0).export(b)
    assert sweep.sweep_settings({"shape": as_shape(str(b), "--shape")}) != sa


def test_sweep_settings_tell_functions_apart():
    def one(x):
        return x

    def two(x):
        return -x

    a, b = sweep.sweep_settings({"f": one}), sweep.sweep_settings({"f": two})
    assert a != b and a == sweep.sweep_settings({"f": one})


def test_baseline_of_another_config_is_not_matched(capsys, tmp_path):
    jpath = tmp_path / "base.json"
    assert _main(capsys, *TINY, "--json", str(jpath))[0] == 0
    assert _main(capsys, *TINY, "--baseline", str(jpath))[0] == 0
    # A key the records do not state: only the full settings of the baseline's "sweep" tell.
    rc, _, err = _main(capsys, *TINY, "--config", "coverage_samples=1000", "--baseline", str(jpath))
    assert rc == 2
    assert re.search(r"note: not compared with the baseline, run with another config: "
                     r"scenario=small-sphere policy=random seed=0 \(coverage_samples\)", err), err
    assert re.search(r"error: no record of this run matches the baseline .* and config", err), err
    # A baseline written without settings: the records' own config fields still count.
    data = json.loads(jpath.read_text())
    del data["sweep"]
    jpath.write_text(json.dumps(data))
    rc, _, err = _main(capsys, *TINY[:5], "6", *TINY[6:], "--baseline", str(jpath))
    assert rc == 2 and "(n_agents)" in err


def test_resume_and_baseline_tell_models_apart_by_content(capsys, tmp_path, user_dir, monkeypatch):
    monkeypatch.chdir(user_dir)
    (user_dir / "a.bin").write_bytes(b"weights A")
    (user_dir / "b.bin").write_bytes(b"weights B")
    jpath = tmp_path / "o.json"
    argv = ["--policy", "my_file:WithModel", *TINY[2:], "--json", str(jpath)]
    assert _main(capsys, *argv, "--model", "a.bin")[0] == 0
    (rec,) = json.loads(jpath.read_text())["results"]
    assert re.fullmatch(r"[0-9a-f]{16}", rec["model_sha256"])
    rc, _, err = _main(capsys, *argv, "--model", "b.bin", "--episodes", "2", "--resume")
    assert rc == 2
    _one_line(err, r"--resume: '.*o\.json' ran policy 'my_file:WithModel' with another --model")
    assert _main(capsys, *argv, "--model", "a.bin", "--episodes", "2", "--resume")[0] == 0
    rc, _, err = _main(capsys, "--policy", "my_file:WithModel", *TINY[2:], "--model", "b.bin",
                       "--baseline", str(jpath))
    assert rc == 2 and "(model_sha256)" in err


@pytest.mark.parametrize("argv, pattern", [
    (["--config", "scenario=paper-box"], r"--config 'scenario=paper-box': scenario is not a config key: "
                                         r"give the scenarios as --scenario A,B"),
    (["--grid", "scenario=paper-box,small-sphere"], r"--grid scenario=\.\.\.: scenario is not a config key"),
    (["--grid", "seed=1,2"], r"--grid seed=\.\.\.: seed is not a config key: give the seeds as --seed S"),
])
def test_scenario_and_seed_as_config_keys_are_refused(capsys, nothing_runs, argv, pattern):
    rc, _, err = _main(capsys, *TINY, *argv)
    assert rc == 2
    _one_line(err, pattern)


def test_resume_from_a_json_missing_fields_is_refused_up_front(capsys, tmp_path, nothing_runs):
    jpath = tmp_path / "o.json"
    jpath.write_text(json.dumps({"results": [{"scenario": "small-sphere", "policy": "random", "seed": 0}],
                                 "sweep": {}}))
    rc, _, err = _main(capsys, *TINY, "--episodes", "2", "--json", str(jpath), "--resume")
    assert rc == 2
    _one_line(err, r"--resume: '.*o\.json' results\[0\] lacks coverage, connected_all_steps, ars_moved, "
                   r"total_path_m, wall_time_s .*: drop --resume")


def test_an_error_after_the_episodes_keeps_their_records(capsys, tmp_path, monkeypatch):
    # A failure of this package's own code (no frame of a user's file: the whole traceback).
    monkeypatch.setattr(cli, "results_table", functools.partial(json.loads, "{"))
    jpath = tmp_path / "o.json"
    with pytest.raises(TypeError):
        _main(capsys, *TINY, "--episodes", "2", "--json", str(jpath))
    assert [r["seed"] for r in json.loads(jpath.read_text())["results"]] == [0, 1]
    assert not Path(str(jpath) + ".lock").exists()


def test_user_code_raising_midway_keeps_the_finished_episodes(capsys, tmp_path, user_dir, monkeypatch):
    monkeypatch.chdir(user_dir)
    jpath = tmp_path / "o.json"
    argv = ["--scenario", "small-sphere", "--n-agents", "5", "--max-steps", "3", "--episodes", "3",
            "--json", str(jpath)]
    rc, _, err = _main(capsys, "--policy", "my_file:SecondEpisodeRaises", *argv)
    assert rc == 3
    first = err.strip().splitlines()[0]
    assert re.search(r"error: user code raised RuntimeError: seed 1 is not my day; the 1 finished "
                     r"episode\(s\) are kept in .*o\.json\.part: run the same command with --resume", first)
    rc, _, err = _main(capsys, "--policy", "my_file:SecondEpisodeRaises", *argv[:-3], "1", *argv[-2:],
                       "--resume")
    assert rc == 0, err  # seed 0 kept, nothing else asked
    assert [r["seed"] for r in json.loads(jpath.read_text())["results"]] == [0]


# ------------------------------------------------------------- exit codes
def test_help_and_docstring_list_the_exit_codes():
    help_text = evaluate.build_parser().format_help()
    for text in (" ".join(help_text.split()), " ".join((evaluate.__doc__ or "").split())):
        for code in ("0", "1", "2", "3", "130"):
            assert re.search(rf"\b{code}\b", text)
        assert "interrupted" in text and "--resume" in text and "regression" in text


def test_user_policy_that_raises_exits_3_with_its_frames_only(user_dir):
    proc = _proc("--policy", "my_file:Raises", "--scenario", "small-sphere", "--n-agents", "5",
                 "--max-steps", "3", cwd=user_dir)
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[0] == "evaluate.py: error: user code raised ZeroDivisionError: division by zero"
    assert lines[1].startswith("Traceback (the user's code")
    assert proc.stderr.count("Traceback") == 1 and "my_file.py" in proc.stderr
    assert "swarm_env" not in proc.stderr and "in helper" in proc.stderr
    assert lines[-1].strip().startswith("return 1 / 0") or "^" in lines[-1]
    assert len(lines) <= 8


def test_syntax_error_in_a_user_module_exits_3_before_any_episode(tmp_path):
    (tmp_path / "broken.py").write_text("class P:\n    def act(self, obs)\n        return obs\n")
    proc = _proc("--policy", "broken:P", "--scenario", "small-sphere", cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    assert re.match(r"evaluate.py: error: user code raised SyntaxError: .*broken\.py.*line 2",
                    proc.stderr), proc.stderr
    assert proc.stderr.count("SyntaxError") == 2 and "Traceback" not in proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize("cls, pattern", [
    ("WrongShape", r"action for 'u_1' has shape \(4,\): allowed \(5,\)"),
    ("Missing", r"no action for 'u_2' and 3 more: give one for every agent"),
    ("NaNs", r"action for 'u_1' contains NaN or inf"),
])
def test_user_policy_returning_bad_actions_exits_3(capsys, user_dir, monkeypatch, cls, pattern):
    monkeypatch.chdir(user_dir)
    rc, _, err = _main(capsys, "--policy", f"my_file:{cls}", *TINY[2:])
    assert rc == 3
    _one_line(err, rf"error: policy 'my_file:{cls}' returned bad actions at step 1: {pattern}")


def test_ctrl_c_exits_130_with_one_line_and_the_resume_hint(tmp_path):
    jpath = tmp_path / "o.json"
    proc = subprocess.Popen([sys.executable, str(ROOT / "evaluate.py"), "--no-progress", "--policy",
                             "random", "--scenario", "small-sphere", "--n-agents", "8", "--max-steps",
                             "2000", "--episodes", "50", "--json", str(jpath)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = Path(str(jpath) + ".part")
    deadline = time.monotonic() + 120
    while not (part.exists() and part.read_text().count("\n") >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    # (A bound on a hang, not a timing: a loaded machine may take long to wind down.)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    _one_line(err, r"^evaluate.py: interrupted; the \d+ finished episode\(s\) are kept in .*o\.json\.part: "
                   r"run the same command with --resume")
    assert part.exists() and not jpath.exists() and not Path(str(jpath) + ".lock").exists()


# -------------------------------------------------------------- user files
def _entry_points():
    points = {"evaluate.py": [sys.executable, str(ROOT / "evaluate.py")],
              "-m": [sys.executable, "-m", "swarm_env.evaluate"]}
    script = Path(sys.executable).parent / "swarm-env"
    if script.exists():
        points["swarm-env"] = [str(script), "evaluate"]
    return points


@pytest.mark.parametrize("entry", ["evaluate.py", "-m", "swarm-env"])
def test_user_files_resolve_from_the_current_directory(user_dir, entry):
    points = _entry_points()
    if entry not in points:
        pytest.skip("swarm-env console script not installed (pip install -e . creates it)")
    proc = _proc("--policy", "my_file:MyPolicy", "--scenario", "my_file:MyScenario", cwd=user_dir,
                 entry=points[entry])
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"\| my_file:MyPolicy \| my-scenario \| 1 ", proc.stdout), proc.stdout


def test_user_files_by_path_from_elsewhere(user_dir, tmp_path_factory):
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    spec = str(user_dir / "my_file.py")
    proc = _proc("--policy", f"{spec}:MyPolicy", "--scenario", f"{spec}:MyScenario", cwd=elsewhere)
    assert proc.returncode == 0, proc.stderr
    assert "my-scenario" in proc.stdout


@pytest.mark.parametrize("argv, pattern", [
    (["--policy", "nope_file:P"], r"policy 'nope_file:P' could not be loaded \(nope_file\): no module "
                                  r"'nope_file' in the current directory \(.+\) or on the Python path"),
    (["--scenario", "nope_file:S"], r"scenario 'nope_file:S' could not be loaded \(nope_file\): no module "
                                    r"'nope_file' in the current directory"),
    (["--policy", "sub/missing.py:P"], r"policy 'sub/missing.py:P': file 'sub/missing.py' does not exist "
                                       r"\(looked at .+/sub/missing\.py\)"),
    (["--policy", "my_file:Nope"], r"module my_file has no Nope"),
    (["--policy", "my_file:NeedsArgs"], r"policy 'my_file:NeedsArgs' could not be constructed: .*"
                                        r"missing 1 required positional argument: 'speed'"),
    (["--policy", "my_file:NoAct"], r"policy 'my_file:NoAct' has no act\(\) method"),
    (["--policy", "my_file:Empty"], r"policy 'my_file:Empty' has no reset\(\) or act\(\) method"),
    (["--policy", "my_file:NOT_A_CLASS"], r"policy 'my_file:NOT_A_CLASS' is int, not a class"),
])
def test_user_file_errors_say_where_they_looked(capsys, user_dir, monkeypatch, nothing_runs, argv, pattern):
    monkeypatch.chdir(user_dir)
    full = [*TINY, *argv] if argv[0] == "--policy" else ["--policy", "random", *argv]
    rc, _, err = _main(capsys, *full)
    assert rc == 2
    _one_line(err, pattern)


# --------------------------------------------------------- smaller fixes
@pytest.mark.parametrize("flag, expected", [("--policy", ["paper", "random", "gas"]),
                                            ("--scenario", ["paper-sphere", "paper-box", "failures"])])
def test_list_prints_the_names_and_exits_0(capsys, flag, expected):
    rc, out, err = _main(capsys, flag, "list")
    assert rc == 0 and err == ""
    names = out.split()
    assert all(name in names for name in expected)


def test_a_shortened_video_says_so(capsys, tmp_path):
    pytest.importorskip("PIL")
    gif = tmp_path / "v.gif"
    rc, _, err = _main(capsys, *TINY, "--video", str(gif), "--video-fps", "10", "--video-duration", "20")
    assert rc == 0, err
    assert re.search(r"note: .*v\.gif is 0\.6 s, shorter than --video-duration 20: the episode recorded 6 "
                     r"states \(200 frames asked at 10 fps\)", err), err
    assert gif.exists()


def test_user_code_raising_on_a_ray_worker_exits_3(user_dir):
    pytest.importorskip("ray")
    proc = _proc("--policy", "my_file:Raises", "--scenario", "small-sphere", "--n-agents", "5",
                 "--max-steps", "3", "--episodes", "2", "--workers", "2", cwd=user_dir, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert "evaluate.py: error: user code raised ZeroDivisionError: division by zero" in proc.stderr
    assert "my_file.py" in proc.stderr and "in helper" in proc.stderr and "Traceback (most" not in proc.stderr


def test_an_unreachable_ray_address_fails_fast(capsys, nothing_runs):
    pytest.importorskip("ray")
    t0 = time.monotonic()
    rc, _, err = _main(capsys, *TINY, "--workers", "2", "--ray-address", "127.0.0.1:1")
    assert rc == 2 and time.monotonic() - t0 < 30
    _one_line(err, r"--ray-address '127\.0\.0\.1:1': no Ray cluster answers there \(.*; waited at most 5 s\)")


def test_ray_init_that_never_joins_is_given_up(tmp_path):
    """Something that is not a Ray head listens: ray.init would retry for many minutes."""
    pytest.importorskip("ray")
    code = textwrap.dedent(f'''
        import socket, sys
        from swarm_env.evaluate import main, sweep
        sweep.RAY_INIT_TIMEOUT_S = 3.0
        server = socket.socket()
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        port = server.getsockname()[1]
        sys.exit(main(["--no-progress", *{TINY!r}, "--workers", "2", "--ray-address", f"127.0.0.1:{{port}}"]))
    ''')
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert time.monotonic() - t0 < 60
    # (Ray's own C++ log lines come before the CLI's line, and its threads may add some after it.)
    ours = [line for line in proc.stderr.splitlines() if "error: Ray could not start" in line]
    assert len(ours) == 1, proc.stderr
    assert re.search(r"error: Ray could not start \(--ray-address 127\.0\.0\.1:\d+\): no Ray cluster joined "
                     r"within 3 s", ours[0]), proc.stderr


@pytest.mark.parametrize("argv, pattern", [
    (["--seed", "-1"], r"--seed=-1 is invalid: allowed an integer >= 0"),
    (["--seed", "1.5"], r"argument --seed: invalid int value: '1\.5'"),
    (["--seed", "one"], r"argument --seed: invalid int value: 'one'"),
    (["--episodes", "1000000000"], r"--episodes=1000000000 is invalid: allowed an integer in \[1, 1000000\]"),
])
def test_bad_seeds_are_one_line_exit_2(capsys, nothing_runs, argv, pattern):
    try:
        rc = evaluate.main(["--no-progress", *TINY, *argv])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    _one_line(err, pattern)
