"""A policy-agnostic metrics recorder for :class:`swarm_env.SwarmEnv` (issue 3, section 2).

:class:`MetricsRecorder` wraps the ParallelEnv and records, at reset and after
every step, what the episode metrics of :mod:`swarm_env.metrics` need. It reads
the env's team ``infos`` and, for what no AR observes (positions, path length),
the simulator state of ``env.unwrapped.view``: metrics are the experimenter's
view, not a policy's, so this is allowed here and nowhere in ``policies/``.

Per step it costs O(N) numpy work on the N AR slots; coverage comes from the
env's own cached estimate (``infos["coverage"]``, recomputed by the env only
when the sensing ARs change). If the env was configured with fewer than
``min_coverage_samples`` points, the recorder keeps its own fixed scrambled-Sobol
sample of that size, also recomputed only when the sensing ARs change.

A scenario's timeline event applied once a formation is complete
(``SwarmView.events`` records with a ``phase``: :mod:`swarm_env.scenario`), and
a world event made through the recorder (:meth:`MetricsRecorder.set_shape`,
:meth:`destroy`, :meth:`add_agents`, forwarded to the env), start a new
*phase*: completion, rendezvous and ARs moved are also reported per phase, so
a shape change (Section 6.1.2) or a failure followed by Algorithm 3 (Section 5)
is scored shape by shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

from .. import metrics
from ..engine.core import FLOCK
from ._view import view_of
from .vehicle_metrics import VehicleTally

__all__ = ["MetricsRecorder"]

_LEADER = 0


@dataclass
class _Phase:
    """Bookkeeping of one phase: from reset or a world event to the next event."""

    label: str
    start: int  # index of the phase's first record in the series
    t_start: float
    moved: np.ndarray  # (n_slots,) bool: maneuvered since the phase started
    moved_after_rdv: np.ndarray  # (n_slots,) bool: maneuvered after this phase's rendezvous
    rdv_index: int | None = None
    path_at_rdv: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


class MetricsRecorder(BaseParallelWrapper):
    """Record coverage, connectivity, completion, rendezvous and motion per episode.

    Works for any policy: it only watches ``reset``/``step``. When the episode
    ends (every agent terminated or truncated) it adds the summary dict of
    :meth:`summary` to each agent's info as ``infos[agent]["episode"]``;
    :meth:`summary` can also be called at any time (e.g. when the caller stops
    an episode with ``terminate_on_cover=False`` itself).

    Parameters
    ----------
    env : SwarmEnv (or a wrapper of one)
    record_positions : bool
        Keep the positions of every AR slot (float32) for plotting paths.
    positions_every : int
        Record positions every this many steps (>= 1); reset and the last step
        recorded are always kept by :meth:`positions`.
    coverage_target : float, optional
        Coverage needed for completion; default ``env.config.coverage_target``.
    rendezvous_eps : float, optional
        epsilon of Eq. (7); default ``env.config.rendezvous_eps``.
    min_coverage_samples : int
        The coverage estimate uses at least this many interior points.

    Summary keys
    ------------
    ``steps``, ``t_end_s``, ``coverage``, ``coverage_stderr``, ``coverage_samples``,
    ``max_coverage``, ``connected_all_steps``, ``min_connected_fraction``,
    ``steps_disconnected``, ``first_disconnected_t_s``, ``completion_time_s``,
    ``rendezvous_time_s``, ``ars_moved``, ``ars_moved_total``, ``ars_deployed``,
    ``n_alive``, ``total_path_m``, ``max_path_m``, ``rendezvous_path_m``,
    ``collisions`` (moves refused by an obstacle), ``ar_collisions``, ``ars_collided``,
    ``min_separation_m``, ``tracking_error_mean_mps``, ``tracking_error_max_mps``,
    ``energy_mps`` (contacts between ARs, command tracking and thrust:
    :mod:`swarm_env.wrappers.vehicle_metrics`), ``terminated``, ``truncated``,
    ``phases`` (list of per-phase dicts).

    ``ars_moved`` counts the ARs that maneuvered to form the shape (Algorithms
    1 and 3): in each phase, after that phase's rendezvous (Eq. 7 first held),
    or since the phase started if it never rendezvoused, those that moved in a
    step in which the leader stood still and sent no flock message, while at
    least ``away = max(rendezvous_eps, r_sc / 2)`` from the leader -- and, for
    an AR of the gathered swarm (one that has come within ``away`` of the
    leader) once the leader has moved, at least ``away`` farther out than the
    nearest it has been to the leader since the leader last moved; joining the gathered swarm clears what
    the AR did before (it was gathering). So neither the leader's approach to a
    shape it starts outside of (the others follow, some of them more than
    ``away`` behind under noise), nor their settling back when it stops, nor
    a rendezvous, nor flocking counts; every placement of Algorithm 1 is about
    r_sc from the nearest sensing AR, the leader included, so an AR sent from
    the gathered swarm passes ``away`` on its way. This is what
    the paper counts ("66 ARs maneuver for covering the shape, while (100 - 66)
    ARs are located at the leader"). ``ars_moved_total`` counts every AR that
    ever moved (rendezvous, approach and flocking included), ``ars_deployed``
    the ARs sensing at the end.
    """

    def __init__(self, env: Any, record_positions: bool = False, positions_every: int = 1,
                 coverage_target: float | None = None, rendezvous_eps: float | None = None,
                 min_coverage_samples: int = 20_000):
        super().__init__(env)
        self.view = base = view_of(env, "MetricsRecorder")
        if not isinstance(record_positions, (bool, np.bool_)):
            raise TypeError(f"record_positions must be True or False, got {record_positions!r}")
        if int(positions_every) != positions_every or positions_every < 1:
            raise ValueError(f"positions_every={positions_every!r} is invalid: allowed an integer >= 1")
        cfg = base.config
        target = cfg.coverage_target if coverage_target is None else coverage_target
        if not (0.0 < target <= 1.0):
            raise ValueError(f"coverage_target={target!r} is invalid: allowed a number in (0, 1]")
        eps = cfg.rendezvous_eps if rendezvous_eps is None else rendezvous_eps
        if not (np.isfinite(eps) and eps > 0):
            raise ValueError(f"rendezvous_eps={eps!r} is invalid: allowed a finite number > 0")
        if int(min_coverage_samples) != min_coverage_samples or min_coverage_samples < 1:
            raise ValueError(f"min_coverage_samples={min_coverage_samples!r} is invalid: allowed an "
                             "integer >= 1")
        self.record_positions = bool(record_positions)
        self.positions_every = int(positions_every)
        self.coverage_target = float(target)
        self.rendezvous_eps = float(eps)
        self.min_coverage_samples = int(min_coverage_samples)
        self._own_coverage = cfg.coverage_samples < self.min_coverage_samples
        self._recorded = False
        self.last_info: dict | None = None  # the team info of the last reset or step
        base.add_pre_event_hook(self._before_event)
        self._clear()

    # ------------------------------------------------------------- the API
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._clear()
        self._seed = seed
        n = self.view.n_slots
        self._phases = [_Phase("initial", 0, float(self.view.t), np.zeros(n, bool),
                               np.zeros(n, bool))]
        # For ars_moved: joined the gathered swarm; nearest to the leader since it last moved.
        self._gathered = np.zeros(n, dtype=bool)
        self._near = np.full(n, np.inf)
        self._leader_moved = False
        self._forming(np.zeros(n, dtype=bool))  # who starts gathered
        self._vehicle.reset(self.view)
        self.last_info = self._team_info(infos)
        self._record(self.last_info, moving=np.zeros(n, dtype=bool))
        return obs, infos

    def step(self, actions: dict):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        info = self.last_info = self._team_info(infos)
        if not self._recorded:
            moving = self._moving()
            self._record(info, moving, self._forming(moving))
        self._recorded = False
        # A scenario's timeline event applied once the formation was complete
        # (a shape change, failures, additions) starts the next phase.
        for ev in self.view.events:
            if "phase" in ev:
                extra = {k: ev[k] for k in ("destroyed", "failure_partitioned", "added") if k in ev}
                self._begin_phase(ev["phase"], **extra)
        self._terminated = any(terminations.values()) and all(terminations.values())
        self._truncated = any(truncations.values()) and all(truncations.values())
        if not self.env.agents or all(terminations[a] or truncations[a] for a in terminations):
            summary = self.summary()
            ep_info = {**info, "episode": summary}
            infos = {a: ep_info for a in infos}
        return obs, rewards, terminations, truncations, infos

    def _moving(self) -> np.ndarray:
        w = self.view
        # world.velocity is the velocity applied this step (held-station and dead ARs: 0).
        v = w.velocity
        return w.alive & (np.einsum("ij,ij->i", v, v) > 0.0)

    def _before_event(self, info: dict) -> None:
        # The step is scored on the world that formed, before the timeline's
        # event (a shape change, failures) changes it within the same step.
        if self._phases:
            moving = self._moving()
            self._record(info, moving, self._forming(moving))
            self._recorded = True

    # ------------------------------------------------------- world events
    def set_shape(self, shape: Any, **phase_info: Any) -> None:
        """Forward :meth:`SwarmEnv.set_shape` and start a ``"shape"`` phase.

        ``phase_info`` (JSON-ready values) is copied into the phase's summary.
        """
        self.env.set_shape(shape)
        self._begin_phase("shape", **phase_info)

    def destroy(self, agents, **phase_info: Any) -> None:
        """Forward :meth:`SwarmEnv.destroy` and start a ``"failure"`` phase."""
        agents = list(agents)
        self.env.destroy(agents)
        self._begin_phase("failure", destroyed=len(agents), **phase_info)

    def add_agents(self, m: int, **phase_info: Any) -> list[str]:
        """Forward :meth:`SwarmEnv.add_agents` and start an ``"add"`` phase."""
        names = self.env.add_agents(m)
        self._begin_phase("add", added=len(names), **phase_info)
        return names

    def begin_phase(self, label: str, **extra: Any) -> None:
        """Start a new phase after an event made outside the recorder."""
        self._begin_phase(str(label), **extra)

    # ------------------------------------------------------------ results
    def series(self) -> dict[str, np.ndarray]:
        """Per-record arrays (index 0 is the reset), one entry per record.

        Keys: ``t`` (s), ``coverage``, ``coverage_stderr``, ``connected``,
        ``connected_fraction``, ``n_frontier``, ``n_shape_pts``, ``n_alive``,
        ``n_sensing``, ``n_moving`` (ARs with a nonzero velocity in that step) and
        ``max_dist_leader`` (left side of Eq. 7; NaN once the phase has rendezvoused).
        """
        s = self._s
        return {
            "t": np.asarray(s["t"], dtype=np.float64),
            "coverage": np.asarray(s["coverage"], dtype=np.float64),
            "coverage_stderr": np.asarray(s["coverage_stderr"], dtype=np.float64),
            "connected": np.asarray(s["connected"], dtype=bool),
            "connected_fraction": np.asarray(s["connected_fraction"], dtype=np.float64),
            "n_frontier": np.asarray(s["n_frontier"], dtype=np.int64),
            "n_shape_pts": np.asarray(s["n_shape_pts"], dtype=np.int64),
            "n_alive": np.asarray(s["n_alive"], dtype=np.int64),
            "n_sensing": np.asarray(s["n_sensing"], dtype=np.int64),
            "n_moving": np.asarray(s["n_moving"], dtype=np.int64),
            "max_dist_leader": np.asarray(s["max_dist_leader"], dtype=np.float64),
        }

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Recorded positions.

        Returns
        -------
        index : (R,) int
            Record index (into :meth:`series`) of each snapshot.
        pos : (R, n_slots, 3) float32
            Positions of every AR slot (dead ones stay where they died).
        """
        if not self.record_positions:
            raise RuntimeError("positions were not recorded: pass record_positions=True")
        idx = list(self._pos_index)
        pos = list(self._pos)
        last = len(self._s["t"]) - 1
        if idx and idx[-1] != last:
            idx.append(last)
            pos.append(self.view.pos.astype(np.float32))
        if not pos:
            return np.zeros(0, dtype=np.int64), np.zeros((0, self.view.n_slots, 3), np.float32)
        return np.asarray(idx, dtype=np.int64), np.stack(pos)

    @property
    def phases(self) -> list[dict]:
        """Per-phase bookkeeping: label, start index, rendezvous index, moved masks."""
        return [{"label": p.label, "start": p.start, "rdv_index": p.rdv_index,
                 "moved": self._phase_moved(p).copy(), **p.extra} for p in self._phases]

    def summary(self) -> dict:
        """The episode summary so far (see the class docstring for the keys)."""
        if not self._phases:
            raise RuntimeError("summary() called before reset()")
        s = self.series()
        base = w = self.view
        conn = metrics.connectivity_summary(s["connected"], s["connected_fraction"])
        first_bad = conn["first_disconnected_step"]
        phases = [self._phase_summary(k, s) for k in range(len(self._phases))]
        ever = np.zeros(base.n_slots, dtype=bool)
        for p in self._phases:
            ever |= self._phase_moved(p)
        first = self._phases[0]
        if len(phases) == 1:
            completion = phases[0]["completion_time_s"]
        else:
            # Every phase must be covered in turn; the episode is done when the last one is.
            done = all(p["completion_time_s"] is not None for p in phases)
            completion = phases[-1]["completion_time_s"] if done else None
        paths = metrics.path_length_stats(w.path_length, w.moved)
        return {
            "steps": int(base.step_count),
            "t_end_s": float(base.t),
            "coverage": float(s["coverage"][-1]),
            "coverage_stderr": float(s["coverage_stderr"][-1]),
            "coverage_samples": int(self._n_cov_samples),
            "max_coverage": float(s["coverage"].max()),
            "connected_all_steps": conn["connected_all_steps"],
            "min_connected_fraction": conn["min_connected_fraction"],
            "steps_disconnected": conn["steps_disconnected"],
            "first_disconnected_t_s": None if first_bad is None else float(s["t"][first_bad]),
            "completion_time_s": completion,
            "rendezvous_time_s": (None if first.rdv_index is None
                                  else float(s["t"][first.rdv_index])),
            "ars_moved": int(ever.sum()),
            "ars_moved_total": int(w.moved.sum()),
            "ars_deployed": int(s["n_sensing"][-1]),
            "n_alive": int(s["n_alive"][-1]),
            "total_path_m": paths["total_path_m"],
            "max_path_m": paths["max_path_m"],
            "rendezvous_path_m": (None if first.path_at_rdv is None
                                  else float(first.path_at_rdv.sum())),
            "collisions": int(self._collisions),
            **self._vehicle.summary(),
            "terminated": bool(self._terminated),
            "truncated": bool(self._truncated),
            "phases": phases,
        }

    # ----------------------------------------------------------- internals
    def _clear(self) -> None:
        keys = ("t", "coverage", "coverage_stderr", "connected", "connected_fraction", "n_frontier",
                "n_shape_pts", "n_alive", "n_sensing", "n_moving", "max_dist_leader")
        self._s: dict[str, list] = {k: [] for k in keys}
        self._phases: list[_Phase] = []
        self._pos: list[np.ndarray] = []
        self._pos_index: list[int] = []
        self._collisions = 0
        self._vehicle = VehicleTally()
        self._terminated = self._truncated = False
        self._cov_key: tuple | None = None
        self._cov_shape = None
        self._cov_samples: np.ndarray | None = None
        self._cov_value = (0.0, 0.0)
        self._n_cov_samples = 0
        self._seed: int | None = None

    def _forming(self, moving: np.ndarray) -> np.ndarray:
        """(n_slots,) bool: the ARs of ``moving`` whose move this step counts as formation.

        See ``ars_moved`` in the class docstring. Keeps, per slot, whether
        the AR has joined the gathered swarm and the nearest it has been to the
        leader since the leader last moved (O(N) per step).
        """
        base = w = self.view
        d = w.pos - w.pos[_LEADER]
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        away = max(self.rendezvous_eps, 0.5 * base.r_sc)
        leader_moving = bool(np.any(w.velocity[_LEADER] != 0.0))
        if leader_moving:
            # The gathered swarm follows a moving leader: measure from here on.
            self._near[:] = dist
            self._leader_moved = True
        forming = np.zeros_like(moving)
        if moving.any() and not leader_moving and base.broadcast[3] <= FLOCK:
            # Only after a leader's move can a gathered AR trail it by more than away.
            out = ~self._gathered | (dist >= self._near + away) if self._leader_moved else True
            forming = moving & (dist >= away) & out
        joined = w.alive & (dist < away) & ~self._gathered
        self._gathered |= joined
        # What an AR did before it joined the gathered swarm was gathering, not forming.
        self._joined = joined
        np.minimum(self._near, dist, out=self._near)
        return forming

    @staticmethod
    def _team_info(infos: dict) -> dict:
        if not infos:
            raise RuntimeError("the env returned no infos: MetricsRecorder needs the team info")
        return next(iter(infos.values()))

    def _coverage(self, info: dict) -> tuple[float, float]:
        base = self.view
        if not self._own_coverage:
            self._n_cov_samples = len(base.coverage_samples)
            return float(info["coverage"]), float(info["coverage_stderr"])
        if self._cov_shape is not base.shape:
            from ..geometry import sample_interior

            self._cov_shape = base.shape
            rng = np.random.default_rng(None if self._seed is None else [self._seed, 0x5EED])
            self._cov_samples = sample_interior(base.shape, self.min_coverage_samples, rng)
            self._n_cov_samples = len(self._cov_samples)
            self._cov_key = None
        w = base
        sensing = np.flatnonzero(w.sensing & w.alive)
        centers = w.pos[sensing]
        key = (sensing.tobytes(), centers.tobytes())
        if key != self._cov_key:
            self._cov_key = key
            est = metrics.coverage_fraction(self._cov_samples, centers, base.r_sc)
            self._cov_value = (est.fraction, est.stderr)
        return self._cov_value

    def _record(self, info: dict, moving: np.ndarray, forming: np.ndarray | None = None) -> None:
        """Append one record; ``moving`` (n_slots,) moved this step, ``forming`` of them formation."""
        s = self._s
        w = self.view
        k = len(s["t"])
        cov, err = self._coverage(info)
        p = self._phases[-1]
        # Eq. (7) is only watched until this phase's rendezvous (NaN afterwards): O(N) saved per step.
        if p.rdv_index is None:
            d = w.pos[w.alive] - w.pos[_LEADER]
            dmax = float(np.sqrt((d * d).sum(axis=1).max())) if w.alive[_LEADER] else float("inf")
        else:
            dmax = float("nan")
        s["t"].append(float(info["t"]))
        s["coverage"].append(cov)
        s["coverage_stderr"].append(err)
        s["connected"].append(bool(info["connected"]))
        s["connected_fraction"].append(float(info["connected_fraction"]))
        s["n_frontier"].append(int(info["n_frontier"]))
        s["n_shape_pts"].append(int(info["n_shape_pts"]))
        s["n_alive"].append(int(info["n_alive"]))
        s["n_sensing"].append(int(info["n_sensing"]))
        s["n_moving"].append(int(moving.sum()))
        s["max_dist_leader"].append(dmax)
        self._collisions += int(info.get("collisions", 0))
        if k:
            self._vehicle.record(w)
        if forming is None:
            forming = moving
        else:
            p.moved[self._joined] = False
            p.moved_after_rdv[self._joined] = False
        p.moved |= forming
        # Moves made in the step that achieved rendezvous belong to the rendezvous.
        if p.rdv_index is not None:
            p.moved_after_rdv |= forming
        elif dmax < self.rendezvous_eps:
            p.rdv_index = k
            p.path_at_rdv = w.path_length.copy()
        if self.record_positions and (k % self.positions_every == 0):
            self._pos_index.append(k)
            self._pos.append(w.pos.astype(np.float32))

    def _begin_phase(self, label: str, **extra: Any) -> None:
        if not self._phases:
            raise RuntimeError("world events need an episode: call reset() first")
        n = self.view.n_slots
        self._phases.append(_Phase(label, len(self._s["t"]), float(self.view.t),
                                   np.zeros(n, bool), np.zeros(n, bool), extra=dict(extra)))

    @staticmethod
    def _phase_moved(p: _Phase) -> np.ndarray:
        return p.moved_after_rdv if p.rdv_index is not None else p.moved

    def _phase_summary(self, k: int, s: dict[str, np.ndarray]) -> dict:
        p = self._phases[k]
        end = self._phases[k + 1].start if k + 1 < len(self._phases) else len(s["t"])
        sl = slice(p.start, end)
        t = s["t"][sl]
        if len(t) == 0:
            # An event right after another: the phase has no record of its own.
            return {"label": p.label, "t_start_s": p.t_start, "steps": 0, "completion_time_s": None,
                    "duration_s": None, "rendezvous_time_s": None, "ars_moved": 0,
                    "coverage": None, "connected_all_steps": True, "min_connected_fraction": None,
                    **p.extra}
        # No n_shape_pts condition: coverage >= target already rules out the
        # empty formation, and a shape inside the leader's ball has no shapePt at all.
        done = metrics.completion_time(t, s["n_frontier"][sl], s["coverage"][sl],
                                       self.coverage_target)
        conn = metrics.connectivity_summary(s["connected"][sl], s["connected_fraction"][sl])
        if done is not None:
            at = p.start + int(np.flatnonzero(t == done)[0])
            cov = float(s["coverage"][at])
        else:
            cov = float(s["coverage"][end - 1])
        return {
            "label": p.label,
            "t_start_s": p.t_start,
            "steps": int(len(t)),
            "completion_time_s": done,
            "duration_s": None if done is None else done - p.t_start,
            "rendezvous_time_s": None if p.rdv_index is None else float(s["t"][p.rdv_index]),
            "ars_moved": int(self._phase_moved(p).sum()),
            "coverage": cov,
            "connected_all_steps": conn["connected_all_steps"],
            "min_connected_fraction": conn["min_connected_fraction"],
            **p.extra,
        }
