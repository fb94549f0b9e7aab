"""RecordReplay: what the replay file holds, decoded independently of the viewer."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import swarm_env
from swarm_env.geometry import Box
from swarm_env.wrappers import MetricsRecorder, RecordReplay


def _decode(data: dict) -> tuple[np.ndarray, np.ndarray, list[set[tuple[int, int]]]]:
    """Absolute positions (F, n, 3), states (F, n) and link sets of every frame of a replay."""
    n, q, origin = data["n_slots"], data["q"], np.asarray(data["origin"])
    fr = data["frames"]
    qpos = np.zeros((n, 3), dtype=np.int64)
    codes = np.zeros(n, dtype=np.int64)
    keys: set[int] = set()
    pos_out, codes_out, links_out = [], [], []
    for f in range(len(fr["step"])):
        d = np.asarray(fr["pos"][f], dtype=np.int64).reshape(-1, 4)
        qpos[d[:, 0]] += d[:, 1:]
        s = np.asarray(fr["state"][f], dtype=np.int64).reshape(-1, 2)
        codes[s[:, 0]] = s[:, 1]
        keys -= set(fr["edges_del"][f])
        keys |= set(fr["edges_add"][f])
        pos_out.append(origin + q * qpos)
        codes_out.append(codes.copy())
        links_out.append({(k // n, k % n) for k in keys})
    return np.array(pos_out), np.array(codes_out), links_out


def _truth(env) -> tuple[np.ndarray, np.ndarray, set[tuple[int, int]]]:
    w = env.unwrapped.core.world
    codes = np.where(w.alive, np.where(w.sensing, 2, 1), np.where(w.destroyed, 3, 0))
    codes[0] = 4
    return w.pos.copy(), codes, {tuple(sorted(map(int, e))) for e in env.unwrapped.core.network.edges}


@pytest.fixture
def recorded(rng):
    """A small episode with random actions, a failure and a shape change; truth kept per step."""
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=10, coverage_samples=500,
                                 max_steps=60)
    rep = RecordReplay(env)
    rep.reset(seed=3)
    truth = [_truth(env)]
    infos = None
    for k in range(60):
        acts = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        for a in env.agents:
            acts[a][3] = 1.0 if rng.random() < 0.2 else 0.0
        _, _, _, _, infos = rep.step(acts)
        truth.append(_truth(env))  # what the step left; events between steps show at the next one
        if not env.agents:
            break
        if k == 20:
            env.destroy(["u_4"])
        if k == 40:
            env.set_shape(Box((50.0, 30.0, 30.0)))
    return rep, truth, next(iter(infos.values()))


def test_every_frame_decodes_to_the_recorded_state(recorded):
    rep, truth, info = recorded
    data = rep.replay_data(max_frames=10_000)
    pos, codes, links = _decode(data)
    assert len(pos) == len(truth) == rep.n_records
    for f, (p, c, e) in enumerate(truth):
        used = c != 0
        # Quantised to the scene / 20,000 grid: off by at most half a grid step per axis.
        assert np.abs(pos[f][used] - p[used]).max() <= data["q"] / 2 + 1e-9, f
        np.testing.assert_array_equal(codes[f], c, err_msg=f"frame {f}")
        assert links[f] == e, f
    assert 3 in codes[-1] and codes[-1][3] == 3  # u_4 failed, drawn where it was destroyed
    assert [s["record"] for s in data["shapes"]] == [0, 42]  # the sphere, then the box (next step)
    assert data["frames"]["shape"][-1] == 1
    assert data["final"]["coverage"] == info["coverage"]
    assert data["frames"]["coverage"][-1] == pytest.approx(info["coverage"], abs=1e-5)


def test_subsampling_keeps_the_last_frame_and_shape_changes(recorded):
    rep, truth, info = recorded
    data = rep.replay_data(max_frames=8)
    steps = data["frames"]["step"]
    stride = data["stride"]
    assert stride == -(-len(truth) // 8)
    assert steps[0] == 0 and steps[-1] == len(truth) - 1
    assert 42 in steps  # the first step with the new shape
    assert len(steps) <= 8 + 2
    pos, codes, links = _decode(data)
    # Deltas are relative to the previous *kept* frame: the last frame is still exact.
    p, c, e = truth[-1]
    used = c != 0
    assert np.abs(pos[-1][used] - p[used]).max() <= data["q"] / 2 + 1e-9
    np.testing.assert_array_equal(codes[-1], c)
    assert links[-1] == e


def test_html_is_self_contained_and_holds_the_data(recorded, tmp_path):
    rep, _, _ = recorded
    path = tmp_path / "sub" / "r.html"
    size = rep.write_html(path, title="a <test> & more")
    text = path.read_text(encoding="utf-8")
    assert size == path.stat().st_size
    assert "<title>a &lt;test&gt; &amp; more</title>" in text
    # Nothing fetched: no external scripts, styles, images or fetch() calls.
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", text)
    assert "fetch(" not in text and "import(" not in text
    blob = re.search(r'<script id="replay-data" type="application/json">(.*?)</script>', text, re.S)
    data = json.loads(blob.group(1))
    assert data["format"] == "swarm-env-replay/1" and data["records"] == rep.n_records


def test_long_episodes_stay_small(tmp_path):
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=30, coverage_samples=500,
                                 max_steps=6000, terminate_on_cover=False)
    rep = MetricsRecorder(RecordReplay(env, max_frames=600))
    rep.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.3, 0.3, (6000, 30, 5)).astype(np.float32)
    acts[..., 3:] = 0.0
    k = 0
    while env.agents:
        env_acts = dict(zip(env.agents, acts[k]))
        rep.step(env_acts)
        k += 1
    inner = rep.env
    assert inner.n_records == 6001
    size = inner.write_html(tmp_path / "long.html")
    data = inner.replay_data()
    assert len(data["frames"]["step"]) <= 601 and data["frames"]["step"][-1] == 6000
    assert len(data["chart"]["t"]) <= 2001
    # 30 ARs moving at every step for 6,000 steps: well under a megabyte.
    assert size < 1_000_000


def test_record_replay_validates_its_arguments():
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=5, coverage_samples=500)
    with pytest.raises(ValueError, match=r"max_frames=1 is invalid: allowed an integer >= 2"):
        RecordReplay(env, max_frames=1)
    with pytest.raises(RuntimeError, match=r"nothing recorded: call reset\(\) first"):
        RecordReplay(env).replay_data()


def test_snapshot_without_infos_reads_the_view():
    from swarm_env.wrappers import RecordReplay

    env = RecordReplay(swarm_env.parallel_env(n_agents=8, max_steps=5, coverage_samples=500))
    env.reset(seed=0)
    env.snapshot()  # between two steps, as after a world event
    assert env.n_records == 2
    data = env.replay_data()
    assert data["frames"]["coverage"][-1] == pytest.approx(env.view.coverage)
