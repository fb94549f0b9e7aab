"""One swarm's world and everything the paper derives from it, as arrays: no RL API.

:class:`SwarmCore` holds the state of one swarm -- the world of Eq. (10), the
neighbour graph and closeARs (A1), the BFS hop counts and parents of Section
4.1, the frontierPts of Section 3.1 and the coverage -- and advances it by one
sample time for commands given as arrays. It writes the observations into
rows of arrays laid out by the schema (:mod:`swarm_env.schema`) and knows
nothing of Gymnasium or PettingZoo; :class:`~swarm_env.engine.batch.SwarmBatch`
steps B of them for both adapters.

A step takes one of two routes that keep the same derived state: the fused
step of a plain swarm (:meth:`SwarmCore._advance_fused`, two compiled calls)
and the call-by-call refresh of every other swarm (obstacles, realism, a
world event due); they sit beside each other so that a reader can check that
they agree, and ``tests/test_fused_step.py`` holds them bit-identical.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import _kernels as _k
from .. import _pool
from .._pool import SPLIT_MIN
from ..config import SwarmConfig
from ..geometry import Shape, as_shape, sense_sphere_directions
from ..kernels import step as _step_kernels
from ..kernels._background import FusedKernel
from ..network import Network, build_network
from ..scenario import Event, Scenario, choose_failures, hook_covered, hook_reward
from ..schema import ObsLayout
from .dynamics import make_vehicle
from .frontier import CoverageTracker, FrontierMap
from .messaging import DistributedBFS
from .proximity import Proximity
from .state import state_vector
from .view import SwarmView
from .world import LEADER, World, deploy_paper, deploy_rendezvoused

_NO_DRAWS = np.zeros((0, 3))
_NO_SHAKEN = np.zeros(0, np.int64)
# One per process: the fused kernels' readiness (kernels/_background.py), by "rows wanted".
_FUSED = {False: FusedKernel(_step_kernels.move_refresh), True: FusedKernel(_step_kernels.step_swarm)}

__all__ = ["SwarmCore", "Freshness", "ACTION_DIM", "SENSOR_ON", "SENSOR_OFF", "FLOCK"]

ACTION_DIM = 5
SENSOR_ON = 0.5   # action[3] above this switches the sensor on
SENSOR_OFF = -0.5  # action[3] below this switches it off
FLOCK = 0.5  # the leader's message above this means "flock": deployed ARs may move
_LEADER_SOURCES = np.array([LEADER], dtype=np.int64)
# Second word of the timeline's seed ([episode seed, this]), as evaluate.py drew it.
_EVENTS_SEED = 20220812
_sum = np.add.reduce


@dataclasses.dataclass
class Freshness:
    """What each derived piece of a swarm was last computed from, so a step can skip a piece
    whose inputs did not change (in Algorithm 1 one AR moves at a time: most steps change
    neither the alive set, nor the links, nor the BFS trees). Printable, reset as a whole.

    The versions count changes: of the alive set here, of the neighbour edges in
    ``Proximity.edges_version``, of the frontierPts in ``FrontierMap.version``.
    """

    alive_version: int = 0
    alive_key: bytes | None = None  # the alive mask (bytes) alive_version counts from
    network_key: tuple | None = None  # (edges_version, alive_version) of ``network``
    bfs_leader_key: int | None = None  # the edges_version the leader's BFS ran on
    bfs_frontier_key: tuple | None = None  # (edges_version, frontier version, alive_version)
    bfs_version: int = 0  # counts changes of either BFS result
    conn_key: tuple | None = None  # (bfs_version, alive_version) of ``connected_fraction``
    sensing_stale: bool = True  # frontierPts and coverage must be recomputed whatever moved
    form_version: int = -1  # the shape_version of ``form``
    form: tuple | None = None  # the shape's compiled form (Shape.compiled_form), for the fused step


class SwarmCore:
    """The state of one swarm and its step (Kim 2022, Sections 3-5).

    Parameters
    ----------
    config : SwarmConfig

    Attributes
    ----------
    world : World
        Positions, alive and sensor states (hidden from the ARs).
    shape : Shape
        The current user-specified shape (the leader's only, A4).
    frontier : FrontierMap
    coverage : CoverageTracker
    network : Network
        The neighbour graph of the alive ARs.
    hops_leader, parent_leader : (n_slots,) int
        BFS hops to the leader and parents in the tree T, -1 unreachable.
    hops_frontier, parent_frontier, nearest_holder : (n_slots,) int
        BFS towards the nearest frontierPt holder (Algorithm 1, line 6).
    broadcast : (4,) float
        The leader's velocity command and message of the last step (A4).
    seen_hops_leader, seen_parent_leader, seen_hops_frontier, seen_parent_frontier : (n_slots,) int
        The hop counts and parents the ARs observe: the exact BFS above, or
        with ``message_loss`` or ``message_delay`` > 0 those of the simulated
        distributed BFS (:class:`~swarm_env.engine.messaging.DistributedBFS`).
    noisy_sensing : bool
        ``sense_noise`` or ``sense_noise_bearing`` > 0: observed relative
        positions carry a fresh error each step (the world keeps the truth).
    broadcast_missed : (n_slots,) bool
        ARs that missed the leader's broadcast of this step (``broadcast_loss``).
    t, step_count : float, int
    layout : ObsLayout
        The observation schema with this configuration's K, Q, slots and r_sc.
    """

    def __init__(self, config: SwarmConfig):
        self.config = cfg = config
        self.obstacles: tuple[Shape, ...] = cfg.obstacles
        self.r_sc = cfg.r_sc
        self.dt = cfg.dt
        self.n_slots = cfg.n_slots
        self.dirs = sense_sphere_directions(cfg.sense_grid)
        self.q = len(self.dirs)
        self.layout = ObsLayout(cfg.k_close, self.q, self.n_slots, self.r_sc)
        self.close_offsets = self.layout.offsets("close")
        self.frontier_template = (self.r_sc * self.dirs).astype(np.float32)
        self.world = World(self.n_slots, cfg.max_speeds(), vehicle=make_vehicle(cfg))
        self.shape: Shape = cfg.shape
        # Counts shape changes (each reset and set_shape): how a controller tells one happened.
        self.shape_version = 0
        self.frontier = FrontierMap(self.dirs, self.r_sc, self.n_slots)
        self._prox = Proximity(self.n_slots, self.r_sc, cfg.k_close, self.obstacles)
        # No scenario given: the plain task (the env's team reward, Theorem 1's completion).
        self.scenario: Scenario = cfg.scenario if cfg.scenario is not None else Scenario()
        self.rng: np.random.Generator | None = None
        self.events_rng: np.random.Generator | None = None
        self.done = True
        self.record_trails = cfg.render_mode is not None
        # Called with the step's team info just before a "formed" timeline event
        # changes the world (a metrics recorder scores the formation there).
        self.pre_event_hooks: list[Callable[[dict], None]] = []
        self.trails: list[np.ndarray] = []
        self.sense_noise = float(cfg.sense_noise)
        self.sense_noise_bearing = float(cfg.sense_noise_bearing)
        self.noisy_sensing = self.sense_noise > 0.0 or self.sense_noise_bearing > 0.0
        self._distributed = cfg.message_loss > 0.0 or cfg.message_delay > 0
        self._close_noise: np.ndarray | None = None
        self._frontier_noise: np.ndarray | None = None
        self._msg_leader: DistributedBFS | None = None
        self._msg_frontier: DistributedBFS | None = None
        self.broadcast_missed = np.zeros(self.n_slots, dtype=bool)
        # Whether a step may take the fused kernels (the rest is checked per step).
        self._fast = not (self.obstacles or self._distributed or self.noisy_sensing
                          or cfg.broadcast_loss > 0.0)
        self.rows_written = False
        self._reset_derived()
        # The read-only view of this swarm that metrics, rendering and replays read.
        self.view = SwarmView(self)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None) -> dict:
        """Start an episode; ``seed`` creates the episode's one Generator. Returns the team info."""
        if seed is not None or self.rng is None:
            self.rng = np.random.default_rng(seed)
        # The timeline's own draws (which ARs fail), apart from the world's:
        # seeded from the episode seed, or spawned (no draw from self.rng).
        self.events_rng = (np.random.default_rng([int(seed), _EVENTS_SEED]) if seed is not None
                           else self.rng.spawn(1)[0])
        cfg = self.config
        if cfg.init == "given":
            pos = np.array(cfg.init_positions, dtype=np.float64)
            pos_net = build_network(pos, np.ones(len(pos), bool), self.r_sc, self.obstacles)
            if pos_net.n_components != 1:
                raise ValueError(
                    f"init_positions give a network of {pos_net.n_components} components: "
                    "assumption A3 needs one connected network (neighbours closer than r_sc)"
                )
        elif cfg.init == "rendezvoused":
            pos = deploy_rendezvoused(cfg.n_agents, cfg.rendezvous_eps, self.rng)
        else:
            pos = deploy_paper(cfg.n_agents, cfg.deployment_extent(), self.r_sc, self.rng,
                               self.obstacles)
        self.world.place(pos)
        self.shape = cfg.shape
        self.shape_version += 1
        self.frontier = FrontierMap(self.dirs, self.r_sc, self.n_slots)
        self.coverage = CoverageTracker(self.shape, self.r_sc, cfg.coverage_samples, self.rng,
                                        self.n_slots)
        self._reset_derived()
        self.t = 0.0
        self.step_count = 0
        self.broadcast = np.zeros(4)
        # One timeline: scheduled failures (config) and the scenario's events.
        events = [Event("destroy", when=float(t), agents=(int(i),)) for t, i in cfg.failures]
        events += list(self.scenario.events)
        self._pending_time = sorted((e for e in events if e.at_time), key=lambda e: (e.when, e.agents))
        self._pending_formed = [e for e in events if not e.at_time]
        self._step_events: list[dict] = []
        self.done = False
        self.trails = [self.world.pos.copy()] if self.record_trails else []
        self.refresh()
        if self._distributed:
            cfg = self.config
            self._msg_leader = DistributedBFS(self.n_slots, cfg.message_delay, cfg.message_loss)
            self._msg_frontier = DistributedBFS(self.n_slots, cfg.message_delay, cfg.message_loss)
            # The network ran its BFS before t = 0: the first counts are settled.
            g = self.network
            self._msg_leader.start(self.hops_leader, self.parent_leader, g.indptr, g.indices)
            self._msg_frontier.start(self.hops_frontier, self.parent_frontier, g.indptr,
                                     g.indices)
        self.broadcast_missed = np.zeros(self.n_slots, dtype=bool)
        self._draw_sensing()
        self._start_rewards()
        info = self.team_info(0.0, 0.0, 0.0, 0)
        if self.config.agent_reward == "difference":
            # (The keys of a step's info: the vector env stacks a reset swarm's beside the others'.)
            info["agent_rewards"] = np.zeros(self.n_slots)
        return info

    def _start_rewards(self) -> None:
        """The coverage the next step's reward terms count from (a reset or a new shape)."""
        self._last_coverage = self.coverage.fraction
        if self.config.agent_reward == "difference":
            self._last_unique = self.coverage.unique_fraction()

    def _draw_sensing(self) -> None:
        """Draw this step's sensing errors from ``rng`` (nothing with exact sensing).

        Drawn once per step, not per observation, so that observing twice
        shows the same readings and the ParallelEnv and the vector env agree.
        """
        if self.noisy_sensing:
            rng = self.rng
            self._close_noise = rng.standard_normal((self.n_slots, self.config.k_close + 2, 4))
            self._frontier_noise = rng.standard_normal((self.n_slots, self.q, 4))

    def _message_round(self) -> None:
        """One round of the distributed BFS of both trees over the network of this step."""
        g = self.network
        rng = self.rng
        p = self.config.message_loss
        # One message per link carries both hop counts: lost or kept together.
        lost_u = rng.random(len(g.indices)) if p > 0.0 else np.zeros(0)
        alive = self.world.alive
        is_root = np.zeros(self.n_slots, dtype=bool)
        is_root[LEADER] = alive[LEADER]
        self._msg_leader.round(g.indptr, g.indices, is_root, alive, lost_u)
        is_root[:] = False
        is_root[self.frontier.holder_idx] = True
        self._msg_frontier.round(g.indptr, g.indices, is_root, alive, lost_u)

    @property
    def seen_hops_leader(self) -> np.ndarray:
        return self._msg_leader.hops if self._distributed else self.hops_leader

    @property
    def seen_parent_leader(self) -> np.ndarray:
        return self._msg_leader.parent if self._distributed else self.parent_leader

    @property
    def seen_hops_frontier(self) -> np.ndarray:
        return self._msg_frontier.hops if self._distributed else self.hops_frontier

    @property
    def seen_parent_frontier(self) -> np.ndarray:
        return self._msg_frontier.parent if self._distributed else self.parent_frontier

    def _reset_derived(self) -> None:
        """Forget every derived quantity: the next :meth:`refresh` recomputes all of it.

        Between steps :meth:`refresh` recomputes only what changed: :attr:`fresh`
        (a :class:`Freshness`) records what each piece was computed from.
        """
        self._prox.reset()
        self.fresh = Freshness()
        self.alive_idx = np.zeros(0, dtype=np.intp)
        self._sensing_now = np.zeros(self.n_slots, dtype=bool)  # alive with the sensor on
        minus = np.full(self.n_slots, -1, dtype=np.int64)
        self.hops_leader, self.parent_leader = minus.copy(), minus.copy()
        self._n_reached = 0
        self.hops_frontier, self.parent_frontier, self.nearest_holder = minus.copy(), minus.copy(), minus
        self.connected_fraction = 0.0
        self.n_sensing = 0

    # ------------------------------------------------------------------- step
    def advance(self, vel: np.ndarray, sensor_cmd: np.ndarray, message: float,
                rows: tuple | None = None) -> int:
        """One sample time dt for parsed commands; returns the number of refused moves.

        Brings network, BFS, frontier and coverage up to date. ``rows``
        (optional): the six arrays of :meth:`write_slots`, to be written with
        the step's observations when the step takes the fused kernel;
        :attr:`rows_written` tells whether it did.
        """
        w = self.world
        t_next = self.t + self.dt
        if self._fast and not (self._pending_time
                               and self._pending_time[0].when <= t_next + 1e-12):
            form = self._compiled_form()
            if (form is not None and self._prox.dense_pass(len(self.alive_idx))
                    and self._fused_ready(sensor_cmd, message, form, rows)):
                self._advance_fused(np.ascontiguousarray(vel, dtype=np.float64), sensor_cmd,
                                    message, form, rows)
                self.rows_written = rows is not None
                return 0
        self.rows_written = False
        # Switching off happens before the move, switching on after it (an AR
        # enables its sensor on arrival, Algorithm 2).
        # A deployed AR holds station: it was localised on arrival (Theorem 2)
        # and would lose that by moving. Only flocking moves the formation.
        _k.sensors_off(w.sensing, sensor_cmd, vel, message <= FLOCK)
        collided = w.step(vel, self.dt, self.config.noise, self.rng, self.config.station_noise,
                          self.obstacles, self.t)
        _k.sensors_on(w.sensing, sensor_cmd, w.alive)
        self._finish_advance(message)
        while self._pending_time and self._pending_time[0].when <= self.t + 1e-12:
            # (No refresh per event: the step refreshes once, below.)
            self._step_events.append(self._apply(self._pending_time.pop(0), refresh=False))
        if self.record_trails:
            self.trails.append(w.pos.copy())
        self.refresh()
        # The draws come after the world's, and only for what is switched on:
        # with every realism key 0 the generator's sequence is the paper's.
        if self._distributed:
            self._message_round()
        p_miss = self.config.broadcast_loss
        if p_miss > 0.0:
            missed = self.rng.random(self.n_slots) < p_miss
            missed[LEADER] = False  # the leader sends it
            self.broadcast_missed = missed
        self._draw_sensing()
        return int(_sum(collided, axis=0))

    @property
    def alive_version(self) -> int:
        """Counts changes of the alive set (adapters rebuild their agent lists on a change)."""
        return self.fresh.alive_version

    def _compiled_form(self) -> tuple | None:
        """The current shape's :meth:`Shape.compiled_form`, computed once per shape."""
        fresh = self.fresh
        if fresh.form_version != self.shape_version:
            fresh.form = self.shape.compiled_form()
            fresh.form_version = self.shape_version
        return fresh.form

    def _fused_args(self, shaken: np.ndarray, v: np.ndarray, draws: np.ndarray,
                    maneuver: np.ndarray, sensor_cmd: np.ndarray, message: float, form: tuple,
                    rows: tuple | None) -> tuple:
        """The records of :func:`~swarm_env.kernels.step.move_refresh` (``rows`` None) or of
        :func:`~swarm_env.kernels.step.step_swarm`, the first four from :func:`move_begin`.

        Each record travels as the plain tuple of its fields, in the order of its class in
        ``kernels/records.py`` (the kernel names them again; see ``step_swarm``).
        """
        w, prox, f, fresh = self.world, self._prox, self.frontier, self.fresh
        need_l = fresh.bfs_leader_key != prox.edges_version
        need_f = fresh.bfs_frontier_key != (prox.edges_version, f.version, fresh.alive_version)
        records = (
            (w.pos, shaken, v, self.dt, draws, float(self.config.noise), w.path_length,  # Moves
             w.moved, maneuver, w.sensing, sensor_cmd, w.alive),
            prox.dense_record(),  # ProximityState
            f.record(form, self._sensing_now, fresh.sensing_stale),  # FrontierState
            self.coverage.record(),  # CoverageState
            (_LEADER_SOURCES, self.hops_leader, self.parent_leader, need_l,  # BfsState
             self.hops_frontier, self.parent_frontier, need_f))
        if rows is None:
            return records
        return (*records, (True, self.alive_idx, w.max_speed, self.close_offsets,  # RowsOut
                           message, self.broadcast_missed, *rows))

    def _fused_ready(self, sensor_cmd: np.ndarray, message: float, form: tuple,
                     rows: tuple | None) -> bool:
        """Whether the fused kernel is compiled (here or in the disk cache); see
        :mod:`swarm_env.kernels._background`: on a cold cache a child process compiles it
        from the swarm's second step on (after the first has compiled the call-by-call
        kernels) and the steps take the call-by-call path meanwhile (the same results)."""
        n = self.n_slots
        return _FUSED[rows is not None].ready(
            lambda: self._fused_args(_NO_SHAKEN, np.empty((n, 3)), _NO_DRAWS, np.empty(n, bool),
                                     sensor_cmd, message, form, rows), start=self.step_count > 0)

    def _advance_fused(self, vel: np.ndarray, sensor_cmd: np.ndarray, message: float,
                       form: tuple, rows: tuple | None) -> None:
        """:meth:`advance` of a plain swarm in two kernel calls (:mod:`swarm_env.kernels.step`).

        Taken without obstacles, realism or a world event due, for a primitive
        shape and a swarm the dense proximity pass serves; the same draws and
        results as the call-by-call path below it. ``rows``: the six arrays of
        :meth:`write_slots`, written in the same call (or None).
        """
        w, cfg, prox = self.world, self.config, self._prox
        n = self.n_slots
        v = np.empty((n, 3))
        maneuver = np.empty(n, dtype=bool)
        shaken = _k.move_begin(w.sensing, sensor_cmd, vel, message <= FLOCK, w.alive, w.max_speed,
                               bool(cfg.station_noise), v, maneuver)
        noise = float(cfg.noise)
        draws = self.rng.standard_normal((len(shaken), 3)) if noise > 0 and len(shaken) else _NO_DRAWS
        if w.vehicle is not None:
            # The command becomes the vehicle's move (World.step does the same).
            v, shaken, draws = w.vehicle.track(w.pos, w.alive, v, shaken, draws, self.t)
        w.velocity = v
        f, cov = self.frontier, self.coverage
        args = self._fused_args(shaken, v, draws, maneuver, sensor_cmd, message, form, rows)
        if rows is None:
            # (Not step_swarm with no rows: a process that never asks for rows then
            # never compiles them, which shortens a cold start.)
            pos, prox_out, front, bfs = _k.move_refresh(*args)
        else:
            pos, prox_out, front, bfs = _k.step_swarm(*args)
        w.pos = pos
        prox.commit(*prox_out)  # ProximityResult
        s_idx, recomputed, n_front, n_shape, h_idx, holders, n_covered = front  # FrontierResult
        (ran_l, hops_l, parent_l, diff_l, reached,  # BfsResult
         ran_f, hops_f, parent_f, root_f, diff_f) = bfs
        net_key = (prox.edges_version, self.fresh.alive_version)
        if net_key != self.fresh.network_key:
            self.network = prox.network(w.alive)
            self.fresh.network_key = net_key
        self.n_sensing = len(s_idx)
        if recomputed:
            self.fresh.sensing_stale = False
            f.commit(s_idx, holders, n_front, n_shape, h_idx)
            cov.commit(s_idx, n_covered)
        if ran_l:
            self.fresh.bfs_leader_key = prox.edges_version
        if ran_f:
            self.fresh.bfs_frontier_key = (prox.edges_version, f.version, self.fresh.alive_version)
        self._take_bfs((hops_l, parent_l, diff_l, reached) if ran_l else None,
                       (hops_f, parent_f, root_f, diff_f) if ran_f else None)
        self._finish_advance(message)
        if self.record_trails:
            self.trails.append(w.pos.copy())

    def _finish_advance(self, message: float) -> None:
        bcast = np.empty(4)
        bcast[:3] = self.world.velocity[LEADER]
        bcast[3] = message
        self.broadcast = bcast
        self.t += self.dt
        self.step_count += 1
        self._step_events = []

    def _update_connected(self) -> None:
        ckey = (self.fresh.bfs_version, self.fresh.alive_version)
        if ckey != self.fresh.conn_key:
            self.fresh.conn_key = ckey
            m = len(self.alive_idx)
            self.connected_fraction = self._n_reached / m if m else 0.0

    def outcome(self, n_collisions: int) -> tuple[float, bool, bool, dict]:
        """Team reward, terminated, truncated and the team info of the step just taken.

        Applies the timeline's next "formed" event when the formation is
        complete (the step's reward and info are those before it, its
        observations those after it); marks the episode ended when it is.
        """
        cov = self.coverage.fraction
        r_cov = self.config.reward_coverage * (cov - self._last_coverage)
        self._last_coverage = cov
        r_disc = -self.config.reward_disconnect * (1.0 - self.connected_fraction)
        r_time = -self.config.reward_time * self.dt
        info = self.team_info(r_cov, r_disc, r_time, n_collisions)
        sc = self.scenario
        # The team reward (float64) travels in the info too: adapters that hand it
        # on in other dtypes or per AR read it there, whatever the scenario's hook.
        reward = info["reward"] = hook_reward(sc, sc.reward(info, self))
        if self.config.agent_reward == "difference":
            info["agent_rewards"] = self._difference_rewards(reward, r_cov)
        covered = hook_covered(sc, sc.covered(info, self))
        out_of_time = self.step_count >= self.config.max_steps
        alive = len(self.alive_idx) > 0
        next_phase = covered and bool(self._pending_formed) and alive and not out_of_time
        if next_phase:
            for hook in self.pre_event_hooks:
                hook(info)
            # The next formation of the timeline starts from this state.
            self._step_events.append(self._apply(self._pending_formed.pop(0)))
            info["n_events"] = len(self._step_events)
        # A formed swarm with a timed event still to come (a failure at t = 900 s) waits for it,
        # holding its formation, rather than ending with the event silently never applied.
        terminated = (self.config.terminate_on_cover and covered and not next_phase
                      and not self._pending_formed and not self._pending_time) or not alive
        truncated = out_of_time and not terminated
        if terminated or truncated:
            self.done = True
        return reward, terminated, truncated, info

    def _difference_rewards(self, reward: float, r_cov: float) -> np.ndarray:
        """(n_slots,) float64: the team reward with its coverage term replaced, per AR, by the
        change of the fraction only that AR covers (``agent_reward="difference"``).

        The disconnection and time terms (or a scenario's own reward beside the
        coverage term) stay team terms. Every slot has a value; those of slots
        without an AR before the step mean nothing.
        """
        unique = self.coverage.unique_fraction()
        out = reward - r_cov + self.config.reward_coverage * (unique - self._last_unique)
        self._last_unique = unique
        return out

    def _apply(self, ev: Event, refresh: bool = True) -> dict:
        """Apply one timeline event now; returns its JSON-ready record (``SwarmView.events``).

        A "formed" event's record carries ``phase`` (``"shape"``, ``"failure"``,
        ``"add"``): the metrics start a new phase there.
        """
        rec: dict[str, Any] = {"kind": ev.kind, "when": ev.when, "t": self.t, "step": self.step_count}
        if ev.kind == "destroy":
            if ev.agents:
                slots = [i for i in ev.agents if self.world.alive[i]]
                ok = True
            else:
                picked, ok = choose_failures(self.view, ev.fraction, self.events_rng)
                slots = [int(i) for i in picked]
            if slots:
                self.world.destroy(slots)
                if refresh:
                    self.refresh()
            rec.update(destroyed=len(slots), failure_partitioned=not ok)
            phase = "failure"
        elif ev.kind == "add":
            added = self.add(ev.count)
            rec.update(added=len(added))
            phase = "add"
        else:
            shape = ev.shape() if callable(ev.shape) and not isinstance(ev.shape, Shape) else ev.shape
            self.set_shape(shape)
            phase = "shape"
        if not ev.at_time:
            rec["phase"] = phase
        return rec

    def refresh(self) -> None:
        """Bring network, BFS, frontier and coverage up to date with the world state.

        Each piece is recomputed only when what it depends on changed: in the
        paper's Algorithm 1 one AR moves at a time, the neighbour graph rarely
        changes, and the BFS (hops, parents) is then reused as it is.
        """
        w = self.world
        prox = self._prox
        moved = prox.update(w.pos, w.alive)
        alive_key = w.alive.tobytes()
        if alive_key != self.fresh.alive_key:
            self.fresh.alive_key = alive_key
            self.fresh.alive_version += 1
            idx = w.alive.nonzero()[0]
            idx.setflags(write=False)
            self.alive_idx = idx
        net_key = (prox.edges_version, self.fresh.alive_version)
        if net_key != self.fresh.network_key:
            self.network: Network = prox.network(w.alive)
            self.fresh.network_key = net_key
        sensing = self._sensing_now  # updated in place
        s_idx, changed = _k.sensing_update(w.sensing, w.alive, sensing, moved)
        self.n_sensing = len(s_idx)
        if changed or self.fresh.sensing_stale:
            # frontierPts and coverage depend only on the sensing ARs and their
            # positions: skipped while those stay as they are.
            self.fresh.sensing_stale = False
            self.frontier.recompute(w.pos, sensing, s_idx, self.shape)
            self.coverage.recompute(w.pos, s_idx)
        graph = self.network
        # (The kernel directly: bfs_hops' checks cost more than the search.)
        searches = {}
        if self.fresh.bfs_leader_key != prox.edges_version:
            self.fresh.bfs_leader_key = prox.edges_version
            searches["leader"] = (graph.indptr, graph.indices, _LEADER_SOURCES, self.hops_leader,
                                  self.parent_leader)
        fkey = (prox.edges_version, self.frontier.version, self.fresh.alive_version)
        if fkey != self.fresh.bfs_frontier_key:
            self.fresh.bfs_frontier_key = fkey
            # (Holders sense, so they are alive.)
            # (A writable copy: the fused step passes a writable array, and one
            # signature means one compilation of the kernel.)
            searches["frontier"] = (graph.indptr, graph.indices, self.frontier.holder_idx.copy(),
                                    self.hops_frontier, self.parent_frontier)
        if len(searches) == 2 and len(self.alive_idx) >= SPLIT_MIN and _pool.parts() > 1:
            # A large swarm: the two trees are searched at once, on two cores.
            found = dict(zip(searches, _pool.run(_k.bfs_changed, list(searches.values()))))
        else:
            found = {key: _k.bfs_changed(*args) for key, args in searches.items()}
        leader = frontier = None
        if "leader" in found:
            hops, parent, _, diff, reached = found["leader"]
            leader = (hops, parent, diff, reached)
        if "frontier" in found:
            frontier = found["frontier"][:4]
        self._take_bfs(leader, frontier)

    def _take_bfs(self, leader: tuple | None, frontier: tuple | None) -> None:
        """Keep the results of the BFS that ran: ``(hops, parent, changed, reached)`` of the
        leader's tree, ``(hops, parent, root, changed)`` of the frontier tree."""
        changed = False
        if leader is not None:
            hops, parent, diff, reached = leader
            # The leader's BFS reaches exactly its component: alive ARs only
            # (the graph has no edge to a dead AR, and the leader cannot die).
            self._n_reached = int(reached)
            if diff:
                self.hops_leader, self.parent_leader = hops, parent
                changed = True
        if frontier is not None:
            hops, parent, root, diff = frontier
            if diff:
                self.hops_frontier, self.parent_frontier = hops, parent
                changed = True
            self.nearest_holder = root
        if changed:
            self.fresh.bfs_version += 1
        self._update_connected()

    def team_info(self, r_cov: float, r_disc: float, r_time: float, n_coll: int) -> dict:
        """The team info of the current state (see the ParallelEnv's docstring)."""
        return {
            "t": self.t,
            "step": self.step_count,
            "coverage": self.coverage.fraction,
            "coverage_stderr": self.coverage.stderr,
            "n_frontier": self.frontier.n_frontier,
            "n_frontier_holders": len(self.frontier.holder_idx),
            "n_shape_pts": self.frontier.n_shape_pts,
            "connected": self.connected_fraction == 1.0,
            "connected_fraction": self.connected_fraction,
            "n_components": 1 if self.connected_fraction == 1.0 else self.network.n_components,
            "n_alive": len(self.alive_idx),
            "n_sensing": self.n_sensing,
            "collisions": n_coll,
            "reward_coverage": r_cov,
            "reward_disconnect": r_disc,
            "reward_time": r_time,
            # The team reward: the terms' sum, or the scenario's hook (set by outcome()).
            "reward": r_cov + r_disc + r_time,
            # Timeline events applied in this step (swarm_env.scenario.Event); their records
            # are SwarmView.events: infos hold numbers only, which every RL library can batch.
            "n_events": len(self._step_events),
        }

    # ----------------------------------------------------------- world events
    def destroy(self, slots: list[int]) -> None:
        """Destroy the ARs of ``slots`` now (Section 5; checked by the caller)."""
        self.world.destroy(slots)
        self.refresh()

    def add(self, m: int) -> np.ndarray:
        """Add ``m`` reserve ARs within rendezvous_eps of the leader (Section 5); their slots."""
        slots = self.world.add(int(m), self.config.rendezvous_eps, self.rng)
        self.refresh()
        return slots

    def set_shape(self, shape: Any) -> None:
        """Give the leader a new user-specified shape (Section 6.1.2).

        Raises ``ValueError`` (naming ``shape``) for a shape whose coverage
        sample would exceed ``memory_cap_gib``, before anything is allocated.
        """
        shape = as_shape(shape, "shape")
        self.config.check_memory(shape)
        # The coverage sample first: a shape it cannot sample (a microscopic mesh)
        # raises before the swarm changes.
        coverage = CoverageTracker(shape, self.r_sc, self.config.coverage_samples, self.rng,
                                   self.n_slots)
        self.shape = shape
        self.shape_version += 1
        self.frontier.invalidate_shape()
        self.coverage = coverage
        self.fresh.sensing_stale = True
        self.refresh()
        self._start_rewards()

    # ------------------------------------------------------------ observations
    def _close_args(self) -> tuple:
        """:func:`~swarm_env._kernels.close_block`'s inputs: the fields of a
        :class:`~swarm_env.kernels.records.CloseInputs`, in order (the kernel names them)."""
        w, prox = self.world, self._prox
        return (prox.close_idx, prox.close_valid, prox.close_nb, w.pos, self.seen_hops_leader,
                self.seen_hops_frontier, w.sensing, self.seen_parent_leader,
                self.seen_parent_frontier, LEADER, w.max_speed, self.close_offsets)

    def _perturb_close(self, rows: np.ndarray, dest: np.ndarray, close: np.ndarray) -> None:
        if self.noisy_sensing:
            # Measured, not true, relative positions (A1 relaxed): the world keeps the truth.
            _k.perturb_close(rows, dest, self.close_offsets, self.config.k_close,
                             self._close_noise, self.sense_noise, self.sense_noise_bearing, close)

    def write_close(self, rows: np.ndarray, dest: np.ndarray, close: np.ndarray,
                    own: np.ndarray) -> None:
        """The close and self blocks of the ARs ``rows`` (r,) into rows ``dest`` (r,).

        ``close`` (.., close_offsets[-1]) and ``own`` (.., 5) float32 are written
        in the schema's layout (:meth:`ObsLayout.views` gives the keys).
        """
        args = self._close_args()
        parts = _pool.parts() if len(rows) >= SPLIT_MIN else 1
        # (Each part writes the rows of its own ARs: a large swarm's in parts at once.)
        _pool.run(_k.close_block, [(rows[c], dest[c], args, close, own)
                                   for c in _pool.chunks(len(rows), parts)])
        self._perturb_close(rows, dest, close)

    def perturb_frontier(self, vec: np.ndarray, rows: np.ndarray) -> None:
        """Apply this step's sensing error to frontierPt vectors in place (nothing if exact).

        Parameters
        ----------
        vec : (r, Q, 3) float32
            The frontierPt vectors of the slots ``rows`` (r,); zero rows stay zero.
        """
        if self.noisy_sensing:
            _k.perturb_vectors(vec, rows, self._frontier_noise, self.sense_noise,
                               self.sense_noise_bearing)

    def frontier_rel(self) -> np.ndarray | None:
        """(n_slots, Q, 3) float32 frontierPt vectors of every slot with this step's error.

        None with exact sensing: ``frontier_mask`` times the fixed senseSphere
        vectors is then the answer, built where needed.
        """
        if not self.noisy_sensing:
            return None
        mask = self.frontier.frontier & self.world.alive[:, None]
        vec = np.where(mask[..., None], self.frontier_template, np.float32(0.0))
        self.perturb_frontier(vec, np.arange(self.n_slots))
        return vec

    def write_slots(self, close: np.ndarray, own: np.ndarray, fmask: np.ndarray,
                    bcast: np.ndarray, gpos: np.ndarray, alive: np.ndarray) -> None:
        """Every slot's observation rows (zeros for slots without an alive AR).

        ``close`` (n_slots, W), ``own`` (n_slots, 5), ``fmask`` (n_slots, Q),
        ``bcast`` (n_slots, 4), ``gpos`` (n_slots, 3) float32 and ``alive``
        (n_slots,) bool are overwritten whole.
        """
        a = self.alive_idx
        w = self.world
        _k.slots_block(a, self._close_args(), self.frontier.frontier, w.alive, self.broadcast,
                       self.broadcast_missed, close, own, fmask, bcast, gpos, alive)
        self._perturb_close(a, a, close)

    def state(self) -> np.ndarray:
        """The centralised state, (n_slots * 7,) float32 (:mod:`swarm_env.engine.state`)."""
        w = self.world
        if not w.alive[LEADER]:
            # The leader cannot be destroyed: it is absent only before the first reset.
            raise RuntimeError("state() called before reset()")
        return state_vector(w.pos, w.alive, w.sensing, self.hops_leader, self.hops_frontier,
                            self.r_sc)
