"""The paper's controller (Kim 2022, Sections 4-6) as the project's reference policy.

:class:`PaperPolicy` runs, through ``env.step`` only:

1. **Distributed rendezvous** (Section 4.2, Algorithm 2 of the paper's ref. [9]).
   A spanning tree T rooted at the leader is built from the BFS of Section 4.1;
   every AR memorises its ancestors. A leaf visits its ancestors in turn with
   Eq. (8); an AR that has met all its descendants starts doing the same; it
   stops when it is within ``rendezvous_tol`` of the leader, so that Eq. (7)
   (every AR within ``rendezvous_eps`` of the leader) holds at the end.
2. **Leader approach** (Section 4.2, last part): while no senseSphere point of
   the leader lies in the shape (and the leader is not inside it), the leader
   moves slowly towards the shape and the others follow it; then they settle
   on it again.
3. **Algorithm 1**: the leader switches its sensor on first; then the resting ARs
   ``u_N -> u_2`` are sent one at a time. Each finds the frontierPt holder
   ``u_f`` at the smallest hop distance, tracks the tree path to it with Eq. (8),
   then the edge to the chosen frontierPt of ``u_f``, and switches its sensor on
   (EnableSensor, Algorithm 2) on arrival. It stops when no AR reports a
   frontierPt holder within reach, or no resting AR is left.
4. **Algorithm 3** (Section 5): when frontierPts reappear after failures, or new
   ARs are added, the spare ARs rendezvous at the leader (which stays still) and
   Algorithm 1's loop covers the holes with them.
5. **Shape change** (Section 6.1.2): when the leader's shape changes, every AR
   switches its sensor off, all rendezvous at the still leader, then Algorithm 1
   runs on the new shape.
6. **Flocking** (Sections 1, 6.1): once formed, :meth:`PaperPolicy.start_flocking`
   (or ``flock_velocity``) makes the leader broadcast its velocity with message
   ``1`` (> 0.5 means *flock*); every AR applies it (A4) and corrects its own
   noise drift towards its place in the formation: its offset from the leader
   when the flock started, measured through the formation tree (each AR's
   ``u_f``), carried along the leader's reference track.

Information used, and the assumption that grants it
---------------------------------------------------
* ``close_rel``, ``close_id``, ``close_flags[:, 0]`` (neighbour), ``close_hops[:, 0]``:
  relative coordinates, ids and BFS hop counts of an AR's closeARs -- A1, plus
  the hop-count messages of the distributed BFS (Section 4.1, Eq. 6).
* ``parents_rel`` / ``parents_id``: the AR's BFS parents (towards the leader and
  towards the nearest frontierPt holder) and the measured vector to them -- the
  BFS messages of Section 4.1 and A1. At a rendezvous start every AR memorises
  its parent in T and the measured vector to it; the ancestors' ids and those
  vectors travel up and down T as messages.
* ``self[0]`` / ``self[1]`` (hop counts to the leader / the nearest frontierPt
  holder): the distributed BFS; ``self[2]`` own sensor state; ``self[4]`` own S_i.
  ``self[1] == 0`` marks a frontierPt holder; "no frontierPt detected" is "no
  holder that the leader's BFS reaches".
* ``frontier_rel`` / ``frontier_mask`` of ``u_f``: its own frontierPts -- A2,
  sent to ``u_i`` over the path (and the choice of ``f_{u_i}`` made there).
* ``global_pos`` of the leader and ``env.shape`` -- A4 (only the leader uses them:
  to anchor the swarm's frame, to test its own senseSphere points for shapePts,
  to approach the shape, and to notice that the user gave a new shape by the
  identity of ``env.shape``).
* Global positions: a deployed AR localises itself on arrival from ``u_f``'s
  (or the leader's) global position and its measured vector (Theorem 2); at a
  rendezvous start the still ARs' positions are composed from the measured tree
  edges down from the leader. The leader can send these to any AR (A4).
* The leader's broadcast (A4) carries the coordinator state: whose turn it is in
  Algorithm 1 / 3 (the token ``u_i`` of "i = i - 1", handed down by id), the
  rendezvous-complete signal (Eq. 7 holds), the shape-change order (switch
  sensors off and rendezvous), and the flocking velocity. Those live in this
  object, which plays the leader's and the ARs' memories; each AR's motion uses
  only its own observation plus what the messages above carry.
* ``env.config`` public parameters (``r_sc``, ``dt``, ``noise`` to size margins,
  ``max_speed``, ``rendezvous_eps``, ``sense_grid``, ``n_slots``) and the agent
  names (``env.possible_agents``; ``env.agents`` only to drop dead agents from a
  plain observation dict).

It never reads ``env.world``, ``env.network``, ``env.frontier`` or ``env.coverage``
(``tests/test_paper_policy.py`` runs it behind a view of the env without them).

Navigation. A moving AR steers by Eq. (8) towards the relative position of its
current waypoint. That vector is measured directly when the waypoint is listed
among its closeARs or is a BFS parent; otherwise it is the sum of the measured
vector to another localised AR and the two ARs' known positions, which is the
same vector composed from local measurements. When nothing localised is in
sight for a step, the AR dead-reckons with its own last command.

Deviations from the paper (all to survive 1 m process noise, Eq. 10)
--------------------------------------------------------------------
* **Placement margin**: the paper puts ``u_i`` on the frontierPt, at exactly
  ``r_sc`` from ``u_f``; neighbours need a distance strictly below ``r_sc``, so
  with noise that disconnects about half the time. ``u_i`` is placed on the
  segment from ``u_f`` to the frontierPt, ``margin`` metres inside ``r_sc``
  (default ``max(8 sigma, 2 arrive_tol, 0.02 r_sc)``, 8 m for the paper's 1 m
  noise); the frontierPt is then within ``margin`` of ``u_i`` and vanishes as
  in the paper. Why 8 sigma: with S_i dt = 1 m of correction per step against
  1.6 m of noise, an AR hovers around its target with a distance distribution
  ~ r^2 exp(-2 r S_i dt / sigma^2) (mean 1.5 m, tail ~1e-5 beyond 8 m, by that
  estimate). With a 4 m margin and 1.5 m tolerance, one 20-episode run of the
  four paper scenarios had a disconnected step on paper-sphere and on paper-box
  (an AR hovering at its target strayed 4.7 m out), a second run none; with 8 m
  none of the 30 acceptance episodes (seeds 0-4 of the four paper scenarios,
  failures and shape-change) did. 4 m needs fewer ARs on the spheres (38.4 /
  14.0 against 41.8 / 15.2) but more on the boxes (11.4 / 22.8 against 8.8 /
  19.2), and longer times (more retries at the target).
* **Closed-loop final approach**: the last steps use speed ``min(S_i, d / dt)``
  and the AR switches its sensor on only when its estimated position is within
  ``arrive_tol`` of the target and strictly inside ``r_sc - margin / 4`` of
  ``u_f`` (retrying otherwise); an AR at rest commands zero velocity, so no
  process noise acts on it.
* **Look-ahead** (``lookahead=True``, default): instead of touching every AR
  of its path, an AR takes as anchor the furthest path AR already within
  ``r_safe = r_sc - safe_margin`` of it (default ``safe_margin = S_i dt + 3
  sigma``) and heads for the next element of the path (AR, or ``f_{u_i}``
  after ``u_f``) when that lies within ``r_safe`` of the anchor too -- the
  anchor's ``r_safe`` ball is convex, so the straight leg stays inside it --
  and for the anchor itself otherwise. It is thus always within ``r_safe`` of a
  still AR; paths and times are shorter (measured below). ``lookahead=False``
  visits every AR of the path within ``waypoint_tol``, as the paper words it.
* **Tree parents** (``tree_parent="nearest"``): among the neighbours one hop
  closer to the leader, the nearest is taken as parent in T (the BFS leaves this
  tie open), so edges are short and an AR that starts to move is rarely near the
  edge of its parent's range.
* **Partitions after failures** (not in the paper): failures can cut deployed
  ARs off the leader's network (their BFS hop count becomes -1). Such an AR,
  once it sees a connected closeAR (A1), switches its sensor off, moves to it,
  rendezvouses at the leader and becomes a spare; Algorithm 3 covers its post.
* **Flocking under noise**: with 1 m noise per step against S_i dt = 1 m of
  correction, drift cannot be cancelled every step; the flock pauses whenever a
  formation edge reaches ``r_sc - (S_i dt + 2 sigma)``: the leader stands still
  and, top-down, only the ARs whose edge is (or would become) stretched move
  back next to their parent, the others command zero velocity. It resumes when
  every edge is back within ``max(r_sc - 2 (S_i dt + 2 sigma), start + sigma)``.
  Connection is kept; the mean speed is below the commanded one (measured on
  small-sphere, 0.27 m/s commanded: about 0.18 m/s at 0.5 m noise, 0.14 at 1 m).
* **Leader approach**: the leader heads for the nearest of 2048 quasi-random
  interior points of the shape at ``leader_speed * S_1``; the resting ARs
  follow it and settle within ``rendezvous_tol`` when it stops.

Open choices (constructor parameters): ``point_choice`` (which frontierPt of
``u_f``), ``holder_choice`` (ties between holders at the same hop distance),
``arrive_tol``, ``margin``, ``safe_margin``, ``waypoint_tol``,
``rendezvous_tol``, ``leader_speed``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from swarm_env.geometry import sample_interior, sense_sphere_directions
from swarm_env.schema import CLOSE_HOPS, PARENT, SELF

from ._paper_nav import (
    ancestor_chains,
    localise,
    measured_rel,
    speed_limited,
    tree_parents,
)
from .base import Policy, stack_observations

__all__ = ["PaperPolicy", "POINT_CHOICES", "HOLDER_CHOICES", "TREE_PARENTS"]

POINT_CHOICES = ("most_cover", "first", "nearest_leader", "farthest_leader", "random")
HOLDER_CHOICES = ("bfs", "nearest", "oldest")
TREE_PARENTS = ("nearest", "bfs")

# Roles of an AR in the coordinator's memory.
NEW, REST, DEPLOYED, WAIT, MOVE, MOVER, FOLLOW, REJOIN, LEADER_ROLE = range(9)
LEADER = 0

RENDEZVOUS, APPROACH, FORM, DONE = "rendezvous", "approach", "form", "done"


def _check_choice(name: str, value: Any, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is invalid: allowed {list(allowed)}")


def _check_positive(name: str, value: Any, allow_none: bool = True, strict: bool = True) -> None:
    if value is None and allow_none:
        return
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and np.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        raise ValueError(f"{name}={value!r} is invalid: allowed a finite number "
                         f"{'> 0' if strict else '>= 0'}{' or None' if allow_none else ''}")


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
    phase : str
        ``"rendezvous"``, ``"approach"``, ``"form"`` or ``"done"``.
    n_moved : int
        ARs placed by Algorithms 1/3 since the last reset or shape change.
    rendezvous_steps : int
        Steps spent in the last rendezvous (including the leader approach).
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
        self._flock_default = None if flock_velocity is None else self._check_velocity(flock_velocity)
        self.env = None

    # ------------------------------------------------------------------ setup
    def reset(self, env: Any, seed: int | None = None) -> None:
        """Start an episode on ``env`` (already reset): read its public parameters."""
        super().reset(env, seed)
        cfg = env.config
        self.r_sc = float(cfg.r_sc)
        self.dt = float(cfg.dt)
        sigma = float(cfg.noise)
        smax = float(np.max(cfg.max_speeds()))
        self.eps = float(cfg.rendezvous_eps)
        p = self._params
        self.arrive_tol = p["arrive_tol"] or max(2.5 * sigma, 0.01 * self.r_sc)
        self.margin = p["margin"] or max(8.0 * sigma, 2.0 * self.arrive_tol, 0.02 * self.r_sc)
        self.safe_margin = p["safe_margin"] or max(smax * self.dt + 3.0 * sigma, 0.02 * self.r_sc)
        self.waypoint_tol = p["waypoint_tol"] or max(2.0 * sigma, 0.02 * self.r_sc)
        self.rendezvous_tol = p["rendezvous_tol"] or 0.95 * self.eps
        if self.margin >= self.r_sc:
            raise ValueError(f"margin={self.margin:g} is invalid: allowed < r_sc ({self.r_sc:g})")
        if self.rendezvous_tol >= self.eps:
            raise ValueError(f"rendezvous_tol={self.rendezvous_tol:g} is invalid: allowed < "
                             f"rendezvous_eps ({self.eps:g}), so that Eq. (7) holds")
        self.r_safe = self.r_sc - self.safe_margin
        # Flocking pauses to repair when a formation edge is stretched to r_sc - flock_slack,
        # and resumes once every edge is back within r_sc - 2 flock_slack.
        self.flock_slack = max(smax * self.dt + 2.0 * sigma, 0.01 * self.r_sc)
        self.sigma = sigma
        self.dirs = sense_sphere_directions(cfg.sense_grid)
        self.n = n = int(cfg.n_slots)
        self._name_to_id = {a: i for i, a in enumerate(env.possible_agents)}
        self.role = np.full(n, NEW, dtype=np.int8)
        self.alive = np.zeros(n, dtype=bool)
        self.gk = np.zeros((n, 3))
        self.anchored = np.zeros(n, dtype=bool)
        self.est = np.zeros((n, 3))
        self.last_v = np.zeros((n, 3))
        # Rendezvous memory (per AR): parent, ancestors, progress, meetings.
        self.parent = np.full(n, -1, dtype=np.intp)
        self.relp = np.zeros((n, 3))
        self.anc = np.full((n, 1), -1, dtype=np.intp)
        self.idx = np.zeros(n, dtype=np.intp)
        self.met = np.zeros(n, dtype=np.int64)
        self.ndesc = np.zeros(n, dtype=np.int64)
        # Algorithm 1 memory.
        self.deploy_anchor = np.full(n, -1, dtype=np.intp)
        self.deploy_order = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        self.mover: int | None = None
        self.path = np.zeros(0, dtype=np.intp)
        self.widx = 0
        self.final = False
        self.target = np.zeros(3)
        self.u_f = -1
        self.n_moved = 0
        self.n_deployed_total = 0
        self.rendezvous_steps = 0
        self._steps = 0
        self._started = False
        self._ids: np.ndarray | None = None
        self._row_of = np.full(n, -1, dtype=np.intp)
        self._after_rv = FORM
        self.phase = RENDEZVOUS
        self._shape = env.shape
        self._shape_version = self.env.shape_version
        self._shape_samples: np.ndarray | None = None
        self._flock_v: np.ndarray | None = None
        self._flock_ref: dict[str, np.ndarray] | None = None
        self._auto_flock = self._flock_default is not None
        self._relocalise = False
        self.events: list[tuple[int, str]] = []

    @staticmethod
    def _check_velocity(v: Sequence[float]) -> np.ndarray:
        arr = np.asarray(v, dtype=np.float64).reshape(-1)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"flock velocity={v!r} is invalid: allowed 3 finite numbers (m/s)")
        return arr

    # --------------------------------------------------------------- public
    @property
    def formed(self) -> bool:
        """Algorithm 1/3 has finished: nothing left to place and no AR in transit."""
        return self._started and self.phase == DONE

    @property
    def flocking(self) -> bool:
        return self._flock_v is not None

    def start_flocking(self, velocity: Sequence[float]) -> None:
        """Move the formed swarm with the leader's velocity (m/s), Section 6.1 / A4.

        Takes effect once the shape is formed (phase ``"done"``). The speed must leave
        room for the drift corrections: ``|velocity| <= 0.5 S_1``. While flocking,
        Algorithm 3 is suspended; after :meth:`stop_flocking` the ARs re-localise and,
        since the user's shape did not move, Algorithm 3 covers it again with spares.
        """
        if self.env is None:
            raise RuntimeError("start_flocking() called before reset(env)")
        v = self._check_velocity(velocity)
        s1 = float(self.env.config.max_speeds()[LEADER])
        if np.linalg.norm(v) > 0.5 * s1 + 1e-12:
            raise ValueError(f"velocity={velocity!r} is invalid: allowed |v| <= 0.5 S_1 "
                             f"({0.5 * s1:g} m/s), leaving room for drift corrections")
        self._flock_v = v
        self._flock_ref = None  # recorded at the first flocking step

    def stop_flocking(self) -> None:
        """Stop the flock; ARs re-localise from their measured vectors."""
        self._flock_v = None
        self._flock_ref = None
        self._relocalise = True

    # ------------------------------------------------------------------- act
    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions of every AR for one step (see the module docstring for what is used)."""
        agents, st = stack_observations(observations)
        if not agents:
            return {}
        slots = getattr(observations, "slots", None)
        if slots is None or len(slots) != len(agents):
            alive_names = set(self.env.agents)
            keep = [k for k, a in enumerate(agents) if a in alive_names]
            if len(keep) != len(agents):
                agents = [agents[k] for k in keep]
                st = {key: val[keep] for key, val in st.items()}
            slots = np.fromiter((self._name_to_id[a] for a in agents), np.intp, len(agents))
        ids = np.asarray(slots, dtype=np.intp)
        m = len(ids)
        changed = self._ids is None or len(ids) != len(self._ids) or not np.array_equal(ids, self._ids)
        if changed:
            self._ids = ids.copy()
            self._row_of = np.full(self.n, -1, dtype=np.intp)
            self._row_of[ids] = np.arange(m)
        out_v = np.zeros((m, 3))
        sensor = np.zeros(m)
        message = 0.0
        self._ctx = (st, self._ids, self._row_of, out_v, sensor)
        self._ingest(st, self._ids, self._row_of, sensor, changed)
        if self.phase == RENDEZVOUS:
            self._step_rendezvous()
        elif self.phase == APPROACH:
            self._step_approach()
        elif self.phase == FORM:
            self._step_form()
        else:
            message = self._step_done()
        if self._any_rejoin():
            self._step_rejoin()
        if self.phase in (RENDEZVOUS, APPROACH):
            self.rendezvous_steps += 1
        self._steps += 1
        self.last_v[:] = 0.0
        self.last_v[self._ids] = out_v
        arr = np.zeros((m, 5), dtype=np.float32)
        arr[:, :3] = out_v / st["self"][:, SELF.max_speed, None]
        arr[:, 3] = sensor
        arr[:, 4] = message
        return dict(zip(agents, arr))

    # ------------------------------------------------------------ bookkeeping
    def _ingest(self, st, ids, row_of, sensor, changed: bool) -> None:
        """Leader position, deaths, arrivals, shape changes (the leader's view, A4)."""
        self.g_leader = st["global_pos"][row_of[LEADER]].astype(np.float64)
        self.gk[LEADER] = self.g_leader
        died = born = None
        if changed:
            now = np.zeros(self.n, dtype=bool)
            now[ids] = True
            died = self.alive & ~now
            born = now & ~self.alive
            self.alive = now
            self.anchored[LEADER] = True
            self.role[LEADER] = LEADER_ROLE
            self.role[born & (np.arange(self.n) != LEADER)] = NEW
            self.anchored[died] = False
        if not self._started:
            self._started = True
            self._start_rendezvous(after=FORM, initial=True)
            return
        if self.env.shape_version != self._shape_version:
            self._shape, self._shape_version = self.env.shape, self.env.shape_version
            self._shape_samples = None
            self._shape_change(sensor)
            return
        if not changed:
            return
        if np.any(died):
            self._on_deaths(died)
        if np.any(born) and self.phase == RENDEZVOUS:
            self._replan_rendezvous()
        elif np.any(born) and self.phase == APPROACH:
            self.role[born] = FOLLOW

    def _rows(self, mask_slots: np.ndarray) -> np.ndarray:
        """Rows of the alive ARs selected by a (n_slots,) mask."""
        st, ids, row_of, _, _ = self._ctx
        return row_of[np.flatnonzero(mask_slots & self.alive)]

    def _on_deaths(self, died: np.ndarray) -> None:
        self.events.append((self._steps, f"destroyed {np.flatnonzero(died).tolist()}"))
        if self.phase == RENDEZVOUS:
            self._replan_rendezvous()
        if self.mover is not None:
            if died[self.mover]:
                self.mover = None
            elif np.any(died[self.path]) or died[self.u_f]:
                self._plan_mover(self.mover, replan=True)

    def _shape_change(self, sensor: np.ndarray) -> None:
        """Section 6.1.2: all sensors off, rendezvous at the still leader, then Algorithm 1."""
        self.events.append((self._steps, "shape change"))
        sensor[:] = -1.0
        self.mover = None
        self._flock_v = None
        self._flock_ref = None
        self.n_moved = 0
        self.deploy_anchor[:] = -1
        self.deploy_order[:] = np.iinfo(np.int64).max
        self._start_rendezvous(after=FORM, initial=True)

    # ------------------------------------------------------------- rendezvous
    def _start_rendezvous(self, after: str, initial: bool = False) -> None:
        """Build T (Section 4.1) and each AR's ancestor list for the rendezvous of Section 4.2.

        ``initial``: every non-leader AR takes part (start, shape change);
        otherwise only the unsettled ones (new ARs, spares, followers).
        """
        st, ids, row_of, _, _ = self._ctx
        nonleader = np.arange(self.n) != LEADER
        if initial:
            part = self.alive & nonleader
        else:
            part = self.alive & np.isin(self.role, (NEW, WAIT, MOVE, FOLLOW))
        self._after_rv = after
        self.rendezvous_steps = 0 if initial else self.rendezvous_steps
        self._plan_tree(part)
        self.phase = RENDEZVOUS

    def _replan_rendezvous(self) -> None:
        part = self.alive & np.isin(self.role, (NEW, WAIT, MOVE))
        self._plan_tree(part)

    def _plan_tree(self, part: np.ndarray) -> None:
        st, ids, row_of, _, _ = self._ctx
        rows_all = row_of[np.flatnonzero(self.alive & (np.arange(self.n) != LEADER))]
        reach = st["self"][rows_all, SELF.hops_leader] >= 0
        rows_all = rows_all[reach]
        unreachable = self.alive.copy()
        unreachable[ids[rows_all]] = False
        unreachable[LEADER] = False
        part = part & ~unreachable
        self.role[part] = WAIT
        lost = unreachable & (self.role != DEPLOYED)
        self.role[lost] = REJOIN
        self.anchored[lost] = False
        parent, relp = tree_parents(st, rows_all, self.tree_parent)
        self.parent[:] = -1
        self.parent[ids[rows_all]] = parent
        self.relp[ids[rows_all]] = relp
        anc = ancestor_chains(self.parent)
        depth = (anc >= 0).sum(axis=1)
        for d in range(1, anc.shape[1] + 1):
            sel = np.flatnonzero(part & (depth == d))
            if len(sel):
                # Positions composed from measured tree edges: the frame of the leader (A4).
                self.gk[sel] = self.gk[self.parent[sel]] - self.relp[sel]
        self.anchored[part] = True
        ndesc = np.zeros(self.n, dtype=np.int64)
        mask = part[:, None] & (anc >= 0)
        up = anc[mask]
        np.add.at(ndesc, up[part[up]], 1)
        self.anc = anc
        self.ndesc = ndesc
        self.met[part] = 0
        self.idx[part] = 0

    def _step_rendezvous(self) -> None:
        st, ids, row_of, out_v, sensor = self._ctx
        wait = self.alive & (self.role == WAIT) & (self.met >= self.ndesc)
        # An AR that has met all its descendants starts visiting its ancestors.
        self.role[wait] = MOVE
        self.anchored[wait] = False
        self.est[wait] = self.gk[wait]
        rows = self._rows(self.role == MOVE)
        if len(rows):
            slots = ids[rows]
            e = self._estimate(rows, slots)
            a = self.anc[slots]
            valid = a >= 0
            g = self.gk[np.where(valid, a, 0)]
            dist = np.linalg.norm(g - e[:, None, :], axis=2)
            i0 = self.idx[slots]
            k = np.arange(a.shape[1])[None, :]
            r = np.arange(len(rows))
            # Meeting the current ancestor (within waypoint_tol) moves on to the next one.
            i1 = i0 + ((dist[r, i0] < self.waypoint_tol) & (a[r, i0] != LEADER))
            if self.lookahead:
                cond = valid & (k >= i0[:, None]) & (dist < self.r_safe)
                has = cond.any(axis=1)
                last = a.shape[1] - 1 - np.argmax(cond[:, ::-1], axis=1)
                i1 = np.where(has, np.maximum(last, i1), i1)
            passed = valid & (k >= i0[:, None]) & (k < i1[:, None])
            np.add.at(self.met, a[passed], 1)
            self.idx[slots] = i1
            tgt = a[r, i1]
            d = dist[r, i1]
            arrived = (tgt == LEADER) & (d < self.rendezvous_tol)
            go = ~arrived
            out_v[rows[go]] = speed_limited(g[r, i1][go] - e[go], self.dt,
                                            st["self"][rows[go], SELF.max_speed].astype(np.float64))
            done = slots[arrived]
            self.role[done] = REST
            self.anchored[done] = True
            self.gk[done] = e[arrived]
        if not np.any(self.alive & np.isin(self.role, (WAIT, MOVE))):
            self._rendezvous_complete()

    def _estimate(self, rows: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """Localise moving ARs from measured localised ARs, else dead-reckon."""
        st = self._ctx[0]
        e, ok = localise(st, rows, self.anchored, self.gk)
        dr = self.est[slots] + self.last_v[slots] * self.dt
        e = np.where(ok[:, None], e, dr)
        self.est[slots] = e
        return e

    def _rendezvous_complete(self) -> None:
        """Eq. (7) holds: every alive AR in T is within rendezvous_eps of the leader."""
        self.events.append((self._steps, "rendezvous complete"))
        st, ids, row_of, _, _ = self._ctx
        leader_on = st["self"][row_of[LEADER], SELF.sensing] > 0.5
        if not leader_on and not self._leader_has_shape_pt():
            self.phase = APPROACH
            rest = self.alive & (self.role == REST)
            self.role[rest] = FOLLOW
            self.anchored[rest] = False
            self.est[rest] = self.gk[rest]
            self.events.append((self._steps, "leader approaches the shape"))
        else:
            self.phase = self._after_rv

    # --------------------------------------------------------------- approach
    def _leader_has_shape_pt(self) -> bool:
        """Whether the leader's senseSphere has a shapePt, or the leader is in the shape (A4).

        The second case covers shapes smaller than one coverage ball, which have no
        shapePt anywhere once the leader is inside them.
        """
        pts = np.vstack([self.g_leader[None], self.g_leader + self.r_sc * self.dirs])
        return bool(np.any(self._shape.contains(pts)))

    def _step_approach(self) -> None:
        """Section 4.2: the leader moves slowly towards the shape; the others follow it."""
        st, ids, row_of, out_v, sensor = self._ctx
        if self._leader_has_shape_pt():
            self._start_rendezvous(after=FORM)  # settle on the now still leader
            self._step_rendezvous()
            return
        if self._shape_samples is None:
            self._shape_samples = sample_interior(self._shape, 2048, self.rng)
        aim = self._shape_samples[np.argmin(np.linalg.norm(self._shape_samples - self.g_leader,
                                                           axis=1))]
        lead_row = row_of[LEADER]
        s1 = float(st["self"][lead_row, SELF.max_speed])
        v_l = speed_limited((aim - self.g_leader)[None], self.dt,
                            np.array([self.leader_speed * s1]))[0]
        out_v[lead_row] = v_l
        rows = self._rows(self.role == FOLLOW)
        if len(rows):
            slots = ids[rows]
            rel, ok = measured_rel(st, rows, np.zeros(len(rows), dtype=np.intp))
            dr = self.est[slots] + self.last_v[slots] * self.dt
            e = np.where(ok[:, None], self.g_leader - rel, dr)
            self.est[slots] = e
            goal = self.g_leader + v_l * self.dt
            s_i = st["self"][rows, SELF.max_speed].astype(np.float64)
            out_v[rows] = speed_limited(goal - e, self.dt, s_i)

    # ------------------------------------------------------------ Algorithm 1
    def _step_form(self) -> None:
        st, ids, row_of, out_v, sensor = self._ctx
        lead_row = row_of[LEADER]
        if st["self"][lead_row, SELF.sensing] < 0.5:
            sensor[lead_row] = 1.0  # Algorithm 1, line 3
            return
        if self.mover is None:
            self._mark_cut_off()
            if np.any(self.alive & (self.role == NEW)):
                self._start_rendezvous(after=FORM)
                self._step_rendezvous()
                return
            if not self._next_mover():
                self.phase = DONE
                self.events.append((self._steps, "formation complete"))
                return
        self._step_mover()

    def _next_mover(self) -> bool:
        """Hand the turn to the highest-numbered resting AR (u_N -> u_2) and plan its path."""
        st, ids, row_of, _, _ = self._ctx
        if not np.any(self._holders(st)):
            return False  # Algorithm 1, line 7: no frontierPt detected
        spares = np.flatnonzero(self.alive & (self.role == REST))
        if len(spares) == 0:
            return False  # i reached 1: no AR left
        mover = int(spares.max())
        if not self._plan_mover(mover, replan=False):
            return False
        return True

    def _plan_mover(self, mover: int, replan: bool) -> bool:
        """Find u_f (Algorithm 1, lines 6-11), the path to it and f_{u_i}."""
        st, ids, row_of, _, _ = self._ctx
        row_m = row_of[mover]
        path: list[int] = []
        if self.holder_choice == "bfs" or replan:
            p = int(st["parents_id"][row_m, PARENT.frontier])
            while p >= 0 and len(path) <= self.n:
                path.append(p)
                rp = row_of[p]
                if st["self"][rp, SELF.hops_frontier] == 0:
                    break
                p = int(st["parents_id"][rp, PARENT.frontier])
            if not path or st["self"][row_of[path[-1]], SELF.hops_frontier] != 0:
                path = []
        else:
            own = st["self"]
            hold = np.flatnonzero((own[:, SELF.hops_frontier] == 0) & (own[:, SELF.sensing] > 0.5))
            hops = st["self"][hold, SELF.hops_leader]
            ok = hops >= 0
            hold, hops = hold[ok], hops[ok]
            if len(hold):
                cand = ids[hold[hops == hops.min()]]
                if self.holder_choice == "nearest":
                    f = int(cand[np.argmin(np.linalg.norm(self.gk[cand] - self.g_leader, axis=1))])
                else:
                    f = int(cand[np.argmin(self.deploy_order[cand])])
                chain = [f]
                while chain[-1] != LEADER and len(chain) <= self.n:
                    chain.append(int(st["parents_id"][row_of[chain[-1]], PARENT.leader]))
                    if chain[-1] < 0:
                        chain = []
                        break
                path = chain[::-1]
        if not path or not np.all(self.anchored[path]):
            if replan:
                # No holder in reach from here: go back to the leader and wait as a spare.
                self.mover = None
                self.role[mover] = NEW
                self.anchored[mover] = False
                return False
            return False
        f = path[-1]
        row_f = row_of[f]
        qs = np.flatnonzero(st["frontier_mask"][row_f] > 0.5)
        rel = st["frontier_rel"][row_f, qs].astype(np.float64)
        q = self._choose_point(rel, f)
        self.mover = mover
        if not replan:
            self.role[mover] = MOVER
            self.anchored[mover] = False
            self.est[mover] = self.gk[mover]
        self.path = np.asarray(path, dtype=np.intp)
        self.widx = 0
        self.final = False
        self.u_f = f
        self.target = self.gk[f] + rel[q] * ((self.r_sc - self.margin) / self.r_sc)
        # Path ARs stand still while u_i travels: their positions and which of them lie within
        # r_safe of the previous one (so the next one can be headed for early) are fixed.
        self._path_pts = self.gk[self.path].copy()
        nxt = np.vstack([self._path_pts[1:], self.target[None]])
        self._step_ok = np.linalg.norm(nxt - self._path_pts, axis=1) < self.r_safe
        return True

    def _choose_point(self, rel: np.ndarray, f: int) -> int:
        """Index into ``rel`` (u_f's frontierPts, (q, 3)) of the point to fill."""
        rule = self.point_choice
        if rule == "first" or len(rel) == 1:
            return 0
        if rule == "random":
            return int(self.rng.integers(len(rel)))
        if rule in ("nearest_leader", "farthest_leader"):
            d = np.linalg.norm(self.gk[f] + rel - self.g_leader, axis=1)
            return int(np.argmin(d) if rule == "nearest_leader" else np.argmax(d))
        # most_cover: the placement that makes the most of u_f's frontierPts vanish.
        place = rel * ((self.r_sc - self.margin) / self.r_sc)
        d2 = np.sum((place[:, None, :] - rel[None, :, :]) ** 2, axis=2)
        return int(np.argmax((d2 <= self.r_sc ** 2).sum(axis=1)))

    def _localise_one(self, row: int, slot: int) -> np.ndarray:
        """:func:`localise` for one AR with small-array arithmetic (the Algorithm 1 hot path)."""
        st = self._ctx[0]
        ids = np.concatenate((st["close_id"][row], st["parents_id"][row])).astype(np.intp)
        ok = ids >= 0
        ok &= self.anchored[ids]
        if ok.any():
            rel = np.concatenate((st["close_rel"][row], st["parents_rel"][row]))[ok]
            e = (self.gk[ids[ok]] - rel).sum(axis=0) / len(rel)
        else:
            e = self.est[slot] + self.last_v[slot] * self.dt
        self.est[slot] = e
        return e

    def _step_mover(self) -> None:
        st, ids, row_of, out_v, sensor = self._ctx
        m = self.mover
        row = row_of[m]
        e = self._localise_one(row, m)
        pts = self._path_pts
        n_path = len(pts)
        dist = np.sqrt(((pts - e) ** 2).sum(axis=1))
        if not self.final:
            if dist[self.widx] < self.waypoint_tol:
                # Met the current path AR: on to the next one, or the edge to f_{u_i}.
                self.widx += 1
            if self.lookahead and self.widx < n_path:
                # Anchor: the furthest path AR already within r_safe. Heading for the element
                # after it keeps the AR inside the anchor's r_safe ball when that element is
                # inside it too (the ball is convex); otherwise head for the anchor itself.
                near = np.flatnonzero(dist[max(self.widx - 1, 0):] < self.r_safe)
                if len(near):
                    a = int(near[-1]) + max(self.widx - 1, 0)
                    self.widx = max(self.widx, a + 1 if self._step_ok[a] else a)
            self.final = self.widx >= n_path
            self.widx = min(self.widx, n_path - 1)
        goal = self.target if self.final else pts[self.widx]
        gap = goal - e
        d = float(np.sqrt(gap @ gap))
        if self.final and d < self.arrive_tol:
            edge = e - self.gk[self.u_f]
            if float(np.sqrt(edge @ edge)) < self.r_sc - 0.25 * self.margin:
                sensor[row] = 1.0  # EnableSensor (Algorithm 2)
                self.role[m] = DEPLOYED
                self.anchored[m] = True
                self.gk[m] = e  # Theorem 2: localised from u_f's position and the measured vector
                self.deploy_anchor[m] = self.u_f
                self.n_deployed_total += 1
                self.deploy_order[m] = self.n_deployed_total
                self.n_moved += 1
                self.mover = None
                return
        smax = float(st["self"][row, SELF.max_speed])
        speed = d / self.dt
        out_v[row] = gap / self.dt * (smax / speed if speed > smax else 1.0)

    # ------------------------------------------------------ done, Algorithm 3
    def _step_done(self) -> float:
        st, ids, row_of, out_v, sensor = self._ctx
        if self._auto_flock:
            self._auto_flock = False
            self.start_flocking(self._flock_default)
        if self._flock_v is not None:
            return self._step_flock()
        if self._relocalise:
            self._relocalise_all()
        if np.any(self.alive & (self.role == NEW)):
            self._start_rendezvous(after=FORM)
            self._step_rendezvous()
            return 0.0
        if np.any(self._holders(st)) and np.any(self.alive & (self.role == REST)):
            # Algorithm 3: frontierPts reappeared (failures) -- cover the holes with spares.
            self.events.append((self._steps, "algorithm 3"))
            self.phase = FORM
            self._step_form()
            return 0.0
        self._mark_cut_off()
        return 0.0

    def _mark_cut_off(self) -> None:
        """Deployed ARs that failures cut off from the leader's network rejoin it (not in the paper).

        They know it locally: the BFS of Section 4.1 no longer reaches them (hop count -1).
        Their post becomes a hole that Algorithm 3 covers with a spare.
        """
        st, ids, _, _, _ = self._ctx
        cut = (st["self"][:, SELF.hops_leader] < 0) & (self.role[ids] == DEPLOYED)
        if np.any(cut):
            slots = ids[cut]
            self.role[slots] = REJOIN
            self.anchored[slots] = False
            self.deploy_anchor[slots] = -1
            self.events.append((self._steps, f"rejoin {slots.tolist()}"))

    def _any_rejoin(self) -> bool:
        return bool(np.any(self.role[self._ids] == REJOIN))

    @staticmethod
    def _holders(st: dict[str, np.ndarray]) -> np.ndarray:
        """(rows,) bool: sensing ARs holding a frontierPt, in reach of the leader (BFS)."""
        s = st["self"]
        return (s[:, 1] == 0) & (s[:, 2] > 0.5) & (s[:, 0] >= 0)

    def _step_rejoin(self) -> None:
        """ARs cut off from the leader move towards a closeAR that is connected (A1 + BFS hops).

        Once the BFS reaches them again they rendezvous at the leader and become spares.
        """
        st, ids, row_of, out_v, sensor = self._ctx
        rows = self._rows(self.role == REJOIN)
        hops = st["self"][rows, SELF.hops_leader]
        back = hops >= 0
        if np.any(back):
            self.role[ids[rows[back]]] = NEW
            if self.phase == RENDEZVOUS:
                self._replan_rendezvous()
        rows = rows[~back]
        if len(rows) == 0:
            return
        seen = (st["close_hops"][rows, :, CLOSE_HOPS.leader] >= 0) & (st["close_id"][rows] >= 0)
        has = seen.any(axis=1)
        k = np.argmax(seen, axis=1)
        rel = st["close_rel"][rows, k].astype(np.float64)
        go = rows[has]
        # Only an AR that sees the way back gives up its post; the others keep covering.
        sensor[go] = -1.0
        out_v[go] = speed_limited(rel[has], self.dt, st["self"][go, SELF.max_speed].astype(np.float64))

    # --------------------------------------------------------------- flocking
    def _flock_tree(self) -> tuple[np.ndarray, np.ndarray]:
        """Formation parent of every alive AR (the u_f it was placed from; the leader for the
        others) and its depth in that tree."""
        par = np.full(self.n, -1, dtype=np.intp)
        dep = self.alive & (self.deploy_anchor >= 0)
        par[dep] = self.deploy_anchor[dep]
        bad = dep & ~self.alive[np.maximum(par, 0)]
        par[bad] = -1
        others = self.alive & (par < 0) & (np.arange(self.n) != LEADER)
        par[others] = LEADER
        anc = ancestor_chains(par)
        return par, (anc >= 0).sum(axis=1)

    def _localise_tree(self, depth: np.ndarray) -> np.ndarray:
        """Positions of all ARs now, localised level by level from the leader (A4) down.

        Level ``d`` uses the measured vectors (A1) to ARs of the levels above, already placed
        this step; an AR that measures none of them keeps its dead-reckoned position.
        """
        st, ids, row_of, _, _ = self._ctx
        cur = self.gk.copy()
        known = np.zeros(self.n, dtype=bool)
        known[LEADER] = True
        cur[LEADER] = self.g_leader
        for d in range(1, int(depth.max(initial=0)) + 1):
            sel = np.flatnonzero(self.alive & (depth == d))
            if len(sel) == 0:
                continue
            e, ok = localise(st, row_of[sel], known, cur)
            cur[sel[ok]] = e[ok]
            known[sel] = True
        return cur

    def _step_flock(self) -> float:
        """All ARs apply the leader's broadcast velocity (A4) and correct their own drift.

        Each AR's reference is its offset from the leader when the flock started (measured
        through the formation tree) plus the leader's reference track ``p0 + v t``; the
        correction is capped at ``S_i - |v|`` so the formation's velocity is kept exactly.
        """
        st, ids, row_of, out_v, sensor = self._ctx
        v_l = self._flock_v
        if self._flock_ref is None:
            par, depth = self._flock_tree()
            cur = self._localise_tree(depth)
            edge0 = np.zeros(self.n)
            has = self.alive & (par >= 0)
            edge0[has] = np.linalg.norm(cur[has] - cur[par[has]], axis=1)
            self._flock_ref = {"depth": depth, "parent": par, "offset": cur - self.g_leader,
                               "p_ref": self.g_leader.copy(), "paused": False, "edge0": edge0}
            self.events.append((self._steps, "flocking"))
        fr = self._flock_ref
        cur = self._localise_tree(fr["depth"])
        goal = fr["p_ref"] + fr["offset"][ids]
        gap = goal - cur[ids]
        s = st["self"][:, SELF.max_speed].astype(np.float64)
        # Formation-tree edge lengths, from the positions just localised (measured vectors).
        par = fr["parent"][ids]
        has = par >= 0
        edge = np.zeros(len(ids))
        edge[has] = np.linalg.norm(cur[ids[has]] - cur[par[has]], axis=1)
        # An edge is stretched near r_sc - flock_slack; repaired once back below the larger of
        # r_sc - 2 flock_slack and its length at the start plus sigma.
        relaxed = np.maximum(self.r_sc - 2.0 * self.flock_slack, fr["edge0"][ids] + self.sigma)
        if fr["paused"]:
            fr["paused"] = bool(np.any(edge > relaxed))
        else:
            fr["paused"] = bool(np.any(edge > self.r_sc - self.flock_slack))
        if fr["paused"]:
            self._repair_flock(fr, cur, relaxed, s)
        else:
            err = gap * (self.flock_gain / self.dt)
            room = np.maximum(s - np.linalg.norm(v_l), 0.0)
            emag = np.linalg.norm(err, axis=1)
            err *= np.where(emag > room, room / np.maximum(emag, 1e-300), 1.0)[:, None]
            out_v[:] = v_l[None, :] + err
            fr["p_ref"] = fr["p_ref"] + v_l * self.dt
        self.gk[ids] = cur[ids] + out_v * self.dt  # dead-reckoned until measured again
        return 1.0

    def _repair_flock(self, fr: dict, cur: np.ndarray, relaxed: np.ndarray, s: np.ndarray) -> None:
        """Pause of the flock: restore stretched formation edges, top-down.

        The leader stands still. Level by level, an AR whose edge to its parent is (or,
        after the parent's move this step, would be) longer than ``relaxed`` heads for its
        place next to where its parent will be; every other AR commands zero velocity, so
        no process noise acts on it.
        """
        st, ids, row_of, out_v, _ = self._ctx
        disp = np.zeros((self.n, 3))
        lim = np.zeros(self.n)
        lim[ids] = relaxed
        smax = np.zeros(self.n)
        smax[ids] = s
        par = fr["parent"]
        depth = fr["depth"]
        for d in range(1, int(depth.max(initial=0)) + 1):
            sel = np.flatnonzero(self.alive & (depth == d))
            if len(sel) == 0:
                continue
            p = par[sel]
            there = cur[p] + disp[p]
            move = np.linalg.norm(cur[sel] - there, axis=1) > lim[sel]
            sel, p, there = sel[move], p[move], there[move]
            if len(sel):
                place = there + fr["offset"][sel] - fr["offset"][p]
                disp[sel] = speed_limited(place - cur[sel], self.dt, smax[sel]) * self.dt
        out_v[:] = disp[ids] / self.dt

    def _relocalise_all(self) -> None:
        """After flocking: every AR re-localises top-down from its measured vectors."""
        self._relocalise = False
        _, depth = self._flock_tree()
        cur = self._localise_tree(depth)
        self.gk[self.alive] = cur[self.alive]
