"""The paper's controller: a coordinator that runs one phase unit per step."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from swarm_env.actions import ActionDict
from swarm_env.geometry import sense_sphere_directions
from swarm_env.schema import SELF

from ..base import Policy, stack_observations
from ..phases import Phase, PhaseUnit
from .algorithm1 import Algorithm1
from .algorithm3 import Algorithm3, ShapeChange
from .approach import Approach
from .flocking import Flocking, check_velocity
from .rejoin import Rejoin
from .rendezvous import Rendezvous
from .state import LEADER, LeaderShape, Memory, Role, Settings, Step

__all__ = ["PaperPolicy", "POINT_CHOICES", "HOLDER_CHOICES", "TREE_PARENTS"]

POINT_CHOICES = ("most_cover", "first", "nearest_leader", "farthest_leader", "random")
HOLDER_CHOICES = ("bfs", "nearest", "oldest")
TREE_PARENTS = ("nearest", "bfs")


def _check_choice(name: str, value: Any, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is invalid: allowed {list(allowed)}")


def _check_positive(name: str, value: Any, allow_none: bool = True) -> None:
    if value is None and allow_none:
        return
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not (ok and np.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} is invalid: allowed a finite number "
                         f"> 0{' or None' if allow_none else ''}")


class PaperPolicy(Policy):
    """Kim (2022)'s formation controller: rendezvous, Algorithms 1-3, shape change, flocking.

    Parameters
    ----------
    point_choice : str
        Which frontierPt of ``u_f`` becomes ``f_{u_i}`` (the paper leaves it open):
        ``"most_cover"`` (default: the one whose placement covers most of
        ``u_f``'s frontierPts), ``"first"`` (first in the paper's senseSphere
        order), ``"nearest_leader"`` / ``"farthest_leader"`` (by distance to the
        leader), ``"random"`` (seeded by ``reset``). Measured (as above):
        ``"first"`` 40.8 / 14.2 / 20.6 / 27.8, ``"nearest_leader"`` 42.0 / 11.6 /
        19.2 / 28.4, ``"farthest_leader"`` 42.4 / 15.8 / 15.8 / 26.0 against
        ``"most_cover"``'s 40.4 / 14.6 / 9.2 / 20.2: on the thin boxes, filling
        the point that removes most frontierPts halves the ARs.
    holder_choice : str
        How ``u_f`` is found among the holders at the smallest hop distance (the
        paper leaves ties open). ``"bfs"`` (default): the holder the frontier BFS
        leads to (``parents_id[1]`` chain from ``u_i``; ties as the BFS breaks
        them). ``"nearest"`` / ``"oldest"``: among the holders with the fewest
        hops to the leader (``u_i`` starts within eps of it, so that is its hop
        distance; each holder's count is a BFS message), the one nearest to the
        leader / the earliest deployed; the path is then the tree T from the
        leader down to ``u_f`` (``parents_id[0]`` chain). Measured on the four
        paper scenarios (seeds 0-4, mean ARs moved, sphere / sphere-rsc70 / box /
        two-boxes): ``"bfs"`` 40.4 / 14.6 / 9.2 / 20.2, ``"nearest"`` 40.4 /
        15.0 / 10.2 / 19.8, ``"oldest"`` 41.8 / 15.0 / 10.0 / 21.0; none broke the
        connection.
    tree_parent : str
        Parent rule for the rendezvous tree T: ``"nearest"`` (default) or ``"bfs"``.
    lookahead : bool
        Head for the furthest path AR already within ``r_sc - safe_margin``
        (default True); False visits every path AR (the paper's wording).
    margin : float or None
        Placement margin inside ``r_sc``, metres. None: ``max(8 sigma, 2 arrive_tol, 0.02 r_sc)``
        (sigma = the env's process noise).
    arrive_tol : float or None
        Arrival tolerance at the assigned position, metres. None: ``max(2.5 sigma, 0.01 r_sc)``.
    safe_margin : float or None
        Look-ahead slack inside ``r_sc``, metres. None: ``S_i dt + 3 sigma`` (at least 0.02 r_sc).
    waypoint_tol : float or None
        Meeting distance at a path AR when ``lookahead=False``. None: ``max(2 sigma, 0.02 r_sc)``.
    rendezvous_tol : float or None
        An AR stops when within this distance of the leader. None: ``0.95 rendezvous_eps``,
        so that the last AR to arrive makes Eq. (7) hold and nothing moves after it.
    leader_speed : float
        Leader's approach speed towards the shape as a fraction of S_1, in (0, 1].
    flock_velocity : (3,) float or None
        If given, flock with this velocity (m/s) as soon as the shape is formed.
    flock_gain : float
        Fraction of the measured drift corrected per step while flocking, in (0, 1].
        While flocking, the swarm pauses (only stretched ARs move back) whenever a
        formation edge reaches ``r_sc - (S_i dt + 2 sigma)``, so under heavy noise
        the mean speed is below the commanded one.

    Attributes
    ----------
    phase : Phase
        :attr:`Phase.RENDEZVOUS`, ``APPROACH``, ``FORM`` or ``DONE``.
    n_moved : int
        ARs placed by Algorithms 1/3 since the last reset or shape change.
    rendezvous_steps : int
        Steps spent in the last rendezvous (including the leader approach).
    events : list of (int, str)
        What happened at which step (phase changes, failures, ...).
    """

    name = "paper"

    def __init__(self, *, point_choice: str = "most_cover", holder_choice: str = "bfs",
                 tree_parent: str = "nearest", lookahead: bool = True,
                 margin: float | None = None, arrive_tol: float | None = None,
                 safe_margin: float | None = None, waypoint_tol: float | None = None,
                 rendezvous_tol: float | None = None, leader_speed: float = 0.5,
                 flock_velocity: Sequence[float] | None = None, flock_gain: float = 0.5):
        _check_choice("point_choice", point_choice, POINT_CHOICES)
        _check_choice("holder_choice", holder_choice, HOLDER_CHOICES)
        _check_choice("tree_parent", tree_parent, TREE_PARENTS)
        if not isinstance(lookahead, (bool, np.bool_)):
            raise ValueError(f"lookahead={lookahead!r} is invalid: allowed True or False")
        for name, value in (("margin", margin), ("arrive_tol", arrive_tol),
                            ("safe_margin", safe_margin), ("waypoint_tol", waypoint_tol),
                            ("rendezvous_tol", rendezvous_tol)):
            _check_positive(name, value)
        for name, value in (("leader_speed", leader_speed), ("flock_gain", flock_gain)):
            _check_positive(name, value, allow_none=False)
            if value > 1:
                raise ValueError(f"{name}={value!r} is invalid: allowed a number in (0, 1]")
        self.point_choice = point_choice
        self.holder_choice = holder_choice
        self.tree_parent = tree_parent
        self.lookahead = bool(lookahead)
        self._params = dict(margin=margin, arrive_tol=arrive_tol, safe_margin=safe_margin,
                            waypoint_tol=waypoint_tol, rendezvous_tol=rendezvous_tol)
        self.leader_speed = float(leader_speed)
        self.flock_gain = float(flock_gain)
        self._flock_default = None if flock_velocity is None else check_velocity(flock_velocity)
        self.env = None

    # ------------------------------------------------------------------ setup
    def reset(self, env: Any, seed: int | None = None) -> None:
        """Start an episode on ``env`` (already reset): read its public parameters."""
        super().reset(env, seed)
        self.settings = cfg = self._settings(env.config)
        self.memory = mem = Memory.empty(cfg.n)
        self.leader = LeaderShape(env.shape, self.env.shape_version, self.rng)
        self.rendezvous = Rendezvous(cfg, mem, self.leader)
        self.rejoin = Rejoin(cfg, mem, self.rendezvous)
        self.algorithm1 = Algorithm1(cfg, mem, self.rendezvous, self.rejoin, self.rng)
        self.flock = Flocking(cfg, mem, self._flock_default)
        self.algorithm3 = Algorithm3(mem, self.rendezvous, self.algorithm1, self.rejoin, self.flock)
        self.shape_change = ShapeChange(mem, self.rendezvous, self.algorithm1, self.flock)
        self.units: dict[Phase, PhaseUnit[Step]] = {
            Phase.RENDEZVOUS: self.rendezvous,
            Phase.APPROACH: Approach(cfg, mem, self.leader, self.rendezvous),
            Phase.FORM: self.algorithm1,
            Phase.DONE: self.algorithm3,
        }
        self.phase = Phase.RENDEZVOUS
        self.events: list[tuple[int, str]] = []
        self._name_to_id = {a: i for i, a in enumerate(env.possible_agents)}
        self._steps = 0
        self._started = False
        self._ids: np.ndarray | None = None
        self._row_of = np.full(cfg.n, -1, dtype=np.intp)

    def _settings(self, config: Any) -> Settings:
        """The episode's :class:`Settings`: the given tolerances, or their defaults for ``config``."""
        r_sc = float(config.r_sc)
        dt = float(config.dt)
        sigma = float(config.noise)
        smax = float(np.max(config.max_speeds()))
        eps = float(config.rendezvous_eps)
        p = self._params
        arrive_tol = p["arrive_tol"] or max(2.5 * sigma, 0.01 * r_sc)
        margin = p["margin"] or max(8.0 * sigma, 2.0 * arrive_tol, 0.02 * r_sc)
        safe_margin = p["safe_margin"] or max(smax * dt + 3.0 * sigma, 0.02 * r_sc)
        rendezvous_tol = p["rendezvous_tol"] or 0.95 * eps
        if margin >= r_sc:
            raise ValueError(f"margin={margin:g} is invalid: allowed < r_sc ({r_sc:g})")
        if rendezvous_tol >= eps:
            raise ValueError(f"rendezvous_tol={rendezvous_tol:g} is invalid: allowed < "
                             f"rendezvous_eps ({eps:g}), so that Eq. (7) holds")
        return Settings(
            point_choice=self.point_choice, holder_choice=self.holder_choice,
            tree_parent=self.tree_parent, lookahead=self.lookahead, leader_speed=self.leader_speed,
            flock_gain=self.flock_gain, r_sc=r_sc, dt=dt, sigma=sigma, eps=eps,
            s1=float(config.max_speeds()[LEADER]), arrive_tol=arrive_tol, margin=margin,
            safe_margin=safe_margin, waypoint_tol=p["waypoint_tol"] or max(2.0 * sigma, 0.02 * r_sc),
            rendezvous_tol=rendezvous_tol, r_safe=r_sc - safe_margin,
            # Flocking pauses to repair when a formation edge is stretched to r_sc - flock_slack,
            # and resumes once every edge is back within r_sc - 2 flock_slack.
            flock_slack=max(smax * dt + 2.0 * sigma, 0.01 * r_sc),
            dirs=sense_sphere_directions(config.sense_grid), n=int(config.n_slots))

    # --------------------------------------------------------------- public
    @property
    def formed(self) -> bool:
        """Algorithm 1/3 has finished: nothing left to place and no AR in transit."""
        return self._started and self.phase == Phase.DONE

    @property
    def flocking(self) -> bool:
        """Whether the formation flocks (Section 6.1)."""
        return self.flock.active

    def start_flocking(self, velocity: Sequence[float]) -> None:
        """Move the formed swarm with the leader's velocity (m/s), Section 6.1 / A4.

        Takes effect once the shape is formed (phase ``"done"``). The speed must leave
        room for the drift corrections: ``|velocity| <= 0.5 S_1``. While flocking,
        Algorithm 3 is suspended; after :meth:`stop_flocking` the ARs re-localise and,
        since the user's shape did not move, Algorithm 3 covers it again with spares.
        """
        if self.env is None:
            raise RuntimeError("start_flocking() called before reset(env)")
        self.flock.start(velocity)

    def stop_flocking(self) -> None:
        """Stop the flock; ARs re-localise from their measured vectors."""
        self.flock.stop()

    @property
    def n_moved(self) -> int:
        """ARs placed by Algorithms 1/3 since the last reset or shape change."""
        return self.memory.n_moved

    @property
    def rendezvous_steps(self) -> int:
        """Steps spent in the last rendezvous (including the leader approach)."""
        return self.rendezvous.tree.steps

    # ------------------------------------------------------------------- act
    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions of every AR for one step (see the package docstring for what is used)."""
        agents, obs = stack_observations(observations)
        if not agents:
            return {}
        slots = getattr(observations, "slots", None)
        if slots is None or len(slots) != len(agents):
            alive_names = set(self.env.agents)
            keep = [k for k, a in enumerate(agents) if a in alive_names]
            if len(keep) != len(agents):
                agents = [agents[k] for k in keep]
                obs = {key: val[keep] for key, val in obs.items()}
            slots = np.fromiter((self._name_to_id[a] for a in agents), np.intp, len(agents))
        ids = np.asarray(slots, dtype=np.intp)
        m = len(ids)
        changed = self._ids is None or len(ids) != len(self._ids) or not np.array_equal(ids, self._ids)
        if changed:
            self._ids = ids.copy()
            self._row_of = np.full(self.settings.n, -1, dtype=np.intp)
            self._row_of[ids] = np.arange(m)
        step = Step(obs=obs, ids=self._ids, row_of=self._row_of, velocity=np.zeros((m, 3)),
                    sensor=np.zeros(m), index=self._steps, events=self.events)
        self._ingest(step, changed)
        self.phase = self.units[self.phase].step(step)
        if self.rejoin.active(step):
            self.rejoin.guide(step, self.phase)
        if self.phase in (Phase.RENDEZVOUS, Phase.APPROACH):
            self.rendezvous.tree.steps += 1
        self._steps += 1
        mem = self.memory
        mem.last_v[:] = 0.0
        mem.last_v[self._ids] = step.velocity
        arr = np.zeros((m, 5), dtype=np.float32)
        arr[:, :3] = step.velocity / obs["self"][:, SELF.max_speed, None]
        arr[:, 3] = step.sensor
        arr[:, 4] = step.message
        return ActionDict(agents, arr)

    def _ingest(self, step: Step, changed: bool) -> None:
        """Leader position, deaths, arrivals, shape changes (the leader's view, A4)."""
        mem, n = self.memory, self.settings.n
        mem.g_leader = step.obs["global_pos"][step.row_of[LEADER]].astype(np.float64)
        mem.gk[LEADER] = mem.g_leader
        died = born = None
        if changed:
            now = np.zeros(n, dtype=bool)
            now[step.ids] = True
            died = mem.alive & ~now
            born = now & ~mem.alive
            mem.alive = now
            mem.anchored[LEADER] = True
            mem.role[LEADER] = Role.LEADER
            mem.role[born & (np.arange(n) != LEADER)] = Role.NEW
            mem.anchored[died] = False
        if not self._started:
            self._started = True
            self.phase = self.rendezvous.begin(step, initial=True)
            return
        if self.env.shape_version != self.leader.version:
            self.leader.update(self.env.shape, self.env.shape_version)
            self.phase = self.shape_change.apply(step)
            return
        if not changed:
            return
        if np.any(died):
            step.note(f"destroyed {np.flatnonzero(died).tolist()}")
            if self.phase == Phase.RENDEZVOUS:
                self.rendezvous.replan(step)
            self.algorithm1.on_deaths(step, died)
        if np.any(born) and self.phase == Phase.RENDEZVOUS:
            self.rendezvous.replan(step)
        elif np.any(born) and self.phase == Phase.APPROACH:
            mem.role[born] = Role.FOLLOW
