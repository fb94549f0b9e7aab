"""The PettingZoo ParallelEnv: one swarm as per-agent dicts, over the engine's batch of one.

:class:`SwarmEnv`'s docstring is its manual (observation, action, reward,
episode end), as Gymnasium's envs have theirs; the code is the action parsing
and validation and the per-agent dicts.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from pettingzoo import ParallelEnv

from . import _kernels as _k
from . import spaces as _spaces
from .actions import ActionDict
from .config import SwarmConfig
from .engine.batch import SwarmBatch, check_options
from .engine.core import ACTION_DIM, FLOCK, SENSOR_OFF, SENSOR_ON, SwarmCore
from .engine.view import SwarmView
from .engine.world import LEADER
from .geometry import Shape
from .rendering import render_modes
from .schema import ObsArrays

__all__ = ["SwarmEnv", "StackedObservations", "ACTION_DIM", "SENSOR_ON", "SENSOR_OFF", "FLOCK"]

_LEADER_NAME = "u_1"

# global_pos of every AR but the leader: one shared read-only array.
_ZERO3 = np.zeros(3, np.float32)
_ZERO3.setflags(write=False)
# Identity first: cheaper than reading .kind, and true for almost every action.
_F32 = np.dtype(np.float32)
_REAL = (int, float, np.integer, np.floating)


_dtype_of = operator.attrgetter("dtype")
_NDARRAY = {np.ndarray}
_F32_SET = {_F32}


def _all_float_arrays(values: list) -> bool:
    """Whether every action is a float ndarray (the usual case, checked at C speed)."""
    if set(map(type, values)) != _NDARRAY:  # a list, tuple, scalar or foreign array among them
        return False
    dtypes = set(map(_dtype_of, values))
    return dtypes == _F32_SET or all(d.kind == "f" for d in dtypes)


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


class _Stacked(ObsArrays):
    """Each observation key stacked over agents, read-only; some keys built on first access.

    ``frontier_rel`` and ``frontier_mask`` are all zero except in the rows of
    frontierPt holders (a few percent of the points), ``broadcast`` and
    ``global_pos`` are one array shared by every agent (zeros but for the
    leader): the env hands agents these shared arrays and builds the stacked
    form only when a controller asks for it.
    """


class _RowViews:
    """The agents' row views of an observation block, kept for the rows that did not change.

    An observation is a set of read-only row views of blocks written afresh at
    every step. Taking a view per key and AR costs more than the rest of a
    step where one AR moves (the paper's Algorithm 1), so a key's row whose
    bytes are the same as in the last step keeps the view it had, which shows
    those very bytes (:func:`~swarm_env.kernels.reuse.rows_to_refresh`
    compares the raw bits). A view keeps its whole block alive, so no view is
    kept for more steps than fit :attr:`BUDGET` bytes of blocks (at least
    :attr:`MIN_AGE`, at most :attr:`MAX_AGE` steps): a bounded number of old
    blocks stay referenced.

    Parameters
    ----------
    bounds : (n_keys + 1,) int64
        Where each key of the block lies in a row (``ObsLayout.offsets``).
    """

    BUDGET = 16 * 2**20
    MIN_AGE, MAX_AGE = 8, 256

    def __init__(self, bounds: np.ndarray) -> None:
        # (A writable copy for every block: one signature, one compilation of the kernel.)
        self.bounds = np.array(bounds, np.int64)
        self._names: list[str] | None = None
        self._block: np.ndarray | None = None
        self._cols: dict[str, list] = {}
        self._step = 0

    def columns(self, names: list[str], block: np.ndarray, views: dict[str, np.ndarray]
                ) -> dict[str, list]:
        """For each key of ``views`` ((m, ...) views of the (m, w) float32 ``block``, in the
        order of :attr:`bounds`), the list of the m agents' (``names``) arrays: views of this
        ``block``, or of an earlier step's where the key's row did not change."""
        self._step += 1
        m = len(names)
        prev = self._block
        if prev is None or prev.shape != block.shape or not (names is self._names
                                                              or names == self._names):
            cols = {key: list(arr) for key, arr in views.items()}
            self._born = np.full((len(cols), m), self._step, np.int64)
            self._counts = np.empty(len(cols), np.int64)
            self._out = np.empty((len(cols), m), np.int64)
        else:
            age = min(max(self.BUDGET // max(block.nbytes, 1), self.MIN_AGE), self.MAX_AGE)
            _k.rows_to_refresh(prev.view(np.uint32), block.view(np.uint32), self.bounds,
                               self._born, self._step, age, self._counts, self._out)
            cols = self._cols
            for k, ((key, arr), c) in enumerate(zip(views.items(), self._counts.tolist())):
                if 4 * c > m:
                    # (Many rows: taking every view at C speed beats replacing them one by one.)
                    cols[key] = list(arr)
                    self._born[k] = self._step
                elif c:
                    col = cols[key]
                    for r in self._out[k, :c].tolist():
                        col[r] = arr[r]
        self._names, self._block, self._cols = names, block, cols
        return cols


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
    ``ValueError``. Every alive agent of ``agents`` needs an action: a missing
    one raises ``ValueError`` naming it before anything moves, unless the env
    is built with ``missing_actions="zero"``, where it keeps still and keeps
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

    Observation arrays are read-only row views of arrays the env writes afresh
    at every step (through the array core, :class:`~swarm_env.engine.core.SwarmCore`,
    the one :func:`~swarm_env.vector_env` steps in batches), so an
    observation once returned never changes; copy an array to modify it. Every
    AR without frontierPts gets the same zero arrays for ``frontier_rel`` and
    ``frontier_mask``, and every AR the same ``broadcast`` array. Ties between
    equally distant closeARs are ordered by id.

    With the realism keys (the Realism page of the docs, ``docs/realism.md``) the
    relative positions (``close_rel``, ``parents_rel``, ``frontier_rel``)
    carry a fresh range/bearing error each step (``sense_noise``,
    ``sense_noise_bearing``); hop counts and parents (``self``,
    ``close_hops``, the parent flags, ``parents_*``) come from a simulated
    distributed BFS (``message_loss``, ``message_delay``); and an AR that
    missed the leader's broadcast (``broadcast_loss``) gets a zero
    ``broadcast`` row. ``state()``, ``infos`` and the metrics keep the truth.

    ## State
    ``state()`` is the hidden simulator state for centralised critics (no AR
    observes it): a 1-D float32 vector of ``n_slots * 7`` entries, one row of
    7 per AR slot (``n_slots = n_agents + n_reserve``, alive or not, so the
    length never changes during an episode); ``state().reshape(n_slots, 7)``
    gives row ``i`` for agent ``u_{i+1}``. ``state_space`` is the matching
    ``Box``, one object built with the env. The columns
    (:data:`swarm_env.engine.state.STATE_COLUMNS`):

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
    reward_time * dt``. Each term is reported in ``infos``. With
    ``agent_reward="difference"`` each AR's coverage term is instead its
    difference reward (Wolpert and Tumer): ``reward_coverage`` times the change
    of the shape fraction only it covers, ``G(z) - G(z without i)``, computed
    from the simulator's coverage sample; ``infos["agent_rewards"]`` holds the
    (n_slots,) values.

    ## Fixed agent set
    With ``fixed_agents=True`` every slot (``n_agents + n_reserve``) is in
    ``agents`` from ``reset`` to the end of the episode, as TorchRL, BenchMARL
    and SuperSuit's vector wrappers require: a slot without an alive AR
    (destroyed, or a reserve not added yet) gets a zero observation, reward 0
    and ``infos[agent]["active"] = 0`` (1 for the alive ones), and its actions
    are ignored; nobody terminates before the episode does.

    ## Episode end
    Terminated when no frontierPt remains while some shapePt exists (the shape is
    covered, Theorem 1) and ``terminate_on_cover`` is set, once the timeline holds
    no event any more: a multi-phase scenario goes on to its next shape or
    failure instead, and a formed swarm waits for a timed event still to come
    (``failures=[(900.0, 3)]``) rather than dropping it; a destroyed AR is terminated
    individually. Truncated at ``max_steps``. Stepping after the end raises
    ``RuntimeError``. No frontierPt left is Theorem 1's end, not a proof of
    coverage (a shape in pieces, a coarse senseSphere): an evaluation record's
    ``outcome`` (:data:`swarm_env.evaluate.OUTCOMES`, documented in
    :mod:`swarm_env.evaluate.outcomes`) is ``"formed"`` only when the coverage
    target was met, and its end rule and reach bound end episodes without
    progress (``"stalled"``) or out of reach (``"unreachable"``).

    ## Scenario and world events
    ``scenario`` (a registered name, ``"module:Class"`` or a
    :class:`~swarm_env.scenario.Scenario`) sets the config defaults, the reward
    and the completion test, and its timeline of world events (ARs destroyed or
    added, the shape changed), applied by the env at a time or once the
    formation is complete. Between steps, :meth:`destroy`, :meth:`add_agents`
    and :meth:`set_shape` apply events by hand.

    ## Info
    ``infos[agent]`` is the same team dict for every agent: ``t`` (s), ``step``,
    ``coverage`` and ``coverage_stderr``, ``n_frontier``, ``n_frontier_holders``,
    ``connected``, ``connected_fraction``, ``n_components``, ``n_alive``,
    ``n_sensing``, ``collisions``, the reward terms and ``reward`` (the team reward,
    float64), and ``n_events``: the number of timeline events applied in the
    step. Every value is a number, so any RL library can batch the infos; the
    events' records (dicts with ``kind``, ``when``, ``t`` and what happened,
    ``phase`` for those applied once formed) are :attr:`events`, or
    ``venv.view(k).events`` in the vector env.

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
        # The engine: a batch of one swarm (world, network, BFS, frontierPts, coverage; no
        # RL API), stepped by the same path as the vector env's swarms.
        self._batch = SwarmBatch.build(cfg, 1, num_threads=1)
        self.core: SwarmCore = self._batch.cores[0]
        core = self.core
        # The swarm's state, read-only and typed: what metrics, rendering and replays read.
        self.view: SwarmView = core.view
        self.n_slots, self.r_sc, self.dt = core.n_slots, core.r_sc, core.dt
        self.render_mode = cfg.render_mode
        # Only the modes that work on this machine ("human" needs a display).
        self.metadata = dict(type(self).metadata, render_modes=render_modes())
        self.possible_agents = list(self.view.possible_agents)
        self.agent_name_mapping = dict(self.view.agent_name_mapping)
        # The frontier arrays of every AR without frontierPts: shared, read-only.
        self._zero_rel = np.zeros((core.q, 3), np.float32)
        self._zero_mask = np.zeros(core.q, np.float32)
        self._zero_rel.setflags(write=False)
        self._zero_mask.setflags(write=False)
        # The broadcast row of an AR that missed it (broadcast_loss).
        self._zero_bcast = np.zeros(4, np.float32)
        self._zero_bcast.setflags(write=False)
        self._row_views()
        self._build_spaces()
        # Built once: PettingZoo's tests and TorchRL read it as an attribute.
        self.state_space = _spaces.state_space(self.n_slots)
        self.agents: list[str] = []
        self._renderer = None

    def _row_views(self) -> None:
        self._close_views = _RowViews(self.core.close_offsets)
        self._own_views = _RowViews(np.array([0, self.core.layout.sizes["self"]]))

    @property
    def shape(self) -> Shape:
        """The current user-specified shape (the leader's knowledge, A4)."""
        return self.core.shape

    @property
    def events(self) -> list[dict]:
        """The records of the timeline events applied in the last step (``infos`` has ``n_events``)."""
        return self.view.events

    @property
    def shape_version(self) -> int:
        """Changes with every shape change (each reset, :meth:`set_shape`, a scenario's event)."""
        return self.core.shape_version

    @property
    def _alive_names(self) -> list[str]:
        """Names of the alive ARs in slot order (the view's list, rebuilt when the alive set changes)."""
        return self.view.alive_names()

    # ------------------------------------------------------------------ spaces
    def _build_spaces(self) -> None:
        obs_space = _spaces.observation_space(self.core.layout)
        act_space = _spaces.action_space()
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
        """Start an episode. ``seed`` (None or an int >= 0) creates the episode's one Generator;
        ``options`` (None or a dict, as PettingZoo's API passes it) holds no key this env reads."""
        check_options(options)
        info = self._batch.reset(0, seed)
        if self.config.fixed_agents:
            self.agents = list(self.possible_agents)
            return self._observations(extra=self.possible_agents), self._fixed_infos(info)
        self.agents = list(self._alive_names)
        obs = self._observations()
        return obs, dict.fromkeys(self.agents, info)

    def _fixed_infos(self, info: dict) -> dict[str, dict]:
        """``fixed_agents``: every agent's team info with its ``active`` flag (1 alive, 0 not)."""
        alive = self.core.world.alive
        return {a: {**info, "active": int(alive[i])} for i, a in enumerate(self.possible_agents)}

    def _step_fixed(self, actions: Mapping[str, Any]):
        """:meth:`step` with ``fixed_agents``: every slot an agent, inactive ones ignored."""
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        unknown = [a for a in actions if a not in self.agent_name_mapping]
        if unknown:
            raise ValueError(f"unknown agent {unknown[0]!r} in actions; agents are "
                             f"'u_1'..'u_{self.n_slots}'")
        before = self.core.world.alive.copy()
        alive_names = self._alive_names
        vel, sensor_cmd, message = self._parse_actions(
            {a: actions[a] for a in alive_names if a in actions})
        reward, terminated, truncated, info, _ = self._batch.step_swarm(0, vel, sensor_cmd, message)
        per_ar = info.get("agent_rewards")
        # An agent active when the step began is rewarded for it; the others get 0.
        rewards = {a: (0.0 if not before[i] else reward if per_ar is None else float(per_ar[i]))
                   for i, a in enumerate(self.possible_agents)}
        terminations = dict.fromkeys(self.possible_agents, terminated)
        truncations = dict.fromkeys(self.possible_agents, truncated)
        obs = self._observations(extra=self.possible_agents)
        infos = self._fixed_infos(info)
        self.agents = [] if terminated or truncated else list(self.possible_agents)
        return obs, rewards, terminations, truncations, infos

    # -------------------------------------------------------------------- step
    def step(self, actions: Mapping[str, Any]):
        """Advance one sample time dt. See the class docstring for the spaces."""
        if self.core.done:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        if self.config.fixed_agents:
            return self._step_fixed(actions)
        vel, sensor_cmd, message = self._parse_actions(actions)
        prev_agents = self.agents
        reward, terminated_all, truncated_all, info, _ = self._batch.step_swarm(0, vel, sensor_cmd, message)
        alive_now = self._alive_names
        # The same values for every agent: dict.fromkeys builds these at C speed.
        per_ar = info.get("agent_rewards")
        if per_ar is None:
            rewards = dict.fromkeys(prev_agents, reward)
        else:
            slot = self.agent_name_mapping
            rewards = {a: float(per_ar[slot[a]]) for a in prev_agents}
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
            self._check_missing(actions)
            return np.zeros((n, 3)), np.zeros(n), 0.0
        names = list(actions)
        stacked = actions.stacked() if type(actions) is ActionDict else None
        if names == self._alive_names:
            # The usual case: one action per alive agent, in env.agents order.
            slots = self.core.alive_idx
            if stacked is not None and stacked.shape[1:] == (ACTION_DIM,):
                # A controller's ActionDict: its values are the rows of this array.
                return self._commands(stacked, names, slots)
            values = list(actions.values())
        else:
            names, slots = self._action_slots(actions, names)
            if not names:
                self._check_missing(actions)
                return np.zeros((n, 3)), np.zeros(n), 0.0
            values = [actions[a] for a in names]
        try:
            # float32 (the action space's dtype) is read as it is: the kernel
            # widens it exactly, and skipping the float64 copy saves time.
            arr = np.array(values)
            # numpy stacks a bool array with float32 ones as float32: the dtypes
            # are checked too (one set over the actions; lists have no dtype).
            if arr.dtype != np.float32 or not _all_float_arrays(values):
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
        commands = self._commands(arr, names, slots)
        if len(names) < len(self.agents):
            # (After the given actions are checked: a bad one is named first.)
            self._check_missing(actions)
        return commands

    def _commands(self, arr: np.ndarray, names: list[str], slots: np.ndarray):
        """Velocity, sensor and message commands from ``arr`` (m, 5) float of agents ``names`` in AR
        ``slots``; ValueError naming the first agent whose action is NaN or inf."""
        n = self.n_slots
        vel = np.empty((n, 3))
        sensor = np.empty(n)
        bad = _k.parse_actions(arr, slots, self.core.world.max_speed, SENSOR_ON, SENSOR_OFF, vel, sensor)
        if bad >= 0:
            bad = [names[k] for k in np.flatnonzero(~np.all(np.isfinite(arr), axis=1))]
            raise ValueError(f"action for {bad[0]!r} contains NaN or inf (agents: {bad})")
        if slots[0] == LEADER:
            message = float(min(max(arr[0, 4], -1.0), 1.0))
        else:
            lead = np.flatnonzero(slots == LEADER)
            message = float(min(max(arr[lead[0], 4], -1.0), 1.0)) if len(lead) else 0.0
        return vel, sensor, message

    def _check_missing(self, actions: Mapping[str, Any]) -> None:
        """ValueError naming the alive agents without an action, unless ``missing_actions="zero"``."""
        if self.config.missing_actions == "zero":
            return
        # (Agents of env.agents that are alive: one destroyed since the last step needs none, and
        # a reserve added since then joins env.agents only after the next step.)
        alive = set(self._alive_names)
        missing = [a for a in self.agents if a in alive and a not in actions]
        if missing:
            shown = ", ".join(repr(a) for a in missing[:5]) + (", ..." if len(missing) > 5 else "")
            raise ValueError(f"actions missing for {len(missing)} alive agent(s): {shown}; give every "
                             "agent in env.agents an action (or build the env with "
                             "missing_actions='zero' to hold those ARs still)")

    def _action_slots(self, actions: Mapping[str, Any], names: list[str]
                      ) -> tuple[list[str], np.ndarray]:
        """Slots of the agents named in ``actions``; unknown or dead agents raise or drop."""
        n = self.n_slots
        try:
            slots = np.fromiter((self.agent_name_mapping[a] for a in names), np.intp, len(names))
        except KeyError as exc:
            raise ValueError(f"unknown agent {exc.args[0]!r} in actions; agents are "
                             f"'u_1'..'u_{n}'") from None
        if not np.all(self.core.world.alive[slots]):
            gone = ~self.core.world.alive[slots]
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
        """Destroy ARs now (failure or intruder, Section 5): names (``"u_2"``) or slot indices.

        They leave ``agents`` at the next step, reported as terminated. Checked
        before anything changes (:func:`swarm_env.engine.events.destroy_slots`).
        """
        self._batch.destroy(0, agents)

    def add_agents(self, m: int) -> list[str]:
        """Add ``m`` reserve ARs within rendezvous_eps of the leader (Section 5); their names."""
        return [self.possible_agents[i] for i in self._batch.add(0, m)]

    def set_shape(self, shape: Any) -> None:
        """Give the leader a new user-specified shape (Section 6.1.2).

        Raises ``ValueError`` (naming ``shape``) for a shape whose coverage
        sample would exceed ``memory_cap_gib``, before anything is allocated.
        """
        self._batch.set_shape(0, shape)

    # ---------------------------------------------------------- observations
    def observe(self) -> StackedObservations:
        """Observations of every agent in ``agents`` for the current state.

        ``reset`` and ``step`` return these already; call this after a world event
        between steps (:meth:`destroy`, :meth:`add_agents`, :meth:`set_shape`) so
        a controller acts on the new state rather than the pre-event one.
        """
        if self.core.done:
            raise RuntimeError("observe() called outside an episode: call reset() first")
        return self._observations(extra=self.possible_agents if self.config.fixed_agents else ())

    def _observations(self, extra: Sequence[str] = ()) -> StackedObservations:
        """The per-agent dicts of the alive ARs, and their stacked arrays.

        The core writes the close and self blocks of the m alive ARs into two
        fresh (m, ...) arrays (read-only: handed out, never edited); every
        agent's arrays are row views of them. ``frontier_rel`` / ``frontier_mask``
        of an AR without frontierPts are one shared zero array, the holders'
        are views of one small block; ``broadcast`` is one array for everyone,
        ``global_pos`` zeros but for the leader.
        """
        core = self.core
        a = core.alive_idx
        names = self._alive_names
        m = len(a)
        layout = core.layout
        close = np.empty((m, int(core.close_offsets[-1])), np.float32)
        own = np.empty((m, layout.sizes["self"]), np.float32)
        core.write_close(a, np.arange(m), close, own)
        close.setflags(write=False)  # before taking views: they inherit it
        own.setflags(write=False)
        views = layout.views(close, "close")
        bc = core.broadcast.astype(np.float32)
        bc.setflags(write=False)
        lead = None
        if m and a[0] == LEADER:
            lead = core.world.pos[LEADER].astype(np.float32)
            lead.setflags(write=False)
        # Rows of the frontierPt holders only (a few percent of the ARs).
        f = core.frontier
        holders = f.holder_idx
        hrows = holders if m == 0 or a[-1] == m - 1 else np.searchsorted(a, holders)
        block = np.empty((len(holders), core.q, 4), np.float32)
        _k.frontier_block(f.frontier, holders, core.frontier_template, block)
        core.perturb_frontier(block[:, :, 0:3], holders)
        block.setflags(write=False)
        rel = [self._zero_rel] * m
        mask = [self._zero_mask] * m
        for h, r in enumerate(hrows.tolist()):
            rel[r] = block[h, :, 0:3]
            mask[r] = block[h, :, 3]
        gpos = [_ZERO3] * m
        if lead is not None:
            gpos[0] = lead
        cols = {**self._close_views.columns(names, close, views),
                **self._own_views.columns(names, own, {"self": own})}
        views["self"] = own
        bcs = [bc] * m
        missed = core.broadcast_missed[a] if m else np.zeros(0, bool)
        for r in np.flatnonzero(missed).tolist():
            bcs[r] = self._zero_bcast
        per_agent = _agent_dicts(cols["close_rel"], cols["close_mask"], cols["close_id"],
                                 cols["close_hops"], cols["close_flags"], cols["parents_rel"],
                                 cols["parents_id"], rel, mask, cols["self"], bcs, gpos)
        template = core.frontier_template
        fmask_rows = f.frontier[a] if m else np.zeros((0, core.q), bool)

        def frontier_mask() -> np.ndarray:
            return fmask_rows.astype(np.float32)

        def frontier_rel() -> np.ndarray:
            exact = np.where(fmask_rows[..., None], template, np.float32(0.0))
            if len(holders):
                exact[hrows] = block[:, :, 0:3]  # the holders' readings, errors included
            return exact

        def broadcast() -> np.ndarray:
            rows = np.tile(bc, (m, 1))
            rows[missed] = 0.0
            return rows

        def global_pos() -> np.ndarray:
            g = np.zeros((m, 3), np.float32)
            if lead is not None:
                g[0] = lead
            return g

        stacked = _Stacked(views, {"frontier_mask": frontier_mask, "frontier_rel": frontier_rel,
                                   "broadcast": broadcast,
                                   "global_pos": global_pos})
        # (alive_idx is read-only and replaced, never edited: it can be shared.)
        obs = StackedObservations(zip(names, per_agent), stacked, list(names), a)
        # Agents that left this step (destroyed) still get a last observation.
        for name in extra:
            if name not in obs:
                obs[name] = {key: np.zeros(sp.shape, np.float32)
                             for key, sp in self.shared_observation_space.items()}
        return obs

    # ---------------------------------------------------------------- render
    def render(self):
        """Draw the shape, the ARs (by state), their links and paths with matplotlib.

        ``rgb_array``: returns the frame, (H, W, 3) uint8 (``render_size``), drawn
        offscreen; ``human``: updates an interactive window and returns None
        (:class:`~swarm_env.rendering.NoDisplayError` when there is no display).
        One figure is kept per env and its artists are updated in place.
        """
        if self.render_mode is None:
            import warnings

            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "or 'human' to the env", stacklevel=2)
            return None
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config.render_size, human=self.render_mode == "human")
        frame = self._renderer.draw(self.view)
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
            One row of :data:`swarm_env.engine.state.STATE_COLUMNS` per AR slot; inside
            ``state_space``.
        """
        return self.core.state()

    # ------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        """The whole episode state, so that a copy continues the episode identically.

        EzPickle's default would rebuild a fresh, never-reset env from the
        constructor keywords: search and subprocess vector envs fork envs
        mid-episode. Everything but the renderer (a matplotlib figure, rebuilt
        on the next :meth:`render`) is kept: the core (world, Generator,
        trackers, BFS arrays) and the adapter's bookkeeping.
        """
        state = self.__dict__.copy()
        state["_renderer"] = None
        # (The row views of old steps' blocks: nothing the episode needs.)
        state["_close_views"] = _RowViews(self.core.close_offsets)
        state["_own_views"] = _RowViews(np.array([0, self.core.layout.sizes["self"]]))
        # Pickle and deepcopy copy arrays writable; the list holds the very
        # arrays of the state (both memoise by identity), frozen again on load.
        state["_pickled_read_only"] = _read_only_arrays(self.__dict__)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        for arr in state.pop("_pickled_read_only", ()):
            arr.setflags(write=False)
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
