"""The PettingZoo ParallelEnv: the only module that knows PettingZoo/Gymnasium."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from pettingzoo import ParallelEnv

from . import _kernels as _k
from .config import SwarmConfig
from .frontier import CoverageTracker, FrontierMap
from .geometry import Shape, as_shape, sense_sphere_directions
from .network import Network, Proximity, build_network
from .schema import OBS_KEYS, ObsLayout
from .state import state_bounds, state_vector
from .world import LEADER, World, deploy_paper, deploy_rendezvoused

__all__ = ["SwarmEnv", "StackedObservations", "ACTION_DIM", "SENSOR_ON", "SENSOR_OFF", "FLOCK"]

ACTION_DIM = 5
SENSOR_ON = 0.5   # action[3] above this switches the sensor on
SENSOR_OFF = -0.5  # action[3] below this switches it off
FLOCK = 0.5  # the leader's message above this means "flock": deployed ARs may move
# Observation blocks (schema.OBS_SCHEMA's ``block``): keys computed together,
# as views into one array, and compared row by row with the previous step's
# (the frontier keys, shared zeros but for the holders, are renewed whole: see
# _frontier_block).
_BLOCK_KEYS = {"close": ObsLayout(1, 1, 1, 1.0).keys("close"), "self": ("self",)}
# The per-agent columns _observations renews row by row.
_COLUMN_KEYS = _BLOCK_KEYS["close"] + _BLOCK_KEYS["self"]
_NO_ROWS = np.zeros(0, dtype=np.intp)
_LEADER_SOURCES = np.array([LEADER], dtype=np.int64)

# The hot paths call ufunc reductions and ndarray methods directly: np.any,
# ndarray.any/.sum, np.take and np.flatnonzero first run Python-level helpers,
# which on the small per-step arrays cost as much as the work itself.
_any = np.logical_or.reduce
_sum = np.add.reduce


def _as_self(b: np.ndarray) -> dict[str, np.ndarray]:
    return {"self": b}


# Steps of row-wise column updates before a block's columns are refreshed whole.
_MAX_COLUMN_AGE = 32
# global_pos of every AR but the leader: one shared read-only array.
_ZERO3 = np.zeros(3, np.float32)
_ZERO3.setflags(write=False)
# Identity first: cheaper than reading .kind, and true for almost every action.
_F32 = np.dtype(np.float32)
_REAL = (int, float, np.integer, np.floating)


class _ActionTypeError(ValueError):
    """An action that is not real numbers (told apart from numpy's own errors)."""


def _bad_action_value(x: Any) -> bool:
    # Nested sequences are left to the shape check, which names them better.
    if isinstance(x, (list, tuple, np.ndarray)):
        return False
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, _REAL):
        return True
    return isinstance(x, int) and abs(x) >= 2**1023  # beyond float64


def _real_action(value: Any) -> bool:
    """Whether an action holds only real numbers (no bool, str, complex, object, huge int)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    try:
        return not any(_bad_action_value(x) for x in value)
    except TypeError:  # not iterable: the shape check reports it
        return True


def _action_kind(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of dtype {value.dtype}"
    x = next(x for x in value if _bad_action_value(x))
    text = repr(x)
    return f"{type(x).__name__} {text if len(text) <= 24 else text[:12] + '...'}"


def _agent_dicts(c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11) -> list[dict]:
    """One observation dict per agent from the 12 columns (lists over agents) in OBS_KEYS order."""
    # A dict display with constant keys builds twice as fast as dict(zip(keys, row)).
    return [{"close_rel": a0, "close_mask": a1, "close_id": a2, "close_hops": a3,
             "close_flags": a4, "parents_rel": a5, "parents_id": a6, "frontier_rel": a7,
             "frontier_mask": a8, "self": a9, "broadcast": a10, "global_pos": a11}
            for a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11
            in zip(c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11)]


class _Stacked(Mapping):
    """Each observation key stacked over agents, read-only; some keys built on first access.

    ``frontier_rel`` and ``frontier_mask`` are all zero except in the rows of
    frontierPt holders (a few percent of the points), ``broadcast`` and
    ``global_pos`` are one array shared by every agent (zeros but for the
    leader): the env hands agents these shared arrays and builds the stacked
    form only when a controller asks for it.
    """

    def __init__(self, arrays: dict[str, np.ndarray], lazy: dict[str, Any]):
        self._arrays = arrays
        self._lazy = lazy

    def __getitem__(self, key: str) -> np.ndarray:
        arr = self._arrays.get(key)
        if arr is None:
            make = self._lazy.pop(key)  # KeyError for an unknown key, as a dict raises
            arr = make()
            arr.setflags(write=False)
            self._arrays[key] = arr
        return arr

    def __iter__(self):
        return iter(OBS_KEYS)

    def __len__(self) -> int:
        return len(OBS_KEYS)

    def __contains__(self, key: object) -> bool:
        return key in OBS_KEYS

    def __repr__(self) -> str:
        return f"_Stacked({list(OBS_KEYS)})"

    def __reduce__(self):
        # Pickled (e.g. sent to another process) as the plain dict of its arrays.
        return dict, (dict(self.items()),)


class StackedObservations(dict):
    """The per-agent observation dict, plus the same data stacked over agents.

    It *is* the ``{agent: obs}`` dict of the PettingZoo API. ``stacked`` (a
    read-only mapping) holds each observation key as one array over ``agents``
    (row ``k`` is agent ``agents[k]``), so vectorised controllers need not
    re-stack 100 small dicts; ``slots`` (m,) int are the agents' AR slots.
    """

    def __init__(self, per_agent: Mapping | Iterable, stacked: Mapping[str, np.ndarray],
                 agents: list[str], slots: np.ndarray):
        super().__init__(per_agent)
        self.stacked = stacked
        self.agents = agents
        self.slots = slots


class SwarmEnv(ParallelEnv, EzPickle):
    """N autonomous robots (ARs) forming a user-specified 3D shape (Kim 2022).

    ## Description
    ARs ``u_1 .. u_N`` move in 3D by Eq. (10). ``u_1`` is the leader: the only AR
    with global coordinates and access to the shape (A4). An AR that switches its
    proximity sensor on (Algorithm 2) covers the ball of radius ``r_sc`` around it;
    the task is to cover the shape while the network stays connected. Agents are
    named ``"u_1" .. "u_{N + n_reserve}"``; reserve ARs join ``agents`` when added
    with :meth:`add_agents`, destroyed ARs leave it (terminated).

    ## Action space
    ``Box(-1, 1, (5,), float32)`` per AR:

    | index | meaning |
    |---|---|
    | 0-2 | velocity command V_i / S_i; the vector is norm-clipped to 1, so the world enforces ``||V_i|| <= S_i`` |
    | 3 | sensor: ``> 0.5`` switch on (EnableSensor), ``< -0.5`` switch off, otherwise keep |
    | 4 | message: only the leader's is used; broadcast to every AR next step; ``> 0.5`` also means *flock* |

    A deployed AR (sensor on) holds station: its velocity command is ignored
    unless the leader's message this step is ``> 0.5`` (flocking, A4), when every
    AR follows its own command. Switching off takes effect before the move, so
    ``[v, -1, ...]`` undeploys and moves in one step; switching on takes effect
    after it. Values outside [-1, 1] are clipped; NaN or inf raises
    ``ValueError``. An agent missing from the action dict keeps still and keeps
    its sensor state.

    ## Observation space
    A ``Dict`` of float32 arrays per AR (K = ``k_close``, Q = distinct senseSphere
    points, 182 for the paper's 20 x 20 grid). Only what the paper grants an AR:

    | key | shape | content |
    |---|---|---|
    | ``close_rel`` | (K, 3) | relative coordinates of the K nearest closeARs (distance < 2 r_sc, A1), metres, zero-padded |
    | ``close_mask`` | (K,) | 1 for a real closeAR, 0 for padding |
    | ``close_id`` | (K,) | communication id of each closeAR (slot index, ``u_{id+1}``), -1 padding |
    | ``close_hops`` | (K, 2) | their BFS hop counts (to the leader, to the nearest frontierPt holder), -1 unreachable/padding |
    | ``close_flags`` | (K, 5) | neighbour (< r_sc and line of sight), sensor on, is my parent in the leader tree, is my parent towards the nearest frontier holder, is the leader |
    | ``parents_rel`` | (2, 3) | relative coordinates of my BFS parents: in the spanning tree T rooted at the leader, and towards the nearest frontierPt holder (Algorithm 1, line 6); zero if none |
    | ``parents_id`` | (2,) | their ids, -1 if none (the leader and the holders themselves have none) |
    | ``frontier_rel`` | (Q, 3) | own frontierPts relative to the AR (A2), zero where not a frontierPt |
    | ``frontier_mask`` | (Q,) | 1 where senseSphere point q is a frontierPt |
    | ``self`` | (5,) | own hops to leader, own hops to nearest frontier holder, sensor on, is leader, S_i (m/s) |
    | ``broadcast`` | (4,) | the leader's velocity command (m/s) and message from the previous step (A4) |
    | ``global_pos`` | (3,) | the leader's global position; zeros for every other AR |

    Observation arrays are read-only views: the env recomputes only what changed
    since the previous step and shares unchanged rows between steps, so an
    observation once returned never changes; copy an array to modify it. Every
    AR without frontierPts gets the same zero arrays for ``frontier_rel`` and
    ``frontier_mask``, and every AR the same ``broadcast`` array. Ties between
    equally distant closeARs are ordered by id.

    ## State
    ``state()`` is the hidden simulator state for centralised critics (no AR
    observes it): a 1-D float32 vector of ``n_slots * 7`` entries, one row of
    7 per AR slot (``n_slots = n_agents + n_reserve``, alive or not, so the
    length never changes during an episode); ``state().reshape(n_slots, 7)``
    gives row ``i`` for agent ``u_{i+1}``. ``state_space`` is the matching
    ``Box``, one object built with the env. The columns
    (:data:`swarm_env.state.STATE_COLUMNS`):

    | columns | name | content | bounds |
    |---|---|---|---|
    | 0-2 | ``rel_pos`` | position relative to the leader's, divided by ``r_sc`` (the leader's row: 0) | ± float32 max (clipped there: always finite) |
    | 3 | ``alive`` | 1 while the AR is present and not destroyed | [0, 1] |
    | 4 | ``sensor_on`` | 1 while its proximity sensor is on | [0, 1] |
    | 5 | ``hops_leader`` | BFS hops to the leader, -1 if unreachable (unscaled) | [-1, n_slots - 1] |
    | 6 | ``hops_frontier`` | BFS hops to the nearest frontierPt holder, -1 if unreachable or none (unscaled) | [-1, n_slots - 1] |

    Rows of slots without an alive AR (destroyed, or reserves not yet added)
    are ``0 0 0 0 0 -1 -1``. It reflects world events (:meth:`destroy`,
    :meth:`add_agents`) at once; calling it before the first ``reset``
    raises ``RuntimeError``.

    ## Rewards
    One team reward for every AR: ``reward_coverage * (coverage gained) -
    reward_disconnect * (fraction of alive ARs cut off from the leader) -
    reward_time * dt``. Each term is reported in ``infos``.

    ## Episode end
    Terminated when no frontierPt remains while some shapePt exists (the shape is
    covered, Theorem 1) and ``terminate_on_cover`` is set; a destroyed AR is
    terminated individually. Truncated at ``max_steps``. Stepping after the end
    raises ``RuntimeError``.

    ## Info
    ``infos[agent]`` is the same team dict for every agent: ``t`` (s), ``step``,
    ``coverage`` and ``coverage_stderr``, ``n_frontier``, ``n_frontier_holders``,
    ``connected``, ``connected_fraction``, ``n_components``, ``n_alive``,
    ``n_sensing``, ``collisions``, and the reward terms.

    ## Arguments
    See :class:`~swarm_env.config.SwarmConfig`; ``scenario`` selects a preset.
    """

    metadata = {
        "name": "swarm_formation_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, **kwargs: Any):
        EzPickle.__init__(self, **kwargs)
        self.config = cfg = SwarmConfig.from_kwargs(**kwargs)
        self.render_mode = cfg.render_mode
        self.shape: Shape = cfg.shape
        self.obstacles: tuple[Shape, ...] = cfg.obstacles
        self.r_sc = cfg.r_sc
        self.dt = cfg.dt
        self.n_slots = cfg.n_slots
        self.possible_agents = [f"u_{i + 1}" for i in range(self.n_slots)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        self.dirs = sense_sphere_directions(cfg.sense_grid)
        self.q = len(self.dirs)
        self._frontier_template = (self.r_sc * self.dirs).astype(np.float32)
        # The frontier arrays of every AR without frontierPts: shared, read-only.
        self._zero_rel = np.zeros((self.q, 3), np.float32)
        self._zero_mask = np.zeros(self.q, np.float32)
        self._zero_rel.setflags(write=False)
        self._zero_mask.setflags(write=False)
        self._build_spaces()
        # Built once: PettingZoo's tests and TorchRL read it as an attribute.
        self.state_space = spaces.Box(*state_bounds(self.n_slots), dtype=np.float32)
        self.world = World(self.n_slots, cfg.max_speeds())
        self.frontier = FrontierMap(self.dirs, self.r_sc, self.n_slots)
        self._prox = Proximity(self.n_slots, self.r_sc, cfg.k_close, self.obstacles)
        self._reset_caches()
        self.agents: list[str] = []
        self._rng: np.random.Generator | None = None
        self._done = True
        self._renderer = None
        self.trails: list[np.ndarray] = []

    # ------------------------------------------------------------------ spaces
    def _build_spaces(self) -> None:
        self.layout = layout = ObsLayout(self.config.k_close, self.q, self.n_slots, self.r_sc)
        obs_space = spaces.Dict({key: spaces.Box(*layout.bounds(key), dtype=np.float32)
                                 for key in OBS_KEYS})
        act_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), dtype=np.float32)
        # One object per agent, built once: the API test checks identity.
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: act_space for a in self.possible_agents}
        self.shared_observation_space = obs_space
        self.shared_action_space = act_space

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[agent]

    # ------------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` creates the episode's one Generator."""
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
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
            pos = deploy_rendezvoused(cfg.n_agents, cfg.rendezvous_eps, self._rng)
        else:
            pos = deploy_paper(cfg.n_agents, cfg.init_extent, self.r_sc, self._rng,
                               self.obstacles)
        self.world.place(pos)
        self.shape = cfg.shape
        self.frontier = FrontierMap(self.dirs, self.r_sc, self.n_slots)
        self.coverage = CoverageTracker(self.shape, self.r_sc, cfg.coverage_samples, self._rng,
                                        self.n_slots)
        self._reset_caches()
        self.t = 0.0
        self.step_count = 0
        self.broadcast = np.zeros(4)
        self._pending_failures = sorted(cfg.failures)
        self._done = False
        self.trails = [self.world.pos.copy()] if self.render_mode else []
        self._refresh()
        self.agents = list(self._alive_names)
        self._last_coverage = self.coverage.fraction
        info = self._team_info(0.0, 0.0, 0.0, 0)
        obs = self._observations()
        return obs, dict.fromkeys(self.agents, info)

    def _reset_caches(self) -> None:
        """Forget every derived quantity: the next _refresh() recomputes all of it.

        Between steps, ``_refresh`` and ``_stacked`` recompute only what changed.
        Each cached piece carries the key of what it was computed from: versions
        that count changes (of the alive set, the neighbour edges, the closeAR
        lists, the BFS results, the positions) or the raw bytes of small inputs.
        """
        self._prox.reset()
        self._alive_key: bytes | None = None
        self._alive_ver = 0
        self._alive_idx = np.zeros(0, dtype=np.intp)
        self._alive_prefix = True  # _alive_idx is 0 .. m - 1
        self._alive_names: list[str] = []
        self._network_key: tuple | None = None
        self._bfs_leader_key: int | None = None
        self._bfs_frontier_key: tuple | None = None
        self._bfs_ver = 0
        self._conn_key: tuple | None = None
        self._sensing_now = np.zeros(self.n_slots, dtype=bool)  # alive with the sensor on
        self._sensing_stale = True  # frontier and coverage must be recomputed
        self._blocks: dict[str, tuple] = {}
        self._key_rows: dict[str, np.ndarray | None] = {}
        self._cols: dict[str, list] = {}
        self._cols_key: int | None = None
        self._col_age: dict[str, int] = {}
        # Where each close key lies in a row of the close block (schema order).
        self._close_bounds = self.layout.offsets("close")
        n = self.n_slots
        self._frontier_block_ver: tuple | None = None
        self._frontier_new = True  # the frontier block was replaced: renew its columns
        self._bcast: np.ndarray | None = None
        self._lead_pos: np.ndarray | None = None
        minus = np.full(n, -1, dtype=np.int64)
        self.hops_leader, self.parent_leader = minus.copy(), minus.copy()
        self._n_reached = 0
        self.hops_frontier, self.parent_frontier, self.nearest_holder = minus.copy(), minus.copy(), minus

    # -------------------------------------------------------------------- step
    def step(self, actions: Mapping[str, Any]):
        """Advance one sample time dt. See the class docstring for the spaces."""
        if self._done:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        vel, sensor_cmd, message = self._parse_actions(actions)
        prev_agents = self.agents
        n_collisions = self._advance(vel, sensor_cmd, message)
        return self._finish_step(prev_agents, n_collisions)

    def _advance(self, vel: np.ndarray, sensor_cmd: np.ndarray, message: float) -> int:
        """The world's step for parsed commands; returns the number of refused moves.

        ``vel`` (n_slots, 3) m/s, ``sensor_cmd`` (n_slots,) in {-1, 0, 1} and the
        leader's ``message`` are what ``_k.parse_actions`` makes of the actions.
        Brings network, BFS, frontier and coverage up to date. Shared by
        :meth:`step` and the vector env (``swarm_env.vector``).
        """
        w = self.world
        # Switching off happens before the move, switching on after it (an AR
        # enables its sensor on arrival, Algorithm 2).
        # A deployed AR holds station: it was localised on arrival (Theorem 2)
        # and would lose that by moving. Only flocking moves the formation.
        _k.sensors_off(w.sensing, sensor_cmd, vel, message <= FLOCK)
        collided = w.step(vel, self.dt, self.config.noise, self._rng,
                          self.config.station_noise, self.obstacles)
        _k.sensors_on(w.sensing, sensor_cmd, w.alive)
        bcast = np.empty(4)
        bcast[:3] = w.velocity[LEADER]
        bcast[3] = message
        self.broadcast = bcast
        self.t += self.dt
        self.step_count += 1
        while self._pending_failures and self._pending_failures[0][0] <= self.t + 1e-12:
            _, idx = self._pending_failures.pop(0)
            if w.alive[idx]:
                w.destroy(idx)
        if self.render_mode:
            self.trails.append(w.pos.copy())
        self._refresh()
        return int(_sum(collided, axis=0))

    def _outcome(self, n_collisions: int) -> tuple[float, bool, bool, dict]:
        """Team reward, terminated, truncated and the team info of the step just taken.

        Marks the episode ended when it is.
        """
        cov = self.coverage.fraction
        r_cov = self.config.reward_coverage * (cov - self._last_coverage)
        self._last_coverage = cov
        r_disc = -self.config.reward_disconnect * (1.0 - self._connected_fraction)
        r_time = -self.config.reward_time * self.dt
        reward = r_cov + r_disc + r_time
        # No frontierPt left (Theorem 1), and the sensing ARs do touch the shape: by
        # a shapePt, or -- for a shape smaller than one ball -- by covering it.
        covered = self.frontier.n_frontier == 0 and (
            self.frontier.n_shape_pts > 0 or self.coverage.fraction > 0.0)
        terminated = (self.config.terminate_on_cover and covered) or len(self._alive_idx) == 0
        truncated = self.step_count >= self.config.max_steps and not terminated
        if terminated or truncated:
            self._done = True
        return reward, terminated, truncated, self._team_info(r_cov, r_disc, r_time, n_collisions)

    def _finish_step(self, prev_agents: list[str], n_collisions: int):
        reward, terminated_all, truncated_all, info = self._outcome(n_collisions)
        alive_now = self._alive_names
        # The same values for every agent: dict.fromkeys builds these at C speed.
        rewards = dict.fromkeys(prev_agents, reward)
        same_agents = prev_agents == alive_now
        if same_agents:
            terminations = dict.fromkeys(prev_agents, terminated_all)
        else:
            alive_set = set(alive_now)
            terminations = {a: terminated_all or a not in alive_set for a in prev_agents}
        truncations = dict.fromkeys(prev_agents, truncated_all)
        infos = dict.fromkeys(prev_agents, info)
        obs = self._observations(extra=() if same_agents else prev_agents)
        if terminated_all or truncated_all:
            self.agents = []
        else:
            self.agents = list(alive_now)
        if not same_agents:
            for a in self.agents:
                # Agents added this step (Section 5) join with a neutral first entry.
                if a not in rewards:
                    rewards[a] = 0.0
                    terminations[a] = truncations[a] = False
                    infos[a] = info
        return obs, rewards, terminations, truncations, infos

    def _parse_actions(self, actions: Mapping[str, Any]):
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        n = self.n_slots
        if not actions:
            return np.zeros((n, 3)), np.zeros(n), 0.0
        names = list(actions)
        if names == self._alive_names:
            # The usual case: one action per alive agent, in env.agents order.
            slots = self._alive_idx
            values = list(actions.values())
        else:
            names, slots = self._action_slots(actions, names)
            if not names:
                return np.zeros((n, 3)), np.zeros(n), 0.0
            values = [actions[a] for a in names]
        try:
            # float32 (the action space's dtype) is read as it is: the kernel
            # widens it exactly, and skipping the float64 copy saves time.
            arr = np.array(values)
            if arr.dtype != np.float32 or not all(
                    type(v) is np.ndarray and (v.dtype is _F32 or v.dtype.kind == "f")
                    for v in values):
                # numpy would read True, "0.5" or 1+2j as a number (or raise
                # OverflowError for an int >= 2**1024): each action is checked.
                bad = next((a for a, v in zip(names, values) if not _real_action(v)), None)
                if bad is not None:
                    raise _ActionTypeError(f"action for {bad!r} must hold real numbers (int or "
                                           f"float), got {_action_kind(actions[bad])}")
                arr = np.array(values, dtype=np.float64)
        except _ActionTypeError:
            raise
        except (TypeError, ValueError, OverflowError):
            arr = None
        if arr is None or arr.shape != (len(names), ACTION_DIM):
            for a in names:
                shp = np.shape(actions[a])
                if shp != (ACTION_DIM,):
                    raise ValueError(f"action for {a!r} has shape {shp}; expected ({ACTION_DIM},)")
            raise ValueError("actions must be numeric arrays of shape (5,)")
        vel = np.empty((n, 3))
        sensor = np.empty(n)
        bad = _k.parse_actions(arr, slots, self.world.max_speed, SENSOR_ON, SENSOR_OFF, vel, sensor)
        if bad >= 0:
            bad = [names[k] for k in np.flatnonzero(~np.all(np.isfinite(arr), axis=1))]
            raise ValueError(f"action for {bad[0]!r} contains NaN or inf (agents: {bad})")
        if slots[0] == LEADER:
            message = float(min(max(arr[0, 4], -1.0), 1.0))
        else:
            lead = np.flatnonzero(slots == LEADER)
            message = float(min(max(arr[lead[0], 4], -1.0), 1.0)) if len(lead) else 0.0
        return vel, sensor, message

    def _action_slots(self, actions: Mapping[str, Any], names: list[str]
                      ) -> tuple[list[str], np.ndarray]:
        """Slots of the agents named in ``actions``; unknown or dead agents raise or drop."""
        n = self.n_slots
        try:
            slots = np.fromiter((self.agent_name_mapping[a] for a in names), np.intp, len(names))
        except KeyError as exc:
            raise ValueError(f"unknown agent {exc.args[0]!r} in actions; agents are "
                             f"'u_1'..'u_{n}'") from None
        if not np.all(self.world.alive[slots]):
            gone = ~self.world.alive[slots]
            listed = set(self.agents)
            stray = [names[k] for k in np.flatnonzero(gone) if names[k] not in listed]
            if stray:
                raise ValueError(f"actions given for agents not in env.agents (dead or not added): "
                                 f"{stray}")
            # ARs destroyed by env.destroy() since the last step are still listed
            # in env.agents until this step reports them terminated: ignore them.
            keep = np.flatnonzero(~gone)
            names = [names[k] for k in keep]
            slots = slots[keep]
        return names, slots

    # ----------------------------------------------------------- world events
    def destroy(self, agents: Sequence[str | int]) -> None:
        """Destroy ARs now (failure or intruder, Section 5).

        They leave ``agents`` at the next step, reported as terminated.
        """
        if self._rng is None:
            raise RuntimeError("destroy() called before the first episode: call reset() first")
        if isinstance(agents, (str, int, np.integer)) and not isinstance(agents, (bool, np.bool_)):
            agents = [agents]
        elif not ((isinstance(agents, Sequence) and not isinstance(agents, (str, bytes)))
                  or (isinstance(agents, np.ndarray) and agents.ndim == 1)):
            raise TypeError(f"destroy() takes an agent name, a slot index or a sequence of them, "
                            f"got {type(agents).__name__}")
        slots = []
        for a in agents:
            if isinstance(a, str):
                if a not in self.agent_name_mapping:
                    raise ValueError(f"unknown agent {a!r}; agents are 'u_1'..'u_{self.n_slots}'")
                slots.append(self.agent_name_mapping[a])
            # int() would turn True or 1.5 into slot 1 (u_2).
            elif isinstance(a, (int, np.integer)) and not isinstance(a, (bool, np.bool_)):
                if not 0 <= a < self.n_slots:
                    raise ValueError(f"AR index out of range 1..{self.n_slots - 1}: {a}")
                slots.append(int(a))
            else:
                raise TypeError(f"destroy(): agents are names ('u_2') or slot indices (int), "
                                f"got {a!r} ({type(a).__name__})")
        unused = [self.possible_agents[i] for i in slots
                  if not (self.world.alive[i] or self.world.destroyed[i])]
        if unused:
            # Destroying a reserve slot never added would silently use it up.
            raise ValueError(f"cannot destroy {unused}: reserve slots never added with add_agents()")
        self.world.destroy(slots)
        self._refresh()

    def add_agents(self, m: int) -> list[str]:
        """Add ``m`` reserve ARs within rendezvous_eps of the leader (Section 5)."""
        if self._done:
            raise RuntimeError("add_agents() called outside an episode: call reset() first")
        # int() would accept 1.5, True or "1" and add one AR.
        if not isinstance(m, (int, np.integer)) or isinstance(m, (bool, np.bool_)):
            raise TypeError(f"add_agents(m): m must be an int (ARs to add), got {m!r} "
                            f"({type(m).__name__})")
        slots = self.world.add(int(m), self.config.rendezvous_eps, self._rng)
        self._refresh()
        return [self.possible_agents[i] for i in slots]

    def set_shape(self, shape: Any) -> None:
        """Give the leader a new user-specified shape (Section 6.1.2)."""
        self.shape = as_shape(shape, "shape")
        self.frontier.invalidate_shape()
        self.coverage = CoverageTracker(self.shape, self.r_sc, self.config.coverage_samples,
                                        self._rng, self.n_slots)
        self._sensing_stale = True
        self._refresh()
        self._last_coverage = self.coverage.fraction

    # ---------------------------------------------------------- observations
    def _refresh(self) -> None:
        """Bring network, BFS, frontier and coverage up to date with the world state.

        Each piece is recomputed only when what it depends on changed: in the
        paper's Algorithm 1 one AR moves at a time, the neighbour graph rarely
        changes, and the BFS (hops, parents) is then reused as it is.
        """
        w = self.world
        prox = self._prox
        moved = prox.update(w.pos, w.alive)
        alive_key = w.alive.tobytes()
        if alive_key != self._alive_key:
            self._alive_key = alive_key
            self._alive_ver += 1
            idx = w.alive.nonzero()[0]
            idx.setflags(write=False)
            self._alive_idx = idx
            self._alive_prefix = len(idx) == 0 or idx[-1] == len(idx) - 1
            self._alive_names = [self.possible_agents[i] for i in idx]
        net_key = (prox.edges_version, self._alive_ver)
        if net_key != self._network_key:
            self.network: Network = prox.network(w.alive)
            self._network_key = net_key
        sensing = self._sensing_now  # updated in place
        s_idx, changed = _k.sensing_update(w.sensing, w.alive, sensing, moved)
        self._n_sensing = len(s_idx)
        if changed or self._sensing_stale:
            # frontierPts and coverage depend only on the sensing ARs and their
            # positions: skipped while those stay as they are.
            self._sensing_stale = False
            self.frontier.recompute(w.pos, sensing, s_idx, self.shape)
            self.coverage.recompute(w.pos, s_idx)
        graph = self.network
        bfs_changed = False
        if self._bfs_leader_key != prox.edges_version:
            self._bfs_leader_key = prox.edges_version
            # (The kernel directly: bfs_hops' checks cost more than the search.)
            hops, parent, _, diff, reached = _k.bfs_changed(
                graph.indptr, graph.indices, _LEADER_SOURCES, self.hops_leader, self.parent_leader)
            # The leader's BFS reaches exactly its component: alive ARs only
            # (the graph has no edge to a dead AR, and the leader cannot die).
            self._n_reached = int(reached)
            if diff:
                self.hops_leader, self.parent_leader = hops, parent
                bfs_changed = True
        fkey = (prox.edges_version, self.frontier.version, self._alive_ver)
        if fkey != self._bfs_frontier_key:
            self._bfs_frontier_key = fkey
            # (Holders sense, so they are alive.)
            hops, parent, root, diff, _ = _k.bfs_changed(graph.indptr, graph.indices,
                                                         self.frontier.holder_idx,
                                                         self.hops_frontier, self.parent_frontier)
            if diff:
                self.hops_frontier, self.parent_frontier = hops, parent
                bfs_changed = True
            self.nearest_holder = root
        if bfs_changed:
            self._bfs_ver += 1
        ckey = (self._bfs_ver, self._alive_ver)
        if ckey != self._conn_key:
            self._conn_key = ckey
            m = len(self._alive_idx)
            self._connected_fraction = self._n_reached / m if m else 0.0

    def _block(self, name: str, new: np.ndarray, views, bounds: np.ndarray | None = None) -> None:
        """Adopt ``new`` (m, ...) as observation block ``name`` unless no row of it changed.

        A block is one array over the alive ARs; ``views(base)`` gives its
        observation keys (``_BLOCK_KEYS[name]``) as views into it. Rows are
        compared with the block's previous value bit for bit, per key where
        ``bounds`` says where each key lies in a row (columns
        ``bounds[j]:bounds[j + 1]`` for key j, a 2-D block).
        Records in ``self._key_rows[key]`` which rows changed (``None``: all,
        the block is new), so that only their per-agent views are renewed. A
        base is handed out at every step until it is replaced, so it is
        read-only: an in-place edit by a user raises instead of corrupting
        later observations.
        """
        keys = _BLOCK_KEYS[name]
        rows_of = self._key_rows
        cached = self._blocks.get(name)
        if cached is None or cached[0] != self._alive_ver:
            for key in keys:
                rows_of[key] = None
        elif bounds is None:
            m = len(new)
            rows = _k.rows_differ(new.reshape(m, -1).view(np.uint8),
                                  cached[1].reshape(m, -1).view(np.uint8))
            changed = rows.nonzero()[0] if _any(rows, axis=0) else _NO_ROWS
            for key in keys:
                rows_of[key] = changed
            if changed is _NO_ROWS:
                return
        else:
            counts, rows = _k.segments_differ(new.view(np.int32), cached[1].view(np.int32), bounds)
            counts = counts.tolist()
            for key, row, c in zip(keys, rows, counts):
                rows_of[key] = row[:c] if c else _NO_ROWS
            if not any(counts):
                return
        new.setflags(write=False)  # before taking views: they inherit it
        self._blocks[name] = (self._alive_ver, new, views(new))

    def _stacked(self) -> Mapping[str, np.ndarray]:
        """Every observation key stacked over the alive ARs (row order ``_alive_idx``)."""
        w = self.world
        a = self._alive_idx
        m = len(a)
        if m == 0:
            self._blocks.clear()
            self._lead_pos = None
            return {key: np.zeros((0,) + sp.shape, np.float32)
                    for key, sp in self.shared_observation_space.items()}
        prox = self._prox
        # Every block is rebuilt (compiled loops: microseconds) and compared
        # with its previous value; only rows that differ get new per-agent views.
        # The close block: per AR one row of its close keys one after another
        # (see _k.close_block), so that each agent's arrays are contiguous.
        bounds = self._close_bounds
        close = np.empty((m, int(bounds[-1])), np.float32)
        own = np.empty((m, 5), np.float32)
        _k.close_block(a, np.arange(m), prox.close_idx, prox.close_valid, prox.close_nb, w.pos,
                       self.hops_leader, self.hops_frontier, w.sensing, self.parent_leader,
                       self.parent_frontier, LEADER, w.max_speed, bounds, close, own)
        self._block("close", close, lambda b: self.layout.views(b, "close"), bounds)
        self._block("self", own, _as_self)
        fver = (self._alive_ver, self.frontier.version)
        if self._frontier_block_ver != fver:
            self._frontier_block_ver = fver
            f = self.frontier.frontier
            # The alive ARs' rows (a slice while nobody died), as bytes: compared, then kept.
            self._frontier_block(f[:m].tobytes() if self._alive_prefix else f[a].tobytes(), m)
        else:
            self._frontier_new = False
        # broadcast and global_pos: the same array for every agent (zeros for
        # all but the leader); stacked only on request.
        bc = self.broadcast.astype(np.float32)
        if self._bcast is None or self._bcast.tobytes() != bc.tobytes():
            bc.setflags(write=False)
            self._bcast = bc
        bc = self._bcast
        lead = None
        if a[0] == LEADER:
            lead = w.pos[LEADER].astype(np.float32)
            if self._lead_pos is not None and self._lead_pos.tobytes() == lead.tobytes():
                lead = self._lead_pos
            lead.setflags(write=False)
        self._lead_pos = lead
        views = {}
        for name in ("close", "self"):
            views.update(self._blocks[name][2])
        fmask, _, _, made = self._blocks["frontier"][1]
        template = self._frontier_template

        def stack(key: str) -> np.ndarray:
            # Built once per frontier block, however many steps it lasts.
            if key not in made:
                made[key] = fmask.astype(np.float32) if key == "frontier_mask" else \
                    np.where(fmask[..., None], template, np.float32(0.0))
            return made[key]

        def global_pos() -> np.ndarray:
            g = np.zeros((m, 3), np.float32)
            if lead is not None:
                g[0] = lead
            return g

        return _Stacked(views, {"frontier_mask": lambda: stack("frontier_mask"),
                                "frontier_rel": lambda: stack("frontier_rel"),
                                "broadcast": lambda: np.tile(bc, (m, 1)),
                                "global_pos": global_pos})

    def _frontier_block(self, ref: bytes, m: int) -> None:
        """Adopt the frontierPt masks ``ref`` (the bytes of (m, q) bool, the alive ARs' rows)
        as the frontier block.

        Only the rows of frontierPt holders are materialised, as one (h, q, 4)
        array (relative vectors, mask); every other agent's frontier arrays
        are the shared zero arrays. Sets ``self._frontier_new`` unless nothing changed.
        """
        cached = self._blocks.get("frontier")
        if cached is not None and cached[0] == self._alive_ver and cached[2] == ref:
            self._frontier_new = False
            return
        slots = self.frontier.holder_idx
        # Agents' rows of the holders (both lists increasing; slot = row while nobody died).
        holder = slots if self._alive_prefix else np.searchsorted(self._alive_idx, slots)
        block = np.empty((len(holder), self.q, 4), np.float32)
        _k.frontier_block(self.frontier.frontier, slots, self._frontier_template, block)
        block.setflags(write=False)
        fmask = np.frombuffer(ref, dtype=bool).reshape(m, self.q)  # read-only, no copy
        self._blocks["frontier"] = (self._alive_ver, (fmask, holder, block, {}), ref)
        # All rows: renewing the few holders' views is cheaper than finding the changed rows.
        self._frontier_new = True

    def observe(self) -> StackedObservations:
        """Observations of every agent in ``agents`` for the current state.

        ``reset`` and ``step`` return these already; call this after a world event
        between steps (:meth:`destroy`, :meth:`add_agents`, :meth:`set_shape`) so
        a controller acts on the new state rather than the pre-event one.
        """
        if self._done:
            raise RuntimeError("observe() called outside an episode: call reset() first")
        return self._observations()

    def _observations(self, extra: Sequence[str] = ()) -> StackedObservations:
        stacked = self._stacked()
        names = self._alive_names
        m = len(names)
        # Per key, the list of every agent's array (row views of the stacked
        # blocks, all read-only); the per-agent dicts are zipped from these
        # columns afresh at each call, so a user editing a returned dict edits
        # only theirs. A column keeps the view of an older (equal) array where
        # its row did not change: only changed rows need new views.
        cols = self._cols
        full = self._cols_key != self._alive_ver
        if full:
            cols.clear()
            self._cols_key = self._alive_ver
            self._col_age = dict.fromkeys(_COLUMN_KEYS, 0)
        rows_of = self._key_rows
        for key in _COLUMN_KEYS:
            rows = rows_of.get(key, None)
            if rows is _NO_ROWS and not full:
                continue
            age = self._col_age[key] + 1
            # Refresh every row now and then, so that columns do not keep many
            # superseded arrays alive through old row views.
            whole = full or rows is None or 4 * len(rows) > m or age > _MAX_COLUMN_AGE
            if whole:
                cols[key] = list(stacked[key])
            else:
                arr, col = stacked[key], cols[key]
                for r in rows.tolist():
                    col[r] = arr[r]
            self._col_age[key] = 0 if whole else age
        rows_of.clear()
        if full or self._frontier_new:
            self._frontier_columns(m)
        cols["broadcast"] = [self._bcast] * m
        col = cols["global_pos"] = [_ZERO3] * m
        if m and self._lead_pos is not None:
            col[0] = self._lead_pos
        per_agent = _agent_dicts(*[cols[key] for key in OBS_KEYS])
        # (_alive_idx is read-only and replaced, never edited: it can be shared.)
        obs = StackedObservations(zip(names, per_agent), stacked, list(names), self._alive_idx)
        # Agents that left this step (destroyed) still get a last observation.
        for name in extra:
            if name not in obs:
                obs[name] = {key: np.zeros(sp.shape, np.float32)
                             for key, sp in self.shared_observation_space.items()}
        return obs

    def _frontier_columns(self, m: int) -> None:
        """Per-agent ``frontier_rel`` / ``frontier_mask``: holders' arrays are views
        into the holder block, the rest the shared zero arrays."""
        cols = self._cols
        rel = cols["frontier_rel"] = [self._zero_rel] * m
        mask = cols["frontier_mask"] = [self._zero_mask] * m
        if m == 0:
            return
        _, holder, block, _ = self._blocks["frontier"][1]
        for h, r in enumerate(holder.tolist()):
            rel[r] = block[h, :, 0:3]
            mask[r] = block[h, :, 3]

    def _team_info(self, r_cov: float, r_disc: float, r_time: float, n_coll: int) -> dict:
        return {
            "t": self.t,
            "step": self.step_count,
            "coverage": self.coverage.fraction,
            "coverage_stderr": self.coverage.stderr,
            "n_frontier": self.frontier.n_frontier,
            "n_frontier_holders": len(self.frontier.holder_idx),
            "n_shape_pts": self.frontier.n_shape_pts,
            "connected": self._connected_fraction == 1.0,
            "connected_fraction": self._connected_fraction,
            "n_components": 1 if self._connected_fraction == 1.0 else self.network.n_components,
            "n_alive": len(self._alive_idx),
            "n_sensing": self._n_sensing,
            "collisions": n_coll,
            "reward_coverage": r_cov,
            "reward_disconnect": r_disc,
            "reward_time": r_time,
        }

    # ---------------------------------------------------------------- render
    def render(self):
        """Draw the shape, the ARs, their links and paths (matplotlib, offscreen)."""
        if self.render_mode is None:
            import warnings

            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "or 'human' to the env", stacklevel=2)
            return None
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config.render_size, human=self.render_mode == "human")
        frame = self._renderer.draw(self)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------ utilities
    def state(self) -> np.ndarray:
        """The centralised state, for critics only (see "State" in the class docstring).

        Returns
        -------
        state : (n_slots * 7,) float32
            One row of :data:`swarm_env.state.STATE_COLUMNS` per AR slot; inside
            ``state_space``.
        """
        w = self.world
        if not w.alive[LEADER]:
            # The leader cannot be destroyed: it is absent only before the first reset.
            raise RuntimeError("state() called before reset()")
        return state_vector(w.pos, w.alive, w.sensing, self.hops_leader, self.hops_frontier,
                            self.r_sc)

    # ------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        """The whole episode state, so that a copy continues the episode identically.

        EzPickle's default would rebuild a fresh, never-reset env from the
        constructor keywords: search and subprocess vector envs fork envs
        mid-episode. Everything but the renderer (a matplotlib figure, rebuilt
        on the next :meth:`render`) is kept: the world, the Generator, the
        trackers, the BFS arrays and the observation caches.
        """
        state = self.__dict__.copy()
        state["_renderer"] = None
        # Pickle and deepcopy copy arrays writable; the list holds the very
        # arrays of the state (both memoise by identity), frozen again on load.
        state["_pickled_read_only"] = _read_only_arrays(self.__dict__)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        for arr in state.pop("_pickled_read_only", ()):
            arr.setflags(write=False)
        # _observations tells "no row changed" by the identity of _NO_ROWS.
        rows_of = state.get("_key_rows", {})
        for key, rows in rows_of.items():
            if isinstance(rows, np.ndarray) and rows.size == 0:
                rows_of[key] = _NO_ROWS
        self.__dict__.update(state)


def _read_only_arrays(root: Any) -> list[np.ndarray]:
    """Every read-only ndarray reachable from ``root`` through containers and
    this package's objects pickled by their ``__dict__``."""
    found: list[np.ndarray] = []
    seen: set[int] = set()
    todo = [root]
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            if not obj.flags.writeable and obj.dtype != object:
                found.append(obj)
        elif isinstance(obj, dict):
            todo.extend(obj.values())
        elif isinstance(obj, (list, tuple)):
            todo.extend(obj)
        elif type(obj).__module__.startswith(__package__ + ".") and hasattr(obj, "__dict__") \
                and type(obj).__reduce_ex__ is object.__reduce_ex__ \
                and getattr(type(obj), "__getstate__", object.__getstate__) is object.__getstate__:
            # (Objects with their own pickling, e.g. MeshShape, copy what they choose.)
            todo.extend(vars(obj).values())
    return found
