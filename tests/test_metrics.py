"""Metric functions (swarm_env.metrics) and the MetricsRecorder wrapper.

Pure functions are checked against analytic values (a ball inside a sphere
covers (r/R)^3 of it) and brute-force loops; the wrapper against scripted
episodes whose metrics are known by construction, and against the same
quantities recomputed by the test from the recorded trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import swarm_env
from swarm_env import metrics
from swarm_env.engine.frontier import COVER_TOL as FRONTIER_COVER_TOL
from swarm_env.geometry import Box, Sphere, sample_interior
from swarm_env.wrappers import MetricsRecorder


# --------------------------------------------------------------- coverage
@pytest.mark.parametrize("r, center", [(6.0, (0.0, 0.0, 0.0)), (4.0, (3.0, -2.0, 1.0)),
                                       (9.0, (0.5, 0.0, 0.0))])
def test_ball_inside_sphere_covers_cube_of_radius_ratio(r, center):
    big = 10.0
    assert np.linalg.norm(center) + r <= big  # the ball lies inside the shape
    samples = sample_interior(Sphere(big), 20_000, np.random.default_rng(0))
    est = metrics.coverage_fraction(samples, np.array([center]), r)
    exact = (r / big) ** 3
    assert est.n_samples == 20_000
    assert est.stderr == pytest.approx(np.sqrt(exact * (1 - exact) / 20_000), rel=0.05)
    # Scrambled Sobol points beat the binomial error bar comfortably.
    assert abs(est.fraction - exact) < 2 * est.stderr


def test_coverage_matches_brute_force_distances(rng):
    samples = rng.uniform(-30, 30, size=(3000, 3))
    centers = rng.uniform(-30, 30, size=(25, 3))
    r = 9.0
    d = np.sqrt(((samples[:, None, :] - centers[None, :, :]) ** 2).sum(-1))
    expected = (d <= r).any(axis=1)
    np.testing.assert_array_equal(metrics.covered_mask(samples, centers, r), expected)
    est = metrics.coverage_fraction(samples, centers, r)
    assert est.fraction == pytest.approx(expected.mean())
    assert est.stderr == pytest.approx(np.sqrt(expected.mean() * (1 - expected.mean()) / 3000))


def test_coverage_balls_are_closed_like_the_frontier():
    assert metrics.COVER_TOL == FRONTIER_COVER_TOL
    samples = np.array([[5.0, 0.0, 0.0], [5.0 + 1e-6, 0.0, 0.0]])
    mask = metrics.covered_mask(samples, np.zeros((1, 3)), 5.0)
    np.testing.assert_array_equal(mask, [True, False])


def test_coverage_without_centers_is_zero():
    est = metrics.coverage_fraction(np.ones((10, 3)), np.zeros((0, 3)), 1.0)
    assert est == (0.0, 0.0, 10)


@pytest.mark.parametrize("samples, centers, r, match", [
    (np.ones((4, 2)), np.zeros((1, 3)), 1.0, "samples must have shape"),
    (np.ones((4, 3)), np.zeros(3), 1.0, "centers must have shape"),
    (np.ones((4, 3)), np.zeros((1, 3)), 0.0, "r=0.0 is invalid"),
    (np.zeros((0, 3)), np.zeros((1, 3)), 1.0, "at least one point"),
])
def test_coverage_rejects_bad_input(samples, centers, r, match):
    with pytest.raises(ValueError, match=match):
        metrics.coverage_fraction(samples, centers, r)


# ---------------------------------------------------- series summaries
def test_connectivity_summary_counts_disconnected_steps():
    conn = [True, True, False, False, True, False]
    frac = [1.0, 1.0, 0.5, 0.75, 1.0, 0.9]
    out = metrics.connectivity_summary(conn, frac)
    assert out == {"connected_all_steps": False, "min_connected_fraction": 0.5,
                   "steps_disconnected": 3, "first_disconnected_step": 2}
    ok = metrics.connectivity_summary([True] * 4, [1.0] * 4)
    assert ok["connected_all_steps"] and ok["steps_disconnected"] == 0
    assert ok["first_disconnected_step"] is None
    with pytest.raises(ValueError, match="connected_fraction has 2 steps"):
        metrics.connectivity_summary([True, True, True], [1.0, 1.0])


def test_completion_needs_no_frontier_and_coverage_target():
    t = np.arange(6.0)
    n_frontier = [5, 0, 3, 0, 0, 0]
    coverage = [0.1, 0.95, 0.97, 0.985, 0.991, 1.0]
    # Step 1 has no frontierPt but only 95 % coverage (coarse senseSphere): not done.
    assert metrics.completion_time(t, n_frontier, coverage) == 4.0
    assert metrics.completion_time(t, n_frontier, coverage, target=0.9) == 1.0
    assert metrics.completion_time(t, n_frontier, coverage, target=0.9, start=2) == 3.0
    assert metrics.completion_time(t, [1] * 6, coverage) is None
    assert metrics.completion_time(t, n_frontier, coverage, target=0.9,
                                   n_shape_pts=[0, 0, 1, 1, 1, 1]) == 3.0
    with pytest.raises(ValueError, match="target=1.5 is invalid"):
        metrics.completion_time(t, n_frontier, coverage, target=1.5)


def test_rendezvous_time_is_strict_eq7(rng):
    pos = rng.normal(size=(7, 3)) * 3
    alive = np.ones(7, bool)
    alive[3] = False
    brute = max(np.linalg.norm(pos[i] - pos[0]) for i in range(7) if alive[i])
    assert metrics.max_distance_to_leader(pos, alive) == pytest.approx(brute)
    alive[0] = False
    assert metrics.max_distance_to_leader(pos, alive) == np.inf
    t = [0.0, 1.0, 2.0, 3.0]
    assert metrics.rendezvous_time(t, [5.0, 2.0, 1.9, 1.0], eps=2.0) == 2.0
    assert metrics.rendezvous_time(t, [5.0, 2.0, 2.0, 2.0], eps=2.0) is None


def test_path_lengths_and_stats(rng):
    traj = rng.normal(size=(30, 4, 3))
    brute = np.array([sum(np.linalg.norm(traj[k + 1, i] - traj[k, i]) for k in range(29))
                      for i in range(4)])
    lengths = metrics.path_lengths(traj)
    np.testing.assert_allclose(lengths, brute)
    stats = metrics.path_length_stats(lengths, moved=np.array([True, False, True, False]))
    assert stats["total_path_m"] == pytest.approx(brute.sum())
    assert stats["max_path_m"] == pytest.approx(brute.max())
    assert stats["mean_path_m"] == pytest.approx(brute[[0, 2]].mean())
    assert metrics.path_length_stats(lengths, np.zeros(4, bool))["mean_path_m"] == 0.0
    np.testing.assert_array_equal(metrics.path_lengths(traj[:1]), np.zeros(4))


# ------------------------------------------------------------- recorder
class ScriptedPolicy:
    """Replays ``script[k] = {agent: (velocity fraction (3,), sensor)}`` at step k (1-based)."""

    def __init__(self, script: dict[int, dict[str, tuple]]):
        self.script = script
        self.k = 0

    def act(self, obs) -> dict:
        self.k += 1
        out = {}
        for agent, (vel, sensor) in self.script.get(self.k, {}).items():
            if agent in obs:
                out[agent] = np.array([*vel, sensor, 0.0], np.float32)
        return out


def _run(env, policy, max_steps=10_000):
    obs, infos = env.reset(seed=0)
    history = [next(iter(infos.values()))]
    while env.agents and len(history) <= max_steps:
        obs, _, _, _, infos = env.step(policy.act(obs))
        history.append(next(iter(infos.values())))
    return history, infos


LINE_BOX = Box((60.0, 10.0, 10.0))  # r_sc = 25: ARs at x = 0, +-20 cover it with no frontierPt


def _line_env(positions, shape=LINE_BOX, **kw):
    # (The scripts move one AR at a time: the others get the zero action.)
    cfg = dict(shape=shape, r_sc=25.0, n_agents=len(positions), noise=0.0, init="given",
               init_positions=np.asarray(positions, float), coverage_samples=500,
               missing_actions="zero")
    cfg.update(kw)
    return swarm_env.parallel_env(**cfg)


def test_recorder_scripted_formation_metrics_known_by_construction():
    # u_2 starts 10 m from the leader and rendezvouses (distance < eps = 2 m after
    # 9 steps); then u_3 and u_4 fly 20 m each way along the box and deploy.
    pos = [[0, 0, 0], [10, 0, 0], [0, 0, 0], [0, 0, 0]]
    script = {k: {"u_2": ((-1, 0, 0), 0)} for k in range(1, 10)}
    script[10] = {"u_1": ((0, 0, 0), 1)}
    for k in range(10, 30):
        script.setdefault(k, {})["u_3"] = ((1, 0, 0), 1 if k == 29 else 0)
    for k in range(30, 50):
        script[k] = {"u_4": ((-1, 0, 0), 1 if k == 49 else 0)}
    env = MetricsRecorder(_line_env(pos))
    history, infos = _run(env, ScriptedPolicy(script))
    ep = infos["u_1"]["episode"]
    assert ep == env.summary()
    assert ep["terminated"] and not ep["truncated"] and ep["steps"] == 49
    assert ep["rendezvous_time_s"] == 9.0
    assert ep["completion_time_s"] == 49.0
    assert ep["ars_moved"] == 2  # u_3, u_4: the rendezvous of u_2 is not counted
    assert ep["ars_moved_total"] == 3
    assert ep["ars_deployed"] == 3
    assert ep["total_path_m"] == pytest.approx(49.0)
    assert ep["max_path_m"] == pytest.approx(20.0)
    assert ep["rendezvous_path_m"] == pytest.approx(9.0)
    assert ep["connected_all_steps"] and ep["min_connected_fraction"] == 1.0
    assert ep["coverage"] == 1.0 and ep["coverage_stderr"] == 0.0
    # The env sampled only 500 points: the recorder keeps its own >= 20,000.
    assert ep["coverage_samples"] >= 20_000
    assert [p["label"] for p in ep["phases"]] == ["initial"]
    # Independent check of the final coverage on a fresh sample.
    w = env.unwrapped.core.world
    fresh = sample_interior(LINE_BOX, 5000, np.random.default_rng(1))
    assert metrics.coverage_fraction(fresh, w.pos[w.sensing], 25.0).fraction == 1.0
    # The recorder's series is the infos the policy loop saw.
    s = env.series()
    np.testing.assert_array_equal(s["t"], [h["t"] for h in history])
    np.testing.assert_array_equal(s["n_frontier"], [h["n_frontier"] for h in history])


def test_recorder_connectivity_against_brute_force_components():
    # u_3 flies 30 m out (beyond r_sc = 25 from everyone from x = 25 on) and back.
    pos = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    script = {k: {"u_3": ((1, 0, 0), 0)} for k in range(1, 31)}
    script.update({k: {"u_3": ((-1, 0, 0), 0)} for k in range(31, 61)})
    env = MetricsRecorder(_line_env(pos, max_steps=60), record_positions=True)
    _, infos = _run(env, ScriptedPolicy(script))
    ep = infos["u_1"]["episode"]
    assert ep["truncated"] and not ep["terminated"]
    assert ep["steps_disconnected"] == 11  # x = 25..30 out, 29..25 back
    assert ep["first_disconnected_t_s"] == 25.0
    assert ep["min_connected_fraction"] == pytest.approx(2 / 3)
    assert not ep["connected_all_steps"]
    assert ep["completion_time_s"] is None
    idx, traj = env.positions()
    np.testing.assert_array_equal(idx, np.arange(61))
    # Brute force: the leader's component from pairwise distances < r_sc.
    fracs = []
    for p in traj.astype(float):
        adj = np.linalg.norm(p[:, None] - p[None], axis=-1) < 25.0
        comp = {0}
        while True:
            new = comp | set(np.flatnonzero(adj[list(comp)].any(axis=0)))
            if new == comp:
                break
            comp = new
        fracs.append(len(comp) / len(p))
    np.testing.assert_allclose(env.series()["connected_fraction"], fracs)
    assert ep["total_path_m"] == pytest.approx(metrics.path_lengths(traj).sum(), rel=1e-6)


def test_recorder_path_length_matches_trajectory_with_noise(small_env_kwargs, random_actions):
    env = MetricsRecorder(swarm_env.parallel_env(**small_env_kwargs, max_steps=40),
                          record_positions=True)
    rng = np.random.default_rng(3)
    env.reset(seed=5)
    conn = []
    while env.agents:
        _, _, _, _, infos = env.step(random_actions(env, rng))
        conn.append(next(iter(infos.values()))["connected"])
    ep = infos["u_1"]["episode"]
    _, traj = env.positions()
    lengths = metrics.path_lengths(traj.astype(np.float64))
    assert ep["total_path_m"] == pytest.approx(lengths.sum(), rel=1e-5)
    assert ep["max_path_m"] == pytest.approx(lengths.max(), rel=1e-5)
    assert ep["steps_disconnected"] == conn.count(False)
    assert ep["ars_moved_total"] == int((lengths > 0).sum())


def test_recorder_phases_from_world_events():
    pos = [[0, 0, 0]] * 4
    env = MetricsRecorder(_line_env(pos, terminate_on_cover=False))
    policy = ScriptedPolicy({1: {"u_1": ((0, 0, 0), 1)}})
    env.reset(seed=0)
    env.step(policy.act({"u_1": None}))
    env.destroy(["u_4"])
    env.step({})
    env.set_shape(Sphere(5.0))
    env.step({})
    ep = env.summary()
    assert [p["label"] for p in ep["phases"]] == ["initial", "failure", "shape"]
    assert ep["phases"][1]["destroyed"] == 1 and ep["n_alive"] == 3
    assert [p["t_start_s"] for p in ep["phases"]] == [0.0, 1.0, 2.0]
    assert [p["steps"] for p in ep["phases"]] == [2, 1, 1]
    # The sphere of 5 m lies inside the leader's ball: covered at once.
    assert ep["phases"][2]["completion_time_s"] == 3.0
    assert ep["phases"][2]["coverage"] == 1.0


def test_recorder_passes_the_parallel_api_test(small_env_kwargs):
    parallel_api_test(MetricsRecorder(swarm_env.parallel_env(**{**small_env_kwargs, "n_agents": 6})),
                      num_cycles=30)


def test_recorder_rejects_bad_arguments(small_env_kwargs):
    env = swarm_env.parallel_env(**small_env_kwargs)
    with pytest.raises(TypeError, match="needs a SwarmEnv"):
        MetricsRecorder(object.__new__(type("Other", (), {"unwrapped": property(lambda s: s)})))
    with pytest.raises(ValueError, match="positions_every=0 is invalid"):
        MetricsRecorder(env, positions_every=0)
    with pytest.raises(ValueError, match="coverage_target=0 is invalid"):
        MetricsRecorder(env, coverage_target=0)
    rec = MetricsRecorder(env)
    with pytest.raises(RuntimeError, match="before reset"):
        rec.summary()
    rec.reset(seed=0)
    with pytest.raises(RuntimeError, match="record_positions=True"):
        rec.positions()


@pytest.mark.parametrize("out_leg", [False, True])
def test_ars_moved_leaves_out_gathering_and_counts_moves_out_of_the_gathered_swarm(out_leg):
    # u_3 stays 20 m out, so Eq. (7) never holds and every move of the phase is
    # judged. u_2 flies in from 40 m to 5 m of the leader (gathering: not a
    # formation move, though farther than r_sc / 2 for most of it); with
    # out_leg it then flies 20 m out the other way (a formation move).
    pos = [[0, 0, 0], [40, 0, 0], [20, 0, 0]]
    script = {k: {"u_2": ((-1, 0, 0), 0)} for k in range(1, 36)}
    if out_leg:
        script.update({k: {"u_2": ((-1, 0, 0), 0)} for k in range(36, 56)})
    env = MetricsRecorder(_line_env(pos, terminate_on_cover=False, max_steps=60))
    _, infos = _run(env, ScriptedPolicy(script))
    ep = infos["u_1"]["episode"]
    assert ep["rendezvous_time_s"] is None
    assert ep["ars_moved_total"] == 1
    assert ep["ars_moved"] == (1 if out_leg else 0)
