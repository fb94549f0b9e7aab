"""Animations of recorded episodes (swarm_env.video) and evaluate.py's --replay / --video."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

import swarm_env
from swarm_env import evaluate
from swarm_env.video import write_video
from swarm_env.wrappers import RecordReplay

SMALL = ["--no-progress", "--policy", "paper", "--scenario", "small-sphere", "--n-agents", "8",
         "--max-steps", "60"]


@pytest.fixture(scope="module")
def replay():
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=8, coverage_samples=500, max_steps=50)
    rep = RecordReplay(env)
    rep.reset(seed=0)
    rng = np.random.default_rng(1)
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        rep.step(acts)
    return rep


def test_gif_has_fps_times_duration_frames_of_the_episode(replay, tmp_path):
    from PIL import Image

    path = tmp_path / "a.gif"
    assert write_video(replay, path, fps=8, duration=1.5, size=(320, 240), title="x") == 12
    with Image.open(path) as im:
        assert im.n_frames == 12 and im.size == (320, 240)
        assert im.info["duration"] == pytest.approx(125, abs=10)  # GIF delays are in 1/100 s
        im.seek(0)
        first = np.asarray(im.convert("RGB"), float)
        im.seek(11)
        last = np.asarray(im.convert("RGB"), float)
    assert first.std() > 10  # not blank
    assert (np.abs(first - last).max(axis=2) > 30).sum() > 100  # the swarm moved


def test_mp4_is_h264(replay, tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="MP4 needs the video extra (imageio-ffmpeg)")
    import imageio_ffmpeg

    path = tmp_path / "a.mp4"
    assert write_video(replay, path, fps=10, duration=1.0, size=(320, 240)) == 10
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = list(reader)
    assert meta["size"] == (320, 240) and meta["fps"] == pytest.approx(10)
    assert "h264" in meta["codec"] and len(frames) == 10


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(path="a.avi"), r"video file 'a.avi' is invalid: allowed extensions \('.gif', '.mp4'\)"),
    (dict(path="a.gif", fps=0), r"fps=0 is invalid: allowed a number > 0"),
    (dict(path="a.gif", duration=float("nan")), r"duration=nan is invalid: allowed a number > 0"),
    (dict(path="a.mp4", size=(321, 240)), r"size=\(321, 240\) is invalid for MP4"),
])
def test_bad_video_options_are_named(replay, tmp_path, kwargs, message):
    kwargs["path"] = tmp_path / kwargs["path"]
    with pytest.raises(ValueError, match=message.replace("'a.", "'" + re.escape(str(tmp_path)) + "/a.")):
        write_video(replay, **kwargs)


def test_cli_replay_and_video(capsys, tmp_path):
    html, gif = tmp_path / "r.html", tmp_path / "v.gif"
    rc = evaluate.main([*SMALL, "--replay", str(html), "--video", str(gif), "--video-fps", "5",
                        "--video-duration", "2", "--json", str(tmp_path / "o.json")])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert f"wrote {html} (" in out.out and f"wrote {gif} (" in out.out
    record = json.loads((tmp_path / "o.json").read_text())["results"][0]
    text = html.read_text(encoding="utf-8")
    data = json.loads(re.search(r'type="application/json">(.*?)</script>', text, re.S).group(1))
    # The replay's chart carries the record's coverage (the recorder's estimate).
    assert data["final"]["coverage"] == pytest.approx(record["coverage"], abs=1e-12)
    assert data["final"]["step"] == record["steps"] == 60
    assert "paper / small-sphere (seed 0, N = 8)" in data["title"]
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 10


def test_cli_names_one_file_per_episode(capsys, tmp_path):
    rc = evaluate.main([*SMALL, "--episodes", "2", "--replay", str(tmp_path / "r.html")])
    assert rc == 0, capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["r-paper-small-sphere-s0.html", "r-paper-small-sphere-s1.html"]


def test_cli_bad_video_is_an_input_error_before_the_episode(capsys, tmp_path):
    rc = evaluate.main([*SMALL, "--max-steps", "100000", "--video", str(tmp_path / "v.avi")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip().splitlines() == [
        f"evaluate.py: error: --video: video file '{tmp_path / 'v.avi'}' is invalid: allowed extensions "
        "('.gif', '.mp4')"]
