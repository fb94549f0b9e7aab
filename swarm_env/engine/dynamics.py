"""Vehicle dynamics beside Eq. (10): the ARs' velocity state, thrust, drag and currents.

``SwarmConfig.dynamics`` chooses how a commanded velocity moves an AR:

- ``"kinematic"``: Eq. (10), the AR moves by its command (the paper's model);
  the world has no :class:`Vehicle`.
- ``"double-integrator"``: the command is the velocity a controller tracks
  under the thrust limit ``max_accel``, with linear drag ``drag`` towards the
  ``current`` (:mod:`swarm_env.kernels.vehicle` has the equations). The
  velocity is per-AR state here: zero at reset and for an added AR, kept by
  the others through failures and additions, zeroed for a destroyed one.
- ``"mujoco"``: rigid spheres in MuJoCo (:mod:`swarm_env.engine.mujoco_backend`).

A current is uniform (three numbers) or a field: an object with a
``velocity(pos, t)`` method, ``pos`` (n, 3) metres and ``t`` seconds to
(n, 3) m/s, such as :class:`Gusts`. It moves the ARs only through the drag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _kernels as _k

__all__ = ["DYNAMICS", "make_vehicle", "VehicleModel", "Vehicle", "Gusts", "current_at", "time_constant"]

# The values of SwarmConfig.dynamics.
DYNAMICS = ("kinematic", "double-integrator", "mujoco")


def make_vehicle(cfg: Any) -> Any:
    """The vehicle model of a SwarmConfig: None (Eq. 10), a :class:`Vehicle` or a MuJoCo one."""
    if cfg.dynamics == "kinematic":
        return None
    if cfg.dynamics == "mujoco":
        from .mujoco_backend import MujocoVehicle

        return MujocoVehicle(cfg.n_slots, cfg.dt, cfg.max_accel, cfg.current, cfg.medium,
                             cfg.body_radius, cfg.physics_timestep)
    return Vehicle(cfg.n_slots, cfg.dt, cfg.max_accel, cfg.drag, cfg.current)


def time_constant(drag: float) -> float:
    """Seconds in which an unthrusted AR's velocity relative to the current falls by 1/e: 1 / drag."""
    return math.inf if drag == 0.0 else 1.0 / drag


@dataclass(frozen=True)
class Gusts:
    """A gusting wind: a mean plus travelling waves, one per axis, deterministic in ``(pos, t)``.

    Component ``d`` at position ``x`` and time ``t``::

        mean[d] + amplitude[d] * sin(2 pi (t / period + (x . e_{d+1}) / length) + d)

    (``e_{d+1}`` the next axis): gusts of the given amplitude that sweep the
    swarm, so that ARs ``length / 2`` apart feel opposite gusts. The field
    draws no random numbers, so a seed gives the same episode with or without it.

    Parameters
    ----------
    mean : (3,) float
        Steady wind, m/s.
    amplitude : (3,) float
        Gust amplitude per axis, m/s; >= 0.
    period : float
        Seconds of one gust cycle at a point; > 0.
    length : float
        Metres of one gust wavelength; > 0.
    """

    mean: tuple = (0.0, 0.0, 0.0)
    amplitude: tuple = (1.0, 1.0, 0.3)
    period: float = 20.0
    length: float = 120.0

    def __post_init__(self) -> None:
        for name in ("mean", "amplitude"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or (name == "amplitude" and np.any(v < 0)):
                raise ValueError(f"Gusts {name}={getattr(self, name)!r} is invalid: allowed 3 finite "
                                 f"numbers{' >= 0' if name == 'amplitude' else ''}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for name in ("period", "length"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Gusts {name}={v!r} is invalid: allowed a finite number > 0")
            object.__setattr__(self, name, float(v))

    def velocity(self, pos: np.ndarray, t: float) -> np.ndarray:
        """(n, 3) float64 wind at ``pos`` (n, 3) at time ``t``."""
        pos = np.asarray(pos, dtype=np.float64)
        phase = 2.0 * np.pi * (t / self.period + np.roll(pos, -1, axis=1) / self.length) + np.arange(3)
        return np.asarray(self.mean) + np.asarray(self.amplitude) * np.sin(phase)


def current_at(current: Any, pos: np.ndarray, t: float) -> np.ndarray:
    """(n, 3) float64 current of ``current`` (None, (3,) or a field) at ``pos`` (n, 3) and ``t``."""
    n = len(pos)
    if current is None:
        return np.zeros((n, 3))
    if hasattr(current, "velocity"):
        return np.ascontiguousarray(current.velocity(pos, float(t)), dtype=np.float64).reshape(n, 3)
    return np.broadcast_to(np.asarray(current, dtype=np.float64), (n, 3)).copy()


class VehicleModel:
    """The per-AR state every vehicle model keeps (velocity, command, thrust, energy) and its
    life cycle: reset, additions and obstacle stops. Subclasses add ``track`` (the step).

    Parameters
    ----------
    n_slots : int
    """

    def __init__(self, n_slots: int):
        self.n_slots = int(n_slots)
        self.reset()

    def reset(self) -> None:
        """Every AR at rest, no thrust, no energy spent."""
        n = self.n_slots
        self.u = np.zeros((n, 3))
        self.command = np.zeros((n, 3))
        self.thrust = np.zeros((n, 3))
        self.energy = np.zeros(n)

    def start(self, slots: np.ndarray) -> None:
        """ARs newly placed in ``slots`` (an addition) start at rest."""
        self.u[slots] = 0.0
        self.thrust[slots] = 0.0

    def stop(self, slots: np.ndarray) -> None:
        """ARs in ``slots`` were stopped by an obstacle: their velocity is zero."""
        self.u[slots] = 0.0


class Vehicle(VehicleModel):
    """The double integrator's per-AR state and its step (``dynamics="double-integrator"``).

    Parameters
    ----------
    n_slots : int
    dt, max_accel, drag : float
        Sample time (s), thrust limit (m/s^2, inf allowed) and drag (1/s).
    current : None, (3,) float or a field with ``velocity(pos, t)``

    Attributes
    ----------
    u : (n_slots, 3) float
        Velocity of each AR, m/s.
    command : (n_slots, 3) float
        The last step's commanded velocity (after the ``max_speed`` clip).
    thrust : (n_slots, 3) float
        The last step's thrust acceleration, m/s^2.
    energy : (n_slots,) float
        Integral of ``||thrust|| dt`` since reset, m/s (delta-v).
    """

    def __init__(self, n_slots: int, dt: float, max_accel: float, drag: float, current: Any):
        self.dt = float(dt)
        self.max_accel = float(max_accel)
        self.drag = float(drag)
        self.current = current
        self.decay = math.exp(-self.drag * self.dt)
        # (1 - e^{-k dt}) / k without the cancellation of a tiny k dt.
        self.gain = self.dt if self.drag == 0.0 else -math.expm1(-self.drag * self.dt) / self.drag
        self._uniform = (None if hasattr(current, "velocity")
                         else current_at(current, np.zeros((n_slots, 3)), 0.0))
        super().__init__(n_slots)

    def track(self, pos: np.ndarray, alive: np.ndarray, v: np.ndarray, shaken: np.ndarray,
              draws: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step: the velocity each AR moves by, and which ARs move with which noise draws.

        Parameters
        ----------
        pos : (n_slots, 3) float
            Positions at the start of the step (where the current is read).
        alive : (n_slots,) bool
        v : (n_slots, 3) float
            Commanded velocities after the ``max_speed`` clip.
        shaken : (s,) int
            The ARs Eq. (10)'s noise acts on, increasing; ``draws`` (s, 3) theirs.
        t : float
            Time at the start of the step, s.

        Returns
        -------
        v_move : (n_slots, 3) float
            ``u(k+1)``: the velocity of the move.
        idx : (m,) int
            ARs whose position the step changes (``shaken`` and every moving AR).
        rows : (m, 3) float
            Their noise draws (zero rows for ARs outside ``shaken``).
        """
        self.command = v
        cur = self._uniform if self._uniform is not None else current_at(self.current, pos, t)
        v_move = np.empty_like(v)
        moving = np.empty(self.n_slots, dtype=bool)
        thrust = np.empty((self.n_slots, 3))
        _k.track_velocity((self.u, thrust, self.energy, cur, self.dt, self.max_accel, self.decay,
                           self.gain), v, alive, v_move, moving)
        self.thrust = thrust
        idx, rows = _k.expand_draws(np.asarray(shaken, dtype=np.int64), draws, moving)
        return v_move, idx, rows
