"""Rendering: rgb_array frames and the render_mode=None warning."""

from __future__ import annotations

import sys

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


def _points(scatter) -> np.ndarray:
    """The 3D points a scatter shows now, (m, 3)."""
    xs, ys, zs = scatter._offsets3d
    return np.column_stack([np.asarray(xs, float), np.asarray(ys, float), np.asarray(zs, float)])


def test_frames_update_the_same_artists_and_show_each_ar_state(make_env, random_actions, rng):
    env = make_env(scenario="small-sphere", n_agents=12, coverage_samples=500, render_mode="rgb_array",
                   render_size=(320, 240))
    env.reset(seed=0)
    env.render()
    art = env._renderer.artists
    ax, shape_art, scatters = art.ax, art._shape_art, dict(art.scatters)
    n_children = len(ax.get_children())
    for _ in range(3):
        actions = random_actions(env, rng)
        for a in ("u_3", "u_4"):
            actions[a][3] = 1.0  # sensor on
        env.step(actions)
    env.destroy(["u_5"])
    env.render()
    # Updated in place: no artist was added or recreated, the shape was not redrawn.
    assert len(ax.get_children()) == n_children
    assert art._shape_art is shape_art and art.scatters == scatters
    w = env.core.world
    followers = np.arange(len(w.alive)) > 0  # the leader is drawn as the leader only
    on = np.flatnonzero(w.sensing & w.alive & followers)
    assert {2, 3} <= set(on.tolist())
    expected = {
        "leader": w.pos[:1],
        "sensing": w.pos[on],
        "moving": w.pos[w.alive & ~w.sensing & followers],
        "failed": w.pos[[4]],
    }
    for name, pts in expected.items():
        np.testing.assert_allclose(_points(scatters[name]), pts, err_msg=name)
    # Links: one NaN-separated line, three vertices (two ends and a break) per network edge.
    xs, _, _ = art.links.get_data_3d()
    edges = env.core.network.edges
    assert len(edges) > 0 and len(xs) == 3 * len(edges)
    np.testing.assert_allclose(np.asarray(xs)[0::3], w.pos[edges[:, 0], 0])
    assert np.isnan(np.asarray(xs)[2::3]).all()
    # Paths: one piece per AR that moved, one vertex per recorded position plus the break.
    xs, _, _ = art.paths.get_data_3d()
    assert len(xs) == (w.moved & w.alive).sum() * (len(env.core.trails) + 1)
    env.close()


def test_the_shape_is_redrawn_only_when_it_changes(make_env):
    from swarm_env.geometry import Box

    env = make_env(scenario="small-sphere", n_agents=6, coverage_samples=500, render_mode="rgb_array",
                   render_size=(200, 160))
    env.reset(seed=1)
    first = env.render()
    art = env._renderer.artists
    sphere_art = art._shape_art
    env.render()
    assert art._shape_art is sphere_art
    env.set_shape(Box((60.0, 20.0, 20.0)))
    boxed = env.render()
    assert art._shape_art is not sphere_art and sphere_art.axes is None  # the old one was removed
    assert len(art._shape_art.get_paths()) == 12  # a box: 12 triangles
    assert not np.array_equal(first, boxed)
    env.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="display detection is X11/Wayland")
def test_human_mode_without_a_display_says_so(make_env, monkeypatch):
    from swarm_env.rendering import NoDisplayError

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = make_env(scenario="small-sphere", n_agents=5, coverage_samples=500, render_mode="human")
    env.reset(seed=0)
    with pytest.raises(NoDisplayError, match=r"render_mode='human' needs a display, but none exists"
                                             r".*render_mode='rgb_array'"):
        env.render()
    env.close()


def test_draw_swarm_draws_on_a_given_axis(make_env):
    from matplotlib.figure import Figure

    from swarm_env.rendering import draw_swarm

    env = make_env(scenario="small-sphere", n_agents=8, coverage_samples=500)
    env.reset(seed=0)
    w = env.core.world
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    art = draw_swarm(ax, env.shape, w.pos, w.alive, w.sensing, env.core.network.edges, title="hello")
    assert ax.get_title() == "hello" and ax.get_legend() is not None
    assert len(_points(art.scatters["moving"])) == w.alive.sum() - 1


def _full_redraw(env) -> np.ndarray:
    canvas = env._renderer.fig.canvas
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].astype(int)


def test_frames_drawn_over_the_kept_background_match_a_full_redraw(make_env, random_actions, rng):
    env = make_env(scenario="small-sphere", n_agents=20, coverage_samples=500, render_mode="rgb_array",
                   render_size=(400, 300))
    env.reset(seed=2)
    for _ in range(5):
        actions = random_actions(env, rng)
        actions["u_3"][3] = 1.0
        env.step(actions)
    for _ in range(2):
        frame = env.render().astype(int)
        # Only the stacking of overlapping artists may differ (the full draw sorts them by depth).
        assert (np.abs(frame - _full_redraw(env)).max(axis=2) > 30).mean() < 0.01
    # An AR far outside the shape widens the axes: the background (ticks) is redrawn with them.
    before = env.render()
    env.core.world.pos[5] = (400.0, 0.0, 0.0)
    far = env.render().astype(int)
    assert env._renderer.artists.ax.get_xlim3d()[1] >= 400.0
    assert (np.abs(far - _full_redraw(env)).max(axis=2) > 30).mean() < 0.01
    assert (np.abs(far - before.astype(int)).max(axis=2) > 30).mean() > 0.01
    env.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="display detection is X11/Wayland")
def test_human_mode_with_an_unreachable_display_says_so(make_env, monkeypatch):
    from swarm_env.rendering import NoDisplayError

    monkeypatch.setenv("DISPLAY", ":4711")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = make_env(scenario="small-sphere", n_agents=5, coverage_samples=500, render_mode="human")
    env.reset(seed=0)
    with pytest.raises(NoDisplayError, match=r"could not open a window on ':4711'.*render_mode='rgb_array'"):
        env.render()
    env.close()


def test_headless_machines_list_only_rgb_array_and_pass_render_test(monkeypatch):
    from pettingzoo.test import render_test

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = swarm_env.parallel_env(n_agents=6, coverage_samples=500, max_steps=3)
    assert env.metadata["render_modes"] == ["rgb_array"]
    render_test(lambda render_mode=None: swarm_env.env(
        n_agents=6, coverage_samples=500, max_steps=3, render_mode=render_mode))
    # With a display, "human" is listed again.
    monkeypatch.setenv("DISPLAY", ":0")
    assert swarm_env.parallel_env(n_agents=6).metadata["render_modes"] == ["human", "rgb_array"]
