"""Rendering: rgb_array frames and the render_mode=None warning."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env


def test_rgb_array_frame_has_the_configured_size(make_env, random_actions, rng):
    env = make_env(scenario="small-sphere", n_agents=10, coverage_samples=500, render_mode="rgb_array",
                   render_size=(320, 240))
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray)
    assert first.dtype == np.uint8 and first.shape == (240, 320, 3)
    # Not a blank canvas: the shape, the ARs and the axes are drawn.
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 20
    for _ in range(3):
        actions = random_actions(env, rng)
        actions["u_2"][3] = 1.0
        env.step(actions)
    later = env.render()
    assert later.shape == (240, 320, 3) and later.dtype == np.uint8
    assert not np.array_equal(first, later)  # the swarm moved, a sensor came on
    env.close()
    env.close()  # closing twice is harmless


def test_render_without_a_mode_warns_and_returns_none(make_env):
    env = make_env(scenario="small-sphere", n_agents=5, coverage_samples=500)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match=r"render\(\) called with render_mode=None"):
        assert env.render() is None


def test_render_mode_is_validated():
    with pytest.raises(ValueError, match=r"render_mode='video' is invalid"):
        swarm_env.parallel_env(render_mode="video")
    assert set(swarm_env.SwarmEnv.metadata["render_modes"]) == {"human", "rgb_array"}
