"""Liveness: every evaluation episode ends with a documented outcome, never by the step limit.

The reach bound (span, volume) is checked against swarms that do reach their
coverage; the end rule on scripted team infos; the concurrent controller's
claims of destroyed ARs; and seeded loops over random shapes, seeds and
failure schedules run ``paper`` and ``concurrent`` to an outcome.
"""

from __future__ import annotations

import numpy as np
import pytest
from swarm_env.baselines.concurrent import Plan
from swarm_env.policies import Policy, make_actions, stack_observations

from swarm_env.evaluate import OUTCOMES, EndRule, Event, Scenario, run_episode
from swarm_env.evaluate.outcomes import NOT_FORMED, Progress, final_outcome, reach_bound
from swarm_env.geometry import Box, Sphere, Union, sample_interior
from swarm_env.metrics import coverage_fraction

R = 25.0


def _two_spheres(gap: float, radius: float = 40.0) -> Union:
    return Union([Sphere(radius), Sphere(radius).translated((gap, 0.0, 0.0))])


# ---------------------------------------------------------------- the reach bound
def test_span_bound_excludes_two_spheres_further_apart_than_the_swarm_reaches():
    shape = _two_spheres(2000.0)
    pts = sample_interior(shape, 2000, np.random.default_rng(0))
    why = reach_bound(pts, shape.volume, 30, R, 0.99)
    assert why is not None and why.startswith("span")
    # Half the shape is within reach: a target of 0.5 is not excluded.
    assert reach_bound(pts, shape.volume, 30, R, 0.5) is None
    # Close enough for 30 ARs ((30 - 1) 25 + 2 x 25 = 775 m spans both).
    near = _two_spheres(600.0)
    pts = sample_interior(near, 2000, np.random.default_rng(0))
    assert reach_bound(pts, near.volume, 30, R, 0.99) is None


def test_volume_bound_excludes_more_shape_than_the_balls_hold():
    big = Box((400.0, 400.0, 400.0))
    pts = sample_interior(big, 2000, np.random.default_rng(0))
    why = reach_bound(pts, big.volume, 30, R, 0.99)
    assert why is not None and why.startswith("volume")
    assert reach_bound(pts, big.volume, 30_000, R, 0.99) is None


def test_reach_bound_never_excludes_what_a_connected_swarm_covers():
    # Random connected swarms (chains with links < r_sc) on random shapes: the
    # coverage they reach on the samples is never called unreachable.
    rng = np.random.default_rng(7)
    for _ in range(40):
        n = int(rng.integers(2, 25))
        step = rng.normal(size=(n - 1, 3))
        step *= (rng.uniform(0.3, 0.999, n - 1) * R / np.linalg.norm(step, axis=1))[:, None]
        centres = np.concatenate([np.zeros((1, 3)), np.cumsum(step, axis=0)])
        shape = _two_spheres(float(rng.uniform(0, 600)), float(rng.uniform(10, 60)))
        pts = sample_interior(shape, 1000, rng)
        cov = coverage_fraction(pts, centres, R).fraction
        if cov > 0:
            assert reach_bound(pts, shape.volume, n, R, cov) is None, (n, cov)


# ------------------------------------------------------------------ the end rule
def _info(t, coverage=0.5, n_frontier=3, n_sensing=5, n_alive=10, n_events=0, n_shape_pts=10):
    return dict(t=float(t), coverage=coverage, n_frontier=n_frontier, n_sensing=n_sensing,
                n_alive=n_alive, n_events=n_events, n_shape_pts=n_shape_pts)


def test_end_rule_stalls_after_its_window_without_progress():
    watch = Progress(EndRule(window_s=100.0), 0.99, _info(0))
    assert not any(watch.update(_info(t), 0) for t in range(1, 100))
    assert watch.update(_info(100), 0) and watch.ended == "stalled"


def test_end_rule_progress_restarts_the_clock():
    watch = Progress(EndRule(window_s=100.0), 0.99, _info(0))
    assert not watch.update(_info(90, n_sensing=6), 0)  # an AR deployed
    assert not watch.update(_info(150, n_sensing=6, coverage=0.6), 0)  # a new best coverage
    assert not watch.update(_info(240, n_sensing=6, coverage=0.6005), 0)  # below min_gain
    assert watch.update(_info(250, n_sensing=6, coverage=0.6), 0) and watch.ended == "stalled"


def test_end_rule_sensors_switched_off_and_on_again_are_no_progress():
    watch = Progress(EndRule(window_s=50.0), 0.99, _info(0, n_sensing=8))
    ended = [watch.update(_info(t, n_sensing=8 - t % 3), 0) for t in range(1, 51)]
    assert ended[-1] and not any(ended[:-1]) and watch.ended == "stalled"
    # A new phase (an event) counts its sensing ARs from nothing.
    watch = Progress(EndRule(window_s=50.0), 0.99, _info(0, n_sensing=8))
    assert not watch.update(_info(10, n_sensing=2, n_events=1), 0)
    assert not watch.update(_info(59, n_sensing=3), 0)


def test_end_rule_moves_without_progress_are_no_progress():
    # A Lloyd-style swarm: frontierPts come and go as the ARs move, nothing deploys.
    watch = Progress(EndRule(window_s=50.0), 0.99, _info(0, coverage=0.995))
    ended = [watch.update(_info(t, coverage=0.995, n_frontier=t % 4), 0) for t in range(1, 51)]
    assert ended[-1] and not any(ended[:-1]) and watch.ended == "held"


def test_end_rule_held_needs_the_timeline_done_and_waiting_is_not_a_stall():
    watch = Progress(EndRule(window_s=50.0), 0.99, _info(0, coverage=0.995))
    # A "formed" event still to come: the target met is not the end.
    assert watch.update(_info(50, coverage=0.995), 1) and watch.ended == "stalled"
    # No frontierPt left while a timed event is to come: the swarm waits.
    watch = Progress(EndRule(window_s=50.0), 0.99, _info(0, coverage=1.0, n_frontier=0))
    assert not any(watch.update(_info(t, coverage=1.0, n_frontier=0), 1) for t in range(1, 500))


@pytest.mark.parametrize("kw", [dict(window_s=0), dict(window_s=float("nan")), dict(min_gain=-1),
                                dict(window_s="10")])
def test_end_rule_values_are_checked(kw):
    with pytest.raises(ValueError, match="is invalid"):
        EndRule(**kw)


def test_final_outcome_formed_only_when_the_target_is_met():
    done = _info(10, coverage=1.0, n_frontier=0)
    kw = dict(running=False, truncated=False, info=done, target=0.99, ended=None, unreachable=None)
    assert final_outcome(coverage=0.995, **kw) == "formed"
    assert final_outcome(coverage=0.5, **kw) == "incomplete"
    assert final_outcome(coverage=0.5, **{**kw, "unreachable": "span"}) == "unreachable"
    assert final_outcome(coverage=0.995, **{**kw, "running": True, "ended": "held"}) == "formed"
    assert final_outcome(coverage=0.98, **{**kw, "running": True, "ended": "held"}) == "stalled"
    assert final_outcome(coverage=0.5, **{**kw, "truncated": True, "info": _info(10)}) == "truncated"
    assert set(NOT_FORMED) < set(OUTCOMES)


# --------------------------------------------------------------- episodes end
class StandStill(Policy):
    """Every AR holds still with its sensor off: nothing ever changes."""

    name = "stand-still"

    def act(self, observations):
        agents, _ = stack_observations(observations)
        return make_actions(agents, np.zeros((len(agents), 3)), -np.ones(len(agents)))


def _small(shape, **kw):
    cfg = dict(shape=shape, r_sc=R, n_agents=20, noise=0.5, init_extent=20.0, max_steps=6000,
               coverage_samples=1000)
    cfg.update(kw)
    return cfg


def test_two_far_spheres_are_unreachable_at_reset():
    rec = run_episode("paper", Scenario("far", _small(_two_spheres(2000.0))), seed=0)
    assert rec["outcome"] == "unreachable" and rec["steps"] == 0
    assert rec["unreachable"].startswith("span")


def test_a_shape_change_out_of_reach_is_unreachable_at_the_event():
    sc = Scenario("far-later", _small(Sphere(30.0)), (Event("shape", shape=_two_spheres(2000.0)),))
    rec = run_episode("paper", sc, seed=0)
    assert rec["outcome"] == "unreachable" and rec["phases"][0]["completion_time_s"] is not None


def test_a_swarm_that_does_nothing_is_stalled_not_truncated():
    rec = run_episode(StandStill(), Scenario("idle", _small(Sphere(30.0))), seed=0,
                      end_rule=EndRule(window_s=60.0))
    assert rec["outcome"] == "stalled" and rec["ended_by"] == "stalled" and rec["steps"] == 60
    # Without the rule it runs to the step limit.
    rec = run_episode(StandStill(), Scenario("idle", _small(Sphere(30.0), max_steps=80)), seed=0,
                      end_rule=None)
    assert rec["outcome"] == "truncated" and rec["steps"] == 80


def test_concurrent_reissues_the_claim_of_a_destroyed_ar():
    plan = Plan.empty(4)
    plan.holder[2], plan.qdir[2] = 1, 7  # AR 2 landed on AR 1's frontierPt 7
    plan.claimed.add((1, 7))
    plan.forget_lost(np.array([True, True, False, True]))  # then AR 2 was destroyed
    assert (1, 7) not in plan.claimed and plan.holder[2] == -1


def test_concurrent_forms_the_failures_scenario_that_stalled():
    # Seed 1: a failure destroyed a deployed AR whose claim stayed taken, and its
    # holder's frontierPt was never offered again (truncated at 40,000 steps).
    rec = run_episode("concurrent", "failures", seed=1)
    assert rec["outcome"] == "formed" and rec["coverage"] >= 0.99 and rec["t_end_s"] < 1000


# ------------------------------------------------------------- property loops
def _random_case(rng: np.random.Generator) -> Scenario:
    kind = int(rng.integers(3))
    if kind == 0:
        shape = Sphere(float(rng.uniform(15, 45)))
    elif kind == 1:
        shape = Box(tuple(float(x) for x in rng.uniform(15, 80, 3)))
    else:
        shape = _two_spheres(float(rng.uniform(0, 1500)), float(rng.uniform(15, 30)))
    n = int(rng.integers(8, 31))
    fails = tuple((float(rng.uniform(0, 300)), int(rng.integers(1, n)))
                  for _ in range(int(rng.integers(0, 3))))
    events = (Event("destroy", fraction=float(rng.uniform(0.1, 0.3))),) if rng.random() < 0.3 else ()
    return Scenario("random", _small(shape, n_agents=n, failures=fails), events)


def _check_cases(seed: int, n_cases: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n_cases):
        sc = _random_case(rng)
        ep_seed = int(rng.integers(10_000))
        for policy in ("paper", "concurrent"):
            rec = run_episode(policy, sc, seed=ep_seed)
            where = (policy, ep_seed, sc.config["shape"], sc.config["failures"], sc.events)
            assert rec["outcome"] in ("formed", *NOT_FORMED), where
            assert not rec["truncated"], where
            if rec["outcome"] == "formed":
                assert rec["coverage"] >= 0.99, where


def test_random_shapes_seeds_and_failures_end_with_an_outcome():
    _check_cases(0, 12)


@pytest.mark.slow
def test_random_shapes_seeds_and_failures_end_with_an_outcome_long():
    _check_cases(1, 40)
