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

Contacts cost O(N^2) per record (a compiled loop, about 5 us at N = 100).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _kernels as _k

__all__ = ["VehicleTally"]


class VehicleTally:
    """Running contact, tracking and energy sums of one episode (see the module docstring)."""

    def reset(self, view: Any) -> None:
        """Start counting at the state of ``view`` (after a reset)."""
        n = view.n_slots
        self._reach = 2.0 * float(view.config.body_radius)
        self._pairs: set[tuple[int, int]] = set()
        self.collisions = 0
        self.collided = np.zeros(n, dtype=bool)
        self.min_separation = np.inf
        self.track_sum = 0.0
        self.track_max = 0.0
        self.track_count = 0
        self.energy = 0.0
        self._prev_v = np.zeros((n, 3))
        self.series_min_sep: list[float] = []
        self.series_contacts: list[int] = []
        self._contacts(view)

    def _contacts(self, view: Any) -> None:
        pairs, min_sep = _k.contacts(np.ascontiguousarray(view.pos), np.ascontiguousarray(view.alive),
                                     self._reach)
        now = set(map(tuple, pairs.tolist()))
        self.collisions += len(now - self._pairs)
        self._pairs = now
        if len(pairs):
            self.collided[pairs.ravel()] = True
        self.min_separation = min(self.min_separation, float(min_sep))
        self.series_min_sep.append(float(min_sep))
        self.series_contacts.append(len(now))

    def record(self, view: Any) -> None:
        """Add the step just taken."""
        self._contacts(view)
        alive = view.alive
        v = view.velocity
        thrust = view.thrust
        if thrust is None:  # Eq. (10): the velocity jumps to the command
            dv = (v - self._prev_v)[alive]
            self.energy += float(np.sqrt(np.einsum("ij,ij->i", dv, dv)).sum())
        else:
            a = thrust[alive]
            self.energy += float(np.sqrt(np.einsum("ij,ij->i", a, a)).sum()) * float(view.config.dt)
        self._prev_v = np.where(alive[:, None], v, 0.0)
        err = (v - view.command)[alive]
        e = np.sqrt(np.einsum("ij,ij->i", err, err))
        if len(e):
            self.track_sum += float(e.sum())
            self.track_max = max(self.track_max, float(e.max()))
            self.track_count += len(e)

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
