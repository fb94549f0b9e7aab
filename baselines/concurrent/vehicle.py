"""``concurrent-vehicle``: :class:`ConcurrentPolicy` with link lengths shortened for vehicles.

Under Eq. (10) an AR is where it was commanded to be one sample time later;
a vehicle (``dynamics="double-integrator"`` or ``"mujoco"``) lags its
command while it speeds up and overshoots it while it brakes. The smallest
change that keeps ``concurrent``'s link rules sound is to shorten every link
it plans with (``r_place``, so ``r_link``, ``r_route``, ``r_hold``, and a
train's ``r_follow``) by how far a vehicle can be from its commanded path:

    margin = S^2 / (2 a) + S dt

(the braking distance at the top speed ``S`` under the thrust ``a`` available
along one axis, plus one sample time at ``S``: the command it could not follow
yet). ``a`` is ``max_accel``, or ``max_accel / sqrt(3)`` under MuJoCo, whose
thrust is clamped per axis. Under Eq. (10) the margin is 0 and the policy is
``concurrent`` itself; with ``max_accel = inf`` the double integrator is Eq. (10)
and the margin is 0 too.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .policy import ConcurrentPolicy
from .state import Ranges

__all__ = ["VehicleConcurrentPolicy", "vehicle_margin"]


def vehicle_margin(cfg: Any) -> float:
    """Metres to take off every planned link for the vehicles of ``cfg`` (module docstring)."""
    if cfg.dynamics == "kinematic" or cfg.max_accel == math.inf:
        return 0.0
    accel = cfg.max_accel / math.sqrt(3.0) if cfg.dynamics == "mujoco" else cfg.max_accel
    if accel <= 0.0:
        raise ValueError(f"max_accel={cfg.max_accel!r}: concurrent-vehicle needs vehicles that can "
                         "brake (max_accel > 0)")
    speed = max(cfg.max_speeds())
    return speed * speed / (2.0 * accel) + speed * cfg.dt


class VehicleConcurrentPolicy(ConcurrentPolicy):
    """:class:`ConcurrentPolicy` planning with links shorter by :func:`vehicle_margin`."""

    name = "concurrent-vehicle"

    def _ranges(self, cfg: Any) -> Ranges:
        rg = super()._ranges(cfg)
        m = vehicle_margin(cfg)
        if m == 0.0:
            return rg
        r_place = rg.r_place - m
        if not r_place - rg.tol > 0.5 * rg.r:
            raise ValueError(f"concurrent-vehicle: the vehicles' margin of {m:.3g} m leaves links of "
                             f"{r_place:.3g} m, allowed > r_sc / 2 + arrive_tol: raise max_accel or "
                             "lower max_speed")
        r_link = r_place + rg.tol
        return dataclasses.replace(rg, r_place=r_place, r_link=r_link, r_route=2.0 * (r_place - rg.tol),
                                   r_hold=0.5 * (r_link + rg.r),
                                   r_follow=max(rg.r_follow - m, 0.5 * rg.r))
