"""Contacts between ARs, command tracking and energy, for any policy under any ``dynamics``.

:class:`VehicleTally` is fed the swarm's view after the reset and after every
step (:class:`~swarm_env.wrappers.metrics.MetricsRecorder` does it) and sums:

- contacts: two alive ARs whose centres are closer than ``2 body_radius``
  touch; a *collision* is a pair that starts touching (a pair touching at
  reset counts once), ``ars_collided`` the ARs ever in one, ``min_separation_m``
  the smallest centre distance of two alive ARs over the episode;
- tracking: ``||velocity - command||`` of every alive AR per step, m/s
  (0 under Eq. 10, where an AR moves by its command);
- energy: the integral of the thrust acceleration's norm, summed over the
  ARs, m/s (delta-v). Under Eq. (10) a velocity changes at once, so a step's
  thrust is ``||V(k) - V(k-1)||``: the limit of the double integrator's as
  ``max_accel`` grows.

Contacts cost O(N^2) per record (a compiled loop, a few microseconds at N = 100).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _kernels as _k

__all__ = ["VehicleTally", "contact_update"]


def contact_update(pos: np.ndarray, alive: np.ndarray, reach: float, prev_keys: np.ndarray,
                   collided: np.ndarray) -> tuple[np.ndarray, int, float]:
    """The pairs of alive ARs closer than ``reach`` (two body radii) now, against those before.

    Parameters
    ----------
    pos : (n, 3) float64
    alive : (n,) bool
    reach : float
        Centre distance below which two ARs touch.
    prev_keys : (q,) int64, increasing
        The touching pairs of the last call, as keys ``i n + j`` (``i < j``).
    collided : (n,) bool, in/out
        Set for every AR of a touching pair.

    Returns
    -------
    keys : (p,) int64, increasing
        The touching pairs now, as keys ``i n + j``.
    n_new : int
        Pairs of ``keys`` not in ``prev_keys``: contacts that started.
    min_sep : float
        Smallest centre distance between two alive ARs (inf with fewer than two).
    """
    idx = np.flatnonzero(alive)
    ids = idx[np.argsort(pos[idx, 0], kind="stable")]
    keys, min_sep = _k.contact_sweep(pos, ids, float(reach), collided)
    keys = np.sort(keys)
    n_new = int(len(keys) - np.count_nonzero(np.isin(keys, prev_keys, assume_unique=True)))
    return keys, n_new, float(min_sep)


class VehicleTally:
    """Running contact, tracking and energy sums of one episode (see the module docstring)."""

    def reset(self, view: Any) -> None:
        """Start counting at the state of ``view`` (after a reset)."""
        n = view.n_slots
        self._reach = 2.0 * float(view.config.body_radius)
        self._dt = float(view.config.dt)
        self._keys = np.zeros(0, dtype=np.int64)
        self.collisions = 0
        self.collided = np.zeros(n, dtype=bool)
        self.min_separation = np.inf
        self.track_sum = 0.0
        self.track_max = 0.0
        self.track_count = 0
        self.energy = 0.0
        self._prev_v = np.zeros((n, 3))
        # (Read-only, as the view's thrust is: one signature, one compilation of the kernel.)
        self._no_thrust = np.zeros((0, 3))
        self._no_thrust.setflags(write=False)
        self._last: tuple | None = None
        self._contacts(view)

    def _contacts(self, view: Any) -> None:
        pos, alive = view.pos, view.alive
        # The world replaces its position array when an AR moves: the same array (held here, so
        # it cannot be freed and its memory reused) and alive set, the same contacts.
        key = (pos.base if pos.base is not None else pos, alive.tobytes())
        if self._last is not None and key[0] is self._last[0] and key[1] == self._last[1]:
            return
        self._last = key
        self._keys, started, min_sep = contact_update(pos, alive, self._reach, self._keys,
                                                      self.collided)
        self.collisions += started
        self.min_separation = min(self.min_separation, min_sep)

    def record(self, view: Any) -> None:
        """Add the step just taken."""
        self._contacts(view)
        thrust = view.thrust
        energy, track_sum, track_max, count = _k.motion_tally(
            view.velocity, view.command, self._no_thrust if thrust is None else thrust, view.alive,
            self._prev_v, self._dt, thrust is not None)
        self.energy += energy
        self.track_sum += track_sum
        self.track_max = max(self.track_max, track_max)
        self.track_count += count

    def summary(self) -> dict:
        """The episode's numbers (JSON-ready)."""
        return {
            "ar_collisions": int(self.collisions),
            "ars_collided": int(self.collided.sum()),
            "min_separation_m": None if not np.isfinite(self.min_separation) else self.min_separation,
            "tracking_error_mean_mps": self.track_sum / self.track_count if self.track_count else 0.0,
            "tracking_error_max_mps": self.track_max,
            "energy_mps": self.energy,
        }
