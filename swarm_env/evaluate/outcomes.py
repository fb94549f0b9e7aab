"""How an evaluation episode ends: the outcome set, the reach bound and the end rule.

Every record of :func:`~swarm_env.evaluate.run_episode` has one ``outcome``,
from :data:`OUTCOMES` (the one place the set is defined):

``"formed"``
    The coverage target (``coverage_target``, 0.99 by default) was met: the
    episode's reported ``coverage`` is at least the target, and either no
    frontierPt was left in the timeline's last phase (the env terminated,
    Theorem 1) or the end rule found the target held (``ended_by="held"``).
``"incomplete"``
    No frontierPt was left (the env terminated) but the coverage is below the
    target: the senseSphere's points missed part of the shape, or the network
    never reached a part of it (a shape in pieces).
``"unreachable"``
    :func:`reach_bound` proves that no connected swarm of the ARs available
    can meet the coverage target on the shape; decided at reset and after
    every timeline event, before any step is spent on it (the record's
    ``unreachable`` says which bound).
``"stalled"``
    The end rule found no progress for :attr:`EndRule.window_s` simulated
    seconds with the coverage below the target (or with a phase of the
    timeline that never started).
``"terminated"``
    Every AR was destroyed.
``"truncated"``
    The env's ``max_steps`` came first.
``"running"``
    The caller's loop stopped before the episode ended.

The end rule (:class:`EndRule`) is what lets a controller that leaves a
frontierPt or two -- a learned one -- end an episode. *Progress* is a timeline
event, a change in the number of alive ARs, or, within the current phase, a
new best coverage (by at least ``min_gain``) or a new most sensing ARs. Each
is a step of a bounded quantity (coverage <= 1, sensing ARs <= slots, finitely
many events and failures), so progress cannot go on for ever: ARs that only
move (a Lloyd-style controller adjusting its cells) or switch sensors off and
on again make none. After ``window_s`` seconds without progress the episode
ends: ``"formed"`` (``ended_by="held"``) if the coverage is at the target and
the timeline has nothing left to apply, otherwise ``"stalled"``. A swarm with
no frontierPt that waits for a timed event is not stalled. The default window
(3,000 s) is 2.7 times the longest gap without progress of the paper's
controller on the paper's scenarios (1,091 s, the recall after shape-change's
first change; the benchmarks page), so the paper table's records do not
change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from swarm_env.metrics import COVER_TOL
from swarm_env.scenario import formed

__all__ = ["OUTCOMES", "NOT_FORMED", "DEFAULT_END_RULE", "EndRule", "Progress", "reach_bound",
           "swarm_reach", "final_outcome"]

OUTCOMES: tuple[str, ...] = ("formed", "incomplete", "unreachable", "stalled", "terminated",
                             "truncated", "running")
# The outcomes of an episode that ended without meeting the coverage target by a rule of its own.
NOT_FORMED: tuple[str, ...] = ("incomplete", "unreachable", "stalled", "terminated")

# The sampling allowance of the volume bound: the coverage estimate is a fraction of
# quasi-random interior points, which may read a little above the true volume fraction.
VOLUME_ALLOWANCE = 0.9


@dataclass(frozen=True)
class EndRule:
    """When an evaluation episode without progress ends (see the module docstring).

    Attributes
    ----------
    window_s : float
        Simulated seconds without progress after which the episode ends; > 0.
    min_gain : float
        A new best coverage counts as progress only if it beats the best at the
        last progress by at least this fraction; >= 0.
    """

    window_s: float = 3000.0
    min_gain: float = 1e-3

    def __post_init__(self) -> None:
        if not (isinstance(self.window_s, (int, float)) and math.isfinite(self.window_s)
                and self.window_s > 0):
            raise ValueError(f"window_s={self.window_s!r} is invalid: allowed a finite number > 0")
        if not (isinstance(self.min_gain, (int, float)) and math.isfinite(self.min_gain)
                and self.min_gain >= 0):
            raise ValueError(f"min_gain={self.min_gain!r} is invalid: allowed a finite number >= 0")


DEFAULT_END_RULE = EndRule()


class Progress:
    """Watches the team infos of one episode for :class:`EndRule`'s end.

    Parameters
    ----------
    rule : EndRule
    target : float
        The coverage target.
    info : dict
        The team info after the reset.
    """

    def __init__(self, rule: EndRule, target: float, info: dict):
        self.rule, self.target = rule, float(target)
        self.best = float(info["coverage"])  # the phase's best coverage at the last progress
        self.most = int(info["n_sensing"])  # and its most sensing ARs
        self._mark(info)
        self.ended: str | None = None  # "held" or "stalled" once the rule ends the episode

    def _mark(self, info: dict) -> None:
        self.since = float(info["t"])
        self.best = max(self.best, float(info["coverage"]))
        self.most = max(self.most, int(info["n_sensing"]))
        self.alive = info["n_alive"]

    def update(self, info: dict, events_left: int) -> bool:
        """Take one step's team info; True when the end rule ends the episode here.

        ``events_left``: timeline events not applied yet. A swarm with no
        frontierPt left that waits for one is making no progress but is not
        stalled either: the clock restarts.
        """
        if info["n_events"]:
            self.best, self.most = 0.0, 0  # a new phase: its progress counts from nothing
        waiting = events_left > 0 and formed(info)
        if (info["n_events"] or waiting or info["n_alive"] != self.alive
                or info["n_sensing"] > self.most
                or info["coverage"] >= self.best + self.rule.min_gain):
            self._mark(info)
            return False
        if info["t"] - self.since < self.rule.window_s:
            return False
        held = info["coverage"] >= self.target and events_left == 0
        self.ended = "held" if held else "stalled"
        return True


def reach_bound(samples: np.ndarray, volume: float, n_agents: int, r_sc: float,
                target: float) -> str | None:
    """Why no connected swarm of ``n_agents`` ARs can reach ``target`` coverage, or None.

    Two bounds, each sound for a network whose links are shorter than ``r_sc``
    (the paper's formation is one connected network):

    * span: the ARs of a connected network lie within ``(n - 1) r_sc`` of each
      other, so every covered point is within ``D = (n - 1) r_sc + 2 r_sc`` of
      every other. The covered samples then lie in the ball of radius ``D``
      about any one of them: if no sample has ``target`` of the samples within
      ``D`` (two spheres further apart than that), the target is out of reach
      -- exactly, for the coverage estimate on these samples;
    * volume: ``n`` balls cover at most ``n (4/3) pi r_sc^3``; below
      ``0.9 target volume`` (0.9: an allowance for the estimate's sampling
      error) the target is out of reach.

    Parameters
    ----------
    samples : (m, 3) float
        The coverage estimate's interior samples.
    volume : float
        The shape's volume, cubic metres.
    n_agents : int
        ARs that can take part: alive ones and reserves not added yet.
    r_sc : float
    target : float
        Coverage target in (0, 1].

    Returns
    -------
    str or None
        ``"span"`` or ``"volume"`` with the numbers, or None when neither bound excludes it.
    """
    reach = r_sc * (1.0 + COVER_TOL)
    n = int(n_agents)
    ball = n * 4.0 / 3.0 * math.pi * reach ** 3
    if ball < VOLUME_ALLOWANCE * target * volume:
        return (f"volume: {n} balls of r_sc = {r_sc:g} m hold {ball:.4g} m^3, below "
                f"{VOLUME_ALLOWANCE:g} x {target:g} of the shape's {volume:.4g} m^3")
    pts = np.asarray(samples, dtype=np.float64)
    m = len(pts)
    if m == 0 or n < 1:
        return None
    span = (n - 1) * r_sc + 2.0 * reach
    if np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)) <= span:
        return None  # the samples' bounding box fits: the span bound excludes nothing
    need = math.ceil(target * m - 1e-9)
    best = int(np.max(cKDTree(pts).query_ball_point(pts, span, return_length=True)))
    if best < need:
        return (f"span: a connected swarm of {n} ARs covers points at most {span:.4g} m apart, and "
                f"no {target:g} of the shape's samples are that close together (at most "
                f"{best / m:.3f})")
    return None


def swarm_reach(view: Any, target: float) -> str | None:
    """:func:`reach_bound` for a swarm's current shape and the ARs it can still field.

    The ARs that can take part are every slot not destroyed: the alive ones
    and the reserves not added yet (an ``add`` event may bring them).
    """
    cfg = view.config
    n = int(cfg.n_slots - np.count_nonzero(view.destroyed))
    return reach_bound(view.coverage_samples, float(view.shape.volume), n, float(cfg.r_sc), target)


def final_outcome(*, running: bool, truncated: bool, info: dict | None, coverage: float,
                  target: float, ended: str | None, unreachable: str | None) -> str:
    """The record's outcome (one of :data:`OUTCOMES`) from how the episode ended.

    Parameters
    ----------
    running : bool
        ARs are still in the episode (the loop stopped it, or a rule did).
    truncated : bool
        The env's ``max_steps`` ended it.
    info : dict or None
        The last team info.
    coverage : float
        The reported coverage.
    target : float
    ended : {"held", "stalled"} or None
        The end rule's decision (:class:`Progress`).
    unreachable : str or None
        The reach bound's reason, if it ended the episode.
    """
    if unreachable is not None:
        return "unreachable"
    if ended is not None:
        return "formed" if ended == "held" and coverage >= target else "stalled"
    if running:
        return "running"
    if truncated:
        return "truncated"
    if info is not None and formed(info):
        return "formed" if coverage >= target else "incomplete"
    return "terminated"
