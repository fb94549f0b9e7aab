"""Vehicle dynamics (``dynamics="double-integrator"``) against Eq. (10) and closed-form solutions."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from swarm_env.policies import make_policy, run_episode

import swarm_env
from swarm_env.config import SwarmConfig
from swarm_env.engine.dynamics import Gusts, time_constant

ROOT = Path(__file__).resolve().parents[1]
# Stated tolerance of the max_accel -> inf, drag = 0 limit against Eq. (10), metres.
LIMIT_TOL_M = 1e-9


def _paper_positions(steps: int | None = None, **config) -> tuple[np.ndarray, list[dict]]:
    env = swarm_env.parallel_env(scenario="paper-sphere", **config)
    pos = []
    infos = run_episode(env, make_policy("paper"), seed=5, max_steps=steps,
                        on_step=lambda e: pos.append(e.unwrapped.view.pos.copy()))
    return np.array(pos), infos


def test_unlimited_thrust_without_drag_is_eq10_over_a_paper_episode():
    """The whole paper episode (N = 30, to its end): the same trajectory within LIMIT_TOL_M."""
    kin, ik = _paper_positions(n_agents=30, coverage_samples=2000)
    di, id_ = _paper_positions(n_agents=30, coverage_samples=2000, dynamics="double-integrator",
                               max_accel=math.inf, drag=0.0)
    assert ik[-1]["coverage"] > 0.5 and len(ik) > 100  # a real episode, formed or far along
    assert kin.shape == di.shape
    assert np.max(np.abs(kin - di)) <= LIMIT_TOL_M
    assert [i["connected"] for i in ik] == [i["connected"] for i in id_]


def _two_ars(**config) -> swarm_env.SwarmEnv:
    base = dict(n_agents=2, init="given", init_positions=[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
                noise=0.0, r_sc=50.0, terminate_on_cover=False, coverage_samples=100,
                dynamics="double-integrator", missing_actions="zero")
    env = swarm_env.parallel_env(**{**base, **config})
    env.reset(seed=0)
    return env


def _hold(env) -> dict:
    return {a: np.zeros(5, np.float32) for a in env.agents}


def test_unthrusted_velocity_decays_with_the_drag_time_constant():
    drag, dt = 0.25, 0.5
    env = _two_ars(max_accel=0.0, drag=drag, dt=dt)
    veh = env.unwrapped.core.world.vehicle
    u0 = np.array([1.0, -0.5, 0.25])
    veh.u[1] = u0
    tau = time_constant(drag)
    assert tau == 4.0
    x0 = env.unwrapped.view.pos[1].copy()
    for k in range(1, 41):
        env.step(_hold(env))
        np.testing.assert_allclose(veh.u[1], u0 * math.exp(-k * dt / tau), rtol=1e-12)
    # After 20 s = 5 tau the speed is e^-5 of the start; the path is the sum of the steps' u dt.
    assert np.linalg.norm(veh.u[1]) == pytest.approx(np.linalg.norm(u0) * math.exp(-5.0))
    ks = np.arange(1, 41)
    expected = x0 + dt * np.sum(np.exp(-ks * dt / tau)) * u0
    np.testing.assert_allclose(env.unwrapped.view.pos[1], expected, rtol=1e-12)
    assert np.all(veh.thrust == 0.0) and np.all(veh.energy == 0.0)


def test_unthrusted_ar_drifts_at_the_current_velocity():
    current = (0.2, -0.1, 0.05)
    env = _two_ars(max_accel=0.0, drag=0.5, current=current)
    view = env.unwrapped.view
    for _ in range(60):  # 30 time constants
        before = view.pos.copy()
        env.step(_hold(env))
    np.testing.assert_allclose(view.pos - before, np.tile(current, (2, 1)), atol=1e-12)
    np.testing.assert_allclose(view.velocity, np.tile(current, (2, 1)), atol=1e-12)


def test_enough_thrust_holds_station_in_a_current():
    # Holding against 0.2 m/s with drag 0.5 takes 0.1 m/s^2 of thrust.
    env = _two_ars(max_accel=0.1, drag=0.5, current=(0.2, 0.0, 0.0))
    start = env.unwrapped.view.pos.copy()
    for _ in range(20):
        env.step(_hold(env))
    np.testing.assert_array_equal(env.unwrapped.view.pos, start)
    veh = env.unwrapped.core.world.vehicle
    np.testing.assert_allclose(veh.thrust[:, 0], -0.1)
    np.testing.assert_allclose(veh.energy, 20 * 0.1)  # 20 steps of 0.1 m/s^2 over dt = 1 s


def test_thrust_limit_ramps_the_speed():
    env = _two_ars(max_accel=0.25, drag=0.0, max_speed=1.0)
    veh = env.unwrapped.core.world.vehicle
    act = np.array([1.0, 0.0, 0.0, 0.0, 0.0], np.float32)
    speeds = []
    for _ in range(6):
        env.step({"u_1": np.zeros(5, np.float32), "u_2": act})
        speeds.append(veh.u[1, 0])
        assert np.linalg.norm(veh.thrust[1]) <= 0.25 + 1e-15
    np.testing.assert_allclose(speeds, [0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    # Position: the sum of the end-of-step velocities (dt = 1 s).
    assert env.unwrapped.view.pos[1, 0] == pytest.approx(10.0 + sum(speeds))
    np.testing.assert_allclose(veh.energy[1], 1.0)  # delta-v of 1 m/s in all


def test_failures_and_additions_carry_the_velocity():
    env = _two_ars(max_accel=0.0, drag=0.1, n_reserve=2, n_agents=2)
    veh = env.unwrapped.core.world.vehicle
    veh.u[1] = (1.0, 0.0, 0.0)
    env.step(_hold(env))
    u1 = veh.u[1].copy()
    env.add_agents(1)
    assert np.all(veh.u[2] == 0.0) and np.all(veh.u[1] == u1)
    env.step(_hold(env))
    env.destroy(["u_2"])
    env.step(_hold(env))
    assert np.all(veh.u[1] == 0.0)  # dead: at rest
    env.reset(seed=0)
    assert np.all(veh.u == 0.0) and np.all(veh.energy == 0.0)


@pytest.mark.parametrize("fast", [True, False])
def test_fused_and_call_by_call_paths_agree(fast):
    """The double integrator hooks into both step paths with the same arithmetic."""
    cfg = dict(scenario="paper-sphere", n_agents=20, coverage_samples=1000, max_steps=40,
               terminate_on_cover=False, dynamics="double-integrator", max_accel=0.3, drag=0.2,
               current=Gusts(mean=(0.2, 0.0, 0.0)))
    envs = [swarm_env.parallel_env(**cfg) for _ in range(2)]
    envs[1].unwrapped.core._fast = False
    rng = np.random.default_rng(1)
    for e in envs:
        e.reset(seed=4)
    for _ in range(40):
        acts = rng.uniform(-1, 1, (20, 5)).astype(np.float32)
        outs = [e.step(dict(zip(e.agents, acts)))[0] for e in envs]
        for name in ("pos", "velocity", "sensing"):
            np.testing.assert_array_equal(getattr(envs[0].unwrapped.core.world, name),
                                          getattr(envs[1].unwrapped.core.world, name))
        for a in outs[0]:
            for key in outs[0][a]:
                assert np.asarray(outs[0][a][key]).tobytes() == np.asarray(outs[1][a][key]).tobytes()


_TWO_PROCESS = """
import hashlib, numpy as np, swarm_env
from swarm_env.engine.dynamics import Gusts
env = swarm_env.parallel_env(scenario="paper-box", n_agents=25, coverage_samples=1000,
                             terminate_on_cover=False, dynamics="double-integrator", max_accel=0.4,
                             drag=0.3, current=Gusts(mean=(0.1, 0.0, 0.0)))
env.reset(seed=11)
rng = np.random.default_rng(2)
h = hashlib.sha256()
for _ in range(30):
    a = rng.uniform(-1, 1, (len(env.agents), 5)).astype(np.float32)
    env.step(dict(zip(env.agents, a)))
    h.update(env.unwrapped.view.pos.tobytes())
print(h.hexdigest())
"""


def test_same_seed_same_trajectory_in_two_processes():
    run = [subprocess.run([sys.executable, "-c", _TWO_PROCESS], capture_output=True, text=True,
                          cwd=ROOT, check=True).stdout.strip() for _ in range(2)]
    assert len(run[0]) == 64 and run[0] == run[1]


@pytest.mark.parametrize("kw, msg", [
    (dict(dynamics="newtonian"), "dynamics='newtonian' is invalid"),
    (dict(max_accel=-1.0), "max_accel=-1.0 is invalid"),
    (dict(max_accel="1"), "max_accel='1' is invalid"),
    (dict(drag=-0.1), "drag=-0.1 is invalid"),
    (dict(body_radius=math.nan), "body_radius=nan is invalid"),
    (dict(current=(1.0, 2.0)), "current=(1.0, 2.0) is invalid"),
    (dict(current=(0.0, math.inf, 0.0)), "current=(0.0, inf, 0.0) is invalid"),
    (dict(dynamics="double-integrator", current=(0.2, 0.0, 0.0)), "needs drag > 0"),
])
def test_invalid_dynamics_keys_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        SwarmConfig(**kw)


def test_a_field_is_checked_when_configured():
    class Broken:
        def velocity(self, pos, t):
            return np.zeros(3)

    with pytest.raises(ValueError, match="returns finite"):
        SwarmConfig(dynamics="double-integrator", drag=0.1, current=Broken())
    with pytest.raises(ValueError, match="Gusts period=0"):
        Gusts(period=0)
    g = Gusts(mean=(0.2, 0.0, 0.0), amplitude=(1.0, 0.0, 0.0), period=10.0, length=40.0)
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    w = g.velocity(pos, 2.5)  # a quarter period: the gust at its peak at y = 0, opposite at y = 20
    np.testing.assert_allclose(w[:, 0], [1.2, -0.8], atol=1e-12)


# ------------------------------------------------------------------ metrics
def test_contacts_kernel_against_brute_force(rng):
    from swarm_env.wrappers.vehicle_metrics import contact_update

    pos = rng.uniform(0, 6, (40, 3))
    alive = rng.random(40) > 0.2
    idx = np.flatnonzero(alive)
    d = np.linalg.norm(pos[idx, None] - pos[None, idx], axis=2)
    iu = np.triu_indices(len(idx), 1)
    want = [idx[i] * 40 + idx[j] for i, j in zip(*iu) if d[i, j] < 1.5]
    collided = np.zeros(40, dtype=bool)
    prev = np.array(sorted(want[::2]), dtype=np.int64)  # half of them touched before
    keys, started, min_sep = contact_update(pos, alive, 1.5, prev, collided)
    assert keys.tolist() == want and started == len(want) - len(prev)
    assert min_sep == pytest.approx(d[iu].min(), rel=1e-14)
    assert sorted(np.flatnonzero(collided)) == sorted({k // 40 for k in want} | {k % 40 for k in want})


def _recorded(dynamics: str, acts, **config):
    from swarm_env.wrappers import MetricsRecorder

    env = MetricsRecorder(swarm_env.parallel_env(
        n_agents=2, init="given", init_positions=[[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], noise=0.0,
        terminate_on_cover=False, coverage_samples=100, body_radius=0.5, dynamics=dynamics,
        **config))
    env.reset(seed=0)
    for a in acts:
        env.step({"u_1": np.zeros(5, np.float32), "u_2": np.array([a, 0, 0, 0, 0], np.float32)})
    return env.summary()


def test_collisions_tracking_and_energy_under_eq10():
    # u_2 runs into the leader (3 m away, 1 m/s), through it and out, then stops, comes back.
    s = _recorded("kinematic", [-1.0] * 5 + [0.0] + [1.0] * 2)
    # Centre distances 2, 1, 0, 1, 2, 2 (touching below 1 m: at 0 only), then 1, 0: touching again.
    assert s["ar_collisions"] == 2 and s["ars_collided"] == 2
    assert s["min_separation_m"] == pytest.approx(0.0, abs=1e-12)
    assert s["tracking_error_max_mps"] == 0.0
    assert s["energy_mps"] == pytest.approx(1.0 + 1.0 + 1.0)  # start, stop, start again


def test_tracking_error_and_energy_of_the_double_integrator():
    s = _recorded("double-integrator", [-1.0] * 4, max_accel=0.25)
    # Speeds 0.25, 0.5, 0.75, 1.0 against the command 1.0: errors 0.75, 0.5, 0.25, 0 (and the
    # leader's 0 in each step).
    assert s["tracking_error_max_mps"] == pytest.approx(0.75)
    assert s["tracking_error_mean_mps"] == pytest.approx(1.5 / 8)
    assert s["energy_mps"] == pytest.approx(1.0)
    # 3 - 0.25 - 0.5 - 0.75 - 1.0 = 0.5 m apart: touching from the fourth step on.
    assert s["ar_collisions"] == 1 and s["min_separation_m"] == pytest.approx(0.5)


# ---------------------------------------------------------------- presets
@pytest.mark.parametrize("medium", ["underwater", "aerial"])
def test_vehicle_presets_are_the_paper_tasks_with_a_medium(medium):
    from swarm_env.scenario import MEDIA, PAPER_SCENARIOS, get_scenario

    for name in PAPER_SCENARIOS:
        paper, vehicle = get_scenario(name).make_config(), get_scenario(f"{name}-{medium}").make_config()
        assert {k: repr(v) for k, v in vehicle.items() if k not in MEDIA[medium]} == \
            {k: repr(v) for k, v in paper.items()}
    cfg = swarm_env.parallel_env(scenario=f"paper-sphere-{medium}").config
    assert cfg.dynamics == "double-integrator" and cfg.drag > 0
    # Full speed is reachable against the drag and the strongest current or gust.
    c = cfg.current if medium == "underwater" else np.asarray(cfg.current.amplitude)
    assert cfg.drag * (cfg.max_speed + np.linalg.norm(c)) <= cfg.max_accel
    if medium == "underwater":
        assert np.linalg.norm(cfg.current) == pytest.approx(0.2)


def test_aerial_gusts_move_an_unthrusted_ar_and_vary_in_time():
    env = swarm_env.parallel_env(scenario="paper-sphere-aerial", n_agents=10, coverage_samples=500,
                                 max_accel=0.0, noise=0.0, missing_actions="zero",
                                 terminate_on_cover=False)
    env.reset(seed=0)
    vs = []
    for _ in range(10):
        env.step({})
        vs.append(env.unwrapped.view.velocity.copy())
    vs = np.array(vs)
    assert np.all(np.abs(vs).max(axis=(0, 1)) > 0.05)  # every axis gusts
    assert np.ptp(vs[:, 0, 0]) > 0.1  # and the gust at an AR changes over time


# ----------------------------------------------------------------- mujoco
# Stated tolerance: how far two bodies may sink into each other, metres (1 % of the diameter).
CONTACT_TOL_M = 0.01


def _mujoco_pair(**config) -> swarm_env.SwarmEnv:
    pytest.importorskip("mujoco")
    return _two_ars(**{"dynamics": "mujoco", "body_radius": 0.5,
                       "init_positions": [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]], **config})


@pytest.mark.parametrize("medium, max_accel", [("water", 1.0), ("water", 3.0), ("air", 1.0)])
def test_mujoco_ars_commanded_into_each_other_do_not_interpenetrate(medium, max_accel):
    env = _mujoco_pair(medium=medium, max_accel=max_accel)
    view = env.unwrapped.view
    closest = np.inf
    for _ in range(30):  # they meet after about 3 s and keep pushing for the rest
        env.step({"u_1": np.array([1, 0, 0, 0, 0], np.float32),
                  "u_2": np.array([-1, 0, 0, 0, 0], np.float32)})
        closest = min(closest, float(np.linalg.norm(view.pos[0] - view.pos[1])))
    assert 1.0 - CONTACT_TOL_M <= closest < 1.0 + 1e-3  # they touch, and no deeper than stated
    assert np.all(np.abs(view.velocity) < 1e-6)  # pressed together, at rest


def test_mujoco_tracks_the_command_within_the_thrust_and_drifts_in_the_current():
    env = _mujoco_pair(medium="air", max_accel=2.0)
    veh = env.unwrapped.core.world.vehicle
    act = {"u_1": np.zeros(5, np.float32), "u_2": np.array([0, 1, 0, 0, 0], np.float32)}
    for _ in range(5):
        env.step(act)
        assert np.all(np.linalg.norm(veh.thrust, axis=1) <= 2.0 + 1e-9)
    assert veh.u[1, 1] == pytest.approx(1.0, abs=0.01) and np.all(np.abs(veh.u[0]) < 1e-9)
    # Without thrust, the water carries a body towards its own velocity.
    env = _mujoco_pair(medium="water", max_accel=0.0, current=(0.2, 0.0, 0.0))
    for _ in range(200):
        env.step(_hold(env))
    np.testing.assert_allclose(env.unwrapped.view.velocity, [[0.2, 0, 0]] * 2, atol=0.02)


_TWO_PROCESS_MUJOCO = _TWO_PROCESS.replace(
    'dynamics="double-integrator", max_accel=0.4,\n                             drag=0.3, '
    'current=Gusts(mean=(0.1, 0.0, 0.0))',
    'dynamics="mujoco", max_accel=0.4,\n                             current=(0.1, 0.0, 0.0)')


def test_mujoco_same_seed_same_trajectory_in_two_processes():
    pytest.importorskip("mujoco")
    assert 'dynamics="mujoco"' in _TWO_PROCESS_MUJOCO
    run = [subprocess.run([sys.executable, "-c", _TWO_PROCESS_MUJOCO], capture_output=True,
                          text=True, cwd=ROOT, check=True).stdout.strip() for _ in range(2)]
    assert len(run[0]) == 64 and run[0] == run[1]


def test_mujoco_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(ValueError, match=r"dynamics='mujoco' needs the mujoco package: pip install "
                                         r"'swarm-env\[physics\]'"):
        SwarmConfig(dynamics="mujoco")


@pytest.mark.parametrize("kw, msg", [
    (dict(body_radius=0.0), "body_radius=0.0 is invalid: allowed > 0 with dynamics='mujoco'"),
    (dict(max_accel=math.inf), "max_accel=inf is invalid"),
    (dict(physics_timestep=0.5), "physics_timestep=0.5 is invalid: allowed > 0 and <= 0.1"),
    (dict(current=Gusts()), "a field needs dynamics='double-integrator'"),
    (dict(medium="oil"), "medium='oil' is invalid: allowed 'water' or 'air'"),
])
def test_mujoco_keys_are_checked(kw, msg):
    pytest.importorskip("mujoco")
    with pytest.raises(ValueError, match=re.escape(msg)):
        SwarmConfig(dynamics="mujoco", **kw)


def test_evaluate_with_mujoco_and_its_replay_show_the_same_run(tmp_path):
    """``evaluate.py --config dynamics=mujoco --replay``: the replay's last frame is the run's end."""
    pytest.importorskip("mujoco")
    import json

    from test_replay import _decode

    html, out = tmp_path / "run.html", tmp_path / "run.json"
    subprocess.run([sys.executable, "evaluate.py", "--policy", "paper", "--scenario", "small-sphere",
                    "--config", "dynamics=mujoco", "--config", "noise=0.2", "--max-steps", "40",
                    "--seed", "1", "--replay", str(html), "--json", str(out), "--no-progress"],
                   cwd=ROOT, check=True, capture_output=True, text=True)
    rec = json.loads(out.read_text())["results"][0]
    blob = re.search(r'<script id="replay-data" type="application/json">(.*?)</script>',
                     html.read_text(encoding="utf-8"), re.S)
    data = json.loads(blob.group(1))
    pos, _, _ = _decode(data)
    # The same episode here: its end is the replay's last frame (to the replay's quantum q).
    env = swarm_env.parallel_env(scenario="small-sphere", dynamics="mujoco", noise=0.2, max_steps=40)
    run_episode(env, make_policy("paper"), seed=1)
    assert rec["steps"] == data["frames"]["step"][-1] == env.unwrapped.view.step_count
    assert np.max(np.abs(pos[-1] - env.unwrapped.view.pos)) <= data["q"]


# ------------------------------------------------------- concurrent-vehicle
def test_concurrent_vehicle_margin_and_ranges():
    from swarm_env.baselines.concurrent import ConcurrentPolicy
    from swarm_env.baselines.concurrent.vehicle import VehicleConcurrentPolicy, vehicle_margin

    kin = SwarmConfig()
    assert vehicle_margin(kin) == 0.0
    assert vehicle_margin(SwarmConfig(dynamics="double-integrator", max_accel=math.inf)) == 0.0
    di = SwarmConfig(dynamics="double-integrator", max_accel=0.3, drag=0.2)
    assert vehicle_margin(di) == pytest.approx(1.0 / 0.6 + 1.0)  # S^2 / (2 a) + S dt
    pytest.importorskip("mujoco")
    mj = SwarmConfig(dynamics="mujoco", max_accel=0.3, body_radius=0.5)
    assert vehicle_margin(mj) == pytest.approx(1.0 / (0.6 / math.sqrt(3.0)) + 1.0)
    # Under Eq. (10) it is concurrent itself; with vehicles every planned link is shorter.
    same, other = VehicleConcurrentPolicy()._ranges(kin), ConcurrentPolicy()._ranges(kin)
    for f in dataclasses.fields(same):
        assert np.array_equal(getattr(same, f.name), getattr(other, f.name)), f.name
    a, b = ConcurrentPolicy()._ranges(di), VehicleConcurrentPolicy()._ranges(di)
    m = vehicle_margin(di)
    assert b.r_place == pytest.approx(a.r_place - m) and b.r_link == pytest.approx(a.r_link - m)
    assert b.r_follow == pytest.approx(a.r_follow - m) and b.r_hold < a.r_hold
    with pytest.raises(ValueError, match="needs vehicles that can brake"):
        vehicle_margin(SwarmConfig(dynamics="double-integrator", max_accel=0.0))
    assert make_policy("concurrent-vehicle").name == "concurrent-vehicle"


@pytest.mark.slow
def test_concurrent_vehicle_keeps_the_link_concurrent_lost_in_mujoco():
    """The robustness table's one disconnection: concurrent, paper-sphere-underwater in MuJoCo, seed 2."""
    pytest.importorskip("mujoco")
    from swarm_env.wrappers import MetricsRecorder

    out = {}
    for name in ("concurrent", "concurrent-vehicle"):
        env = MetricsRecorder(swarm_env.parallel_env(scenario="paper-sphere-underwater",
                                                     dynamics="mujoco"))
        run_episode(env, make_policy(name), seed=2)
        out[name] = env.summary()
    assert not out["concurrent"]["connected_all_steps"]
    s = out["concurrent-vehicle"]
    assert s["connected_all_steps"] and s["completion_time_s"] is not None and s["coverage"] > 0.99
