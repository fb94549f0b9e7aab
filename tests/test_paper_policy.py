"""PaperPolicy: each phase of Kim (2022) Sections 4-6, its information diet, and the acceptance rows.

The policy acts only through ``env.step``; the tests judge it with the
simulator's hidden state (``env.core.world``), which the policy itself never reads
(checked by :func:`test_policy_reads_no_hidden_state`).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from swarm_env.policies import make_policy
from swarm_env.policies.base import run_episode
from swarm_env.policies.paper import PaperPolicy, Phase, Role

import swarm_env
from swarm_env.config import paper_box
from swarm_env.geometry import Box, Sphere

SMALL = dict(scenario="small-sphere", coverage_samples=4000)


def _info(infos: dict) -> dict:
    return next(iter(infos.values()))


def _start(seed: int = 0, **kw):
    env = swarm_env.parallel_env(**{**SMALL, **kw})
    obs, _ = env.reset(seed=seed)
    pol = PaperPolicy()
    pol.reset(env, seed=seed)
    return env, pol, obs


def _run_until(env, pol, obs, done, limit: int, on_step=None):
    """Step until ``done(info)``; returns (obs, last info, all-connected)."""
    connected = True
    info = None
    for _ in range(limit):
        obs, _, _, _, infos = env.step(pol.act(obs))
        info = _info(infos)
        connected &= bool(info["connected"])
        if on_step is not None:
            on_step(info)
        if done(info) or not env.agents:
            return obs, info, connected
    raise AssertionError(f"not done within {limit} steps (phase {pol.phase}, info {info})")


def _formed(pol):
    return lambda info: pol.formed and info["n_frontier"] == 0 and info["n_shape_pts"] > 0


# --------------------------------------------------------------- rendezvous
@pytest.mark.parametrize("noise", [0.5, 1.0])
def test_rendezvous_meets_eq7_and_leaves_go_first(noise):
    env, pol, obs = _start(seed=3, noise=noise, n_agents=40)
    leader0 = env.core.world.pos[0].copy()
    first_move = np.full(env.n_slots, -1)
    step = [0]

    def record(_info):
        step[0] += 1
        moving = (np.linalg.norm(env.core.world.velocity, axis=1) > 0) & (first_move < 0)
        first_move[moving] = step[0]

    obs, info, connected = _run_until(env, pol, obs, lambda i: pol.phase != Phase.RENDEZVOUS, 2000,
                                      record)
    assert connected
    # Eq. (7): every AR within rendezvous_eps of the leader, which did not move.
    d = np.linalg.norm(env.core.world.pos[1:] - env.core.world.pos[0], axis=1)
    assert d.max() < env.config.rendezvous_eps
    np.testing.assert_array_equal(env.core.world.pos[0], leader0)
    # An AR at rest commands zero velocity (so no process noise acts on it).
    obs, _, _, _, _ = env.step(pol.act(obs))
    assert pol.phase == Phase.FORM
    assert np.all(env.core.world.velocity[1:] == 0)
    # Ref. [9]: an AR starts only after all its descendants in T have met it, so every
    # descendant started moving strictly earlier than each of its ancestors.
    anc = pol.rendezvous.tree.anc
    for v in range(1, 40):
        for a in anc[v][(anc[v] > 0)]:
            assert first_move[v] < first_move[a], (v, a)


def test_rendezvous_tree_edges_are_shorter_with_nearest_parents():
    env = swarm_env.parallel_env(**SMALL, n_agents=40)
    lengths = {}
    for rule in ("bfs", "nearest"):
        obs, _ = env.reset(seed=5)
        pol = PaperPolicy(tree_parent=rule)
        pol.reset(env, seed=5)
        pol.act(obs)
        parent = pol.rendezvous.tree.parent
        v = np.flatnonzero(parent >= 0)
        lengths[rule] = np.linalg.norm(env.core.world.pos[v] - env.core.world.pos[parent[v]], axis=1)
    # Same BFS levels, different parent among them: nearest gives the shorter edges.
    assert lengths["nearest"].mean() < lengths["bfs"].mean()
    assert np.all(lengths["nearest"] < env.config.r_sc)


# -------------------------------------------------------------- Algorithm 1
def test_algorithm1_moves_one_ar_at_a_time_from_u_n_down_and_stays_connected():
    env, pol, obs = _start(seed=1)
    order: list[int] = []
    movers_per_step: list[int] = []
    leader_on_first = []

    def record(info):
        w = env.core.world
        if pol.phase in (Phase.FORM, Phase.DONE):
            movers_per_step.append(int((np.linalg.norm(w.velocity[1:], axis=1) > 0).sum()))
        new = [i for i in np.flatnonzero(w.sensing) if i not in order]
        if new and not order:
            leader_on_first.append(new == [0])
        order.extend(int(i) for i in new)

    obs, info, connected = _run_until(env, pol, obs, lambda i: False, 3000, record)
    assert connected
    assert info["coverage"] >= 0.99 and info["n_frontier"] == 0
    assert leader_on_first == [True]  # Algorithm 1, line 3
    assert max(movers_per_step) == 1  # one AR at a time
    placed = order[1:]
    assert placed == sorted(placed, reverse=True)  # u_N -> u_{N-1} -> ...
    assert pol.n_moved == len(placed) == int(env.core.world.sensing[1:].sum())
    # Each placed AR ended inside r_sc of the AR whose frontierPt it filled.
    w = env.core.world
    for i in placed:
        f = pol.memory.deploy_anchor[i]
        d = np.linalg.norm(w.pos[i] - w.pos[f])
        assert d < env.config.r_sc - 0.25 * pol.settings.margin


def test_deployed_ars_hold_station_and_spares_stay_put():
    env, pol, obs = _start(seed=2)
    obs, info, _ = _run_until(env, pol, obs, lambda i: pol.phase == Phase.FORM and pol.n_moved == 3, 3000)
    held = env.core.world.pos.copy()
    deployed = env.core.world.sensing.copy()
    spares = (pol.memory.role == Role.REST) & env.core.world.alive
    obs, info, _ = _run_until(env, pol, obs, lambda i: pol.n_moved == 6, 3000)
    np.testing.assert_array_equal(env.core.world.pos[deployed], held[deployed])
    still = spares & (pol.memory.role == Role.REST)
    np.testing.assert_array_equal(env.core.world.pos[still], held[still])


def test_lookahead_false_visits_the_path_and_is_slower_but_equally_safe():
    res = {}
    for look in (True, False):
        env = swarm_env.parallel_env(**SMALL)
        pol = PaperPolicy(lookahead=look)
        infos = run_episode(env, pol, seed=4)
        assert all(i["connected"] for i in infos)
        assert infos[-1]["coverage"] >= 0.99
        res[look] = infos[-1]["t"]
    assert res[True] < res[False]


@pytest.mark.parametrize("kw", [
    dict(holder_choice="nearest"), dict(holder_choice="oldest"), dict(point_choice="first"),
    dict(point_choice="nearest_leader"), dict(point_choice="farthest_leader"),
    dict(point_choice="random"), dict(tree_parent="bfs"),
])
def test_every_open_choice_covers_and_keeps_connection(kw):
    env = swarm_env.parallel_env(**SMALL)
    pol = PaperPolicy(**kw)
    infos = run_episode(env, pol, seed=0)
    assert all(i["connected"] for i in infos)
    assert infos[-1]["coverage"] >= 0.99 and infos[-1]["n_frontier"] == 0


def test_leader_approaches_a_distant_shape_then_forms_it():
    shape = Sphere(30.0, center=(110.0, 0.0, 0.0))
    env, pol, obs = _start(seed=2, shape=shape, r_sc=20.0, n_agents=40, max_steps=5000)
    assert not np.any(shape.contains(env.core.world.pos[0] + 20.0 * pol.settings.dirs))
    obs, info, connected = _run_until(env, pol, obs, lambda i: pol.phase == Phase.FORM, 2000)
    assert connected
    # The leader stopped as soon as one of its senseSphere points lay in the shape.
    assert np.any(shape.contains(env.core.world.pos[0] + 20.0 * pol.settings.dirs))
    assert np.linalg.norm(env.core.world.pos[1:] - env.core.world.pos[0], axis=1).max() < 2.0
    obs, info, connected = _run_until(env, pol, obs, lambda i: False, 5000)
    assert connected and info["coverage"] >= 0.99


# -------------------------------------------------------------- Algorithm 3
def test_algorithm3_covers_holes_after_failures():
    env, pol, obs = _start(seed=0, terminate_on_cover=False, max_steps=6000)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000)
    moved_before = pol.n_moved
    rng = np.random.default_rng(7)
    deployed = np.flatnonzero(env.core.world.sensing[1:]) + 1
    kill = rng.choice(deployed, size=len(deployed) // 3, replace=False)
    before = env.core.coverage.fraction
    env.destroy(kill.tolist())
    assert env.core.coverage.fraction < before and env.core.frontier.n_frontier > 0  # holes, frontierPts back
    obs, info, _ = _run_until(env, pol, obs, lambda i: pol.n_moved > moved_before, 500)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000)
    assert info["coverage"] >= 0.99 and info["connected"]
    assert pol.n_moved >= moved_before + 1
    assert not np.any(env.core.world.alive[kill])


def test_added_ars_rendezvous_and_fill_holes():
    env, pol, obs = _start(seed=1, terminate_on_cover=False, n_reserve=6,
                           max_steps=6000)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000)
    deployed = np.flatnonzero(env.core.world.sensing[1:]) + 1
    env.destroy(deployed[:6].tolist())
    new = env.add_agents(6)
    obs, info, connected = _run_until(env, pol, obs, _formed(pol), 3000)
    slots = [env.agent_name_mapping[a] for a in new]
    assert connected
    assert info["coverage"] >= 0.99
    # Algorithm 3 sends v_M first: the added ARs (highest ids) were placed.
    assert np.any(env.core.world.sensing[slots])


# ------------------------------------------------------------- shape change
def test_shape_change_switches_off_rendezvouses_at_still_leader_and_reforms():
    env, pol, obs = _start(seed=0, terminate_on_cover=False, max_steps=8000)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000)
    leader0 = env.core.world.pos[0].copy()
    new_shape = Box((60.0, 40.0, 30.0))
    env.set_shape(new_shape)
    obs, _, _, _, infos = env.step(pol.act(obs))
    assert _info(infos)["n_sensing"] == 0  # every sensor off, the leader's too
    obs, info, connected = _run_until(env, pol, obs, lambda i: pol.phase == Phase.FORM, 2000)
    assert connected
    np.testing.assert_array_equal(env.core.world.pos[0], leader0)
    assert np.linalg.norm(env.core.world.pos[1:] - leader0, axis=1).max() < env.config.rendezvous_eps
    obs, info, connected = _run_until(env, pol, obs, _formed(pol), 4000)
    assert connected and info["coverage"] >= 0.99
    assert env.core.coverage.samples.shape[0] > 0 and np.all(new_shape.contains(env.core.coverage.samples))


# ----------------------------------------------------------------- flocking
@pytest.mark.parametrize("noise", [0.5, 1.0])
def test_flocking_moves_the_formation_in_sync_and_keeps_it_connected(noise):
    env, pol, obs = _start(seed=0, noise=noise, terminate_on_cover=False, max_steps=6000)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000)
    alive = env.core.world.alive.copy()
    p0 = env.core.world.pos.copy()
    offsets0 = p0[alive] - p0[0]
    v = np.array([0.25, 0.1, 0.0])
    pol.start_flocking(v)
    worst = 0.0
    for _ in range(250):
        obs, _, _, _, infos = env.step(pol.act(obs))
        assert _info(infos)["connected"]
        assert _info(infos)["n_sensing"] == info["n_sensing"]
        p = env.core.world.pos
        worst = max(worst, float(np.linalg.norm(p[alive] - p[0] - offsets0, axis=1).max()))
    shift = env.core.world.pos[0] - p0[0]
    along = shift @ v / np.linalg.norm(v)
    # It moved along v (pauses to repair stretched edges make it slower than |v|), and every
    # AR kept its place relative to the leader within a few noise steps.
    assert along > 5.0
    assert np.linalg.norm(shift - along * v / np.linalg.norm(v)) < 0.5 * along
    # Relative positions: within a few steps of noise (1 m noise against 1 m/s of
    # correction lets them wander further, but never far enough to cut an edge).
    assert worst < (0.35 if noise < 1.0 else 0.7) * env.config.r_sc
    pol.stop_flocking()
    obs, _, _, _, infos = env.step(pol.act(obs))
    held = env.core.world.pos.copy()
    obs, _, _, _, infos = env.step(pol.act(obs))
    deployed = env.core.world.sensing.copy()
    np.testing.assert_array_equal(env.core.world.pos[deployed], held[deployed])
    # After the flock the ARs re-localised from their measured vectors.
    on = pol.memory.anchored & env.core.world.alive
    np.testing.assert_allclose(pol.memory.gk[on], env.core.world.pos[on], atol=1e-3)


def test_flock_velocity_option_starts_flocking_once_formed_and_limits_speed():
    env = swarm_env.parallel_env(**SMALL, terminate_on_cover=False, max_steps=6000)
    obs, _ = env.reset(seed=0)
    pol = PaperPolicy(flock_velocity=(0.2, 0.0, 0.0))
    pol.reset(env, seed=0)
    with pytest.raises(ValueError, match="velocity"):
        pol.start_flocking([2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="velocity"):
        PaperPolicy(flock_velocity=(1.0, np.nan, 0.0))
    leader_before = []
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 3000,
                              lambda i: leader_before.append(env.core.world.pos[0].copy()))
    assert np.allclose(leader_before, leader_before[0])  # still until formed
    assert not pol.flocking
    x0 = env.core.world.pos[0, 0]
    connected = True
    for _ in range(100):
        obs, _, _, _, infos = env.step(pol.act(obs))
        connected &= bool(_info(infos)["connected"])
    assert pol.flocking and connected
    assert env.core.world.pos[0, 0] - x0 > 3.0


# ------------------------------------------------------ information and API
class _LeaderView:
    """What the policy may see of the env: public parameters and the leader's shape (A4)."""

    _allowed = ("config", "shape", "shape_version", "possible_agents", "agents", "n_slots",
                "agent_name_mapping")

    def __init__(self, env):
        object.__setattr__(self, "_env", env)

    def __getattr__(self, name):
        if name in self._allowed:
            return getattr(self._env, name)
        raise AssertionError(f"policy read env.{name}, which it must not")


def test_policy_reads_no_hidden_state():
    env = swarm_env.parallel_env(**SMALL)
    obs, _ = env.reset(seed=6)
    pol = PaperPolicy()
    pol.reset(_LeaderView(env), seed=6)
    n = 0
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        n += 1
    assert _info(infos)["coverage"] >= 0.99 and pol.n_moved > 0


def test_plain_dict_observations_give_the_same_actions():
    env = swarm_env.parallel_env(**SMALL)
    obs, _ = env.reset(seed=0)
    a, b = PaperPolicy(), PaperPolicy()
    a.reset(env, seed=0)
    b.reset(env, seed=0)
    for _ in range(60):
        act_a = a.act(obs)
        act_b = b.act(dict(obs))
        assert act_a.keys() == act_b.keys()
        for k in act_a:
            np.testing.assert_array_equal(act_a[k], act_b[k])
        obs, *_ = env.step(act_a)


def test_whole_episode_is_deterministic():
    runs = []
    for _ in range(2):
        env = swarm_env.parallel_env(**SMALL)
        infos = run_episode(env, make_policy("paper"), seed=11)
        runs.append((len(infos), infos[-1]["coverage"], env.core.world.pos.copy()))
    assert runs[0][:2] == runs[1][:2]
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


@pytest.mark.parametrize("kw, name", [
    (dict(point_choice="middle"), "point_choice"), (dict(holder_choice="x"), "holder_choice"),
    (dict(tree_parent="dfs"), "tree_parent"), (dict(lookahead=1), "lookahead"),
    (dict(margin=-1.0), "margin"), (dict(arrive_tol=0.0), "arrive_tol"),
    (dict(safe_margin=np.inf), "safe_margin"), (dict(leader_speed=1.5), "leader_speed"),
    (dict(flock_gain=0.0), "flock_gain"), (dict(rendezvous_tol=True), "rendezvous_tol"),
])
def test_bad_parameters_raise_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        PaperPolicy(**kw)


def test_parameters_inconsistent_with_the_env_raise_at_reset():
    env = swarm_env.parallel_env(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="margin"):
        PaperPolicy(margin=30.0).reset(env)
    with pytest.raises(ValueError, match="rendezvous_tol"):
        PaperPolicy(rendezvous_tol=5.0).reset(env)


# ------------------------------------------------------------------ property
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["sphere", "box"]),
    size=st.floats(15.0, 40.0),
    r_sc=st.floats(12.0, 25.0),
    n_agents=st.integers(8, 30),
    noise=st.floats(0.0, 1.0),
    extent=st.floats(0.4, 1.0),
    center=st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(-40.0, 40.0)] * 3)),
    seed=st.integers(0, 2**16),
)
def test_property_never_disconnects_on_random_small_shapes(kind, size, r_sc, n_agents, noise,
                                                           extent, center, seed):
    shape = (Sphere(size, center) if kind == "sphere"
             else Box((2 * size, 1.2 * size, 0.8 * size), center))
    env = swarm_env.parallel_env(shape=shape, r_sc=r_sc, n_agents=n_agents, noise=noise,
                                 init_extent=extent * r_sc, coverage_samples=1000,
                                 max_steps=2500)
    pol = PaperPolicy()
    infos = run_episode(env, pol, seed=seed)
    assert all(i["connected"] for i in infos)
    if pol.phase in (Phase.FORM, Phase.DONE):
        # Eq. (7) held when the rendezvous ended; whatever is still at rest is within eps.
        rest = (pol.memory.role == Role.REST) & env.core.world.alive
        assert np.all(np.linalg.norm(env.core.world.pos[rest] - env.core.world.pos[0], axis=1)
                      < env.config.rendezvous_eps)
    # Deployed ARs are where they were placed: inside r_sc of the AR they extended.
    dep = np.flatnonzero((pol.memory.role == Role.DEPLOYED) & env.core.world.alive)
    anchors = pol.memory.deploy_anchor[dep]
    assert np.all(np.linalg.norm(env.core.world.pos[dep] - env.core.world.pos[anchors], axis=1) < r_sc)


# ------------------------------------------------- CI regression (issue 3, section 4)
PAPER_ROWS = {"paper-sphere": 66, "paper-sphere-rsc70": 34, "paper-box": 32,
              "paper-two-boxes": 46}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(PAPER_ROWS))
def test_paper_scenario_acceptance_row(scenario):
    env = swarm_env.parallel_env(scenario=scenario)
    pol = PaperPolicy()
    obs, _ = env.reset(seed=0)
    pol.reset(env, seed=0)
    connected = True
    while env.agents:
        obs, _, term, trunc, infos = env.step(pol.act(obs))
        connected &= bool(_info(infos)["connected"])
    info = _info(infos)
    assert all(term.values()) and not any(trunc.values())
    assert connected
    assert info["coverage"] >= 0.99
    moved = int((env.core.world.moved & env.core.world.sensing)[1:].sum())
    assert moved == pol.n_moved <= PAPER_ROWS[scenario]
    # (The policy's share of the step time is measured by benchmarks/bench_paper_episode.py,
    # not asserted here: these shared machines' timings vary by 2x.)


@pytest.mark.slow
def test_failures_row_coverage_back_and_connected():
    env = swarm_env.parallel_env(scenario="paper-sphere", terminate_on_cover=False)
    pol = PaperPolicy()
    obs, _ = env.reset(seed=0)
    pol.reset(env, seed=0)
    obs, info, connected = _run_until(env, pol, obs, _formed(pol), 8000)
    assert connected
    deployed = np.flatnonzero(env.core.world.sensing[1:]) + 1
    kill = np.random.default_rng(0).choice(deployed, size=round(0.2 * len(deployed)), replace=False)
    env.destroy(kill.tolist())
    obs, info, _ = _run_until(env, pol, obs, lambda i: pol.phase != Phase.DONE, 10)
    obs, info, _ = _run_until(env, pol, obs, _formed(pol), 8000)
    assert info["coverage"] >= 0.99 and info["connected"]


@pytest.mark.slow
def test_shape_change_row_each_shape_covered_in_turn():
    from swarm_env.config import paper_two_boxes

    env = swarm_env.parallel_env(scenario="paper-sphere", terminate_on_cover=False,
                                 max_steps=30000)
    pol = PaperPolicy()
    obs, _ = env.reset(seed=0)
    pol.reset(env, seed=0)
    for shape in (None, paper_box(), paper_two_boxes()):
        if shape is not None:
            env.set_shape(shape)
            obs, *_ = env.step(pol.act(obs))
        obs, info, connected = _run_until(env, pol, obs, _formed(pol), 8000)
        assert connected and info["coverage"] >= 0.99
