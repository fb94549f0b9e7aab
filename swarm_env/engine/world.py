"""World state and dynamics (Kim 2022, Eqs. 5, 9, 10 and Section 5).

The world holds one array per quantity over all AR slots (the N initial ARs
and any reserve slots of Section 5) and advances them with Eq. (10):

    u_i(k+1) = u_i(k) + V_i(k) dt + N * randn(3)

``||V_i|| <= S_i`` is enforced here, whatever a controller sends. Process noise
acts on ARs that are commanded to move; a stationary AR holds station unless
``station_noise`` is set (the paper applies Eq. 10 to maneuvering ARs; a
deployed AR that drifted would invalidate its localisation of Theorem 2).
With ``dynamics="double-integrator"`` the world's :class:`~swarm_env.engine.dynamics.Vehicle`
turns each command into the velocity of the move (inertia, thrust limit, drag, current).
The world knows nothing of Gymnasium or PettingZoo.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .. import _kernels as _k
from ..network import build_network
from .dynamics import Vehicle

__all__ = ["World", "deploy_paper", "deploy_rendezvoused", "LEADER"]

LEADER = 0
# Resampling Eq. (9) until the network is connected (A3) normally succeeds at
# once for the paper's N and r_sc; give up with a clear error after this many.
_MAX_DEPLOY_TRIES = 1000
# The hot paths call ufunc reductions and ndarray methods directly: np.any,
# ndarray.any/.sum, np.take and np.flatnonzero first run Python-level helpers,
# which on the small per-step arrays cost as much as the work itself.
_any = np.logical_or.reduce
_sum = np.add.reduce
_NO_DRAWS = np.zeros((0, 3))


def _connected(pos: np.ndarray, r_sc: float, obstacles: Sequence = ()) -> bool:
    alive = np.ones(len(pos), dtype=bool)
    return build_network(pos, alive, r_sc, obstacles).n_components == 1


def deploy_paper(n: int, extent: float, r_sc: float, rng: np.random.Generator,
                 obstacles: Sequence = ()) -> np.ndarray:
    """Eq. (9): leader at the origin, the others uniform in ``[0, extent]^3``.

    ARs drawn inside an obstacle are redrawn (they would start cut off and
    stuck); the whole draw is repeated until the network is connected (A3).

    Returns
    -------
    pos : (n, 3) float
    """
    for _ in range(_MAX_DEPLOY_TRIES):
        pos = np.zeros((n, 3))
        pos[1:] = extent * rng.random((n - 1, 3))
        if obstacles:
            _redraw_inside_obstacles(pos, extent, rng, obstacles)
        if _connected(pos, r_sc, obstacles):
            return pos
    raise ValueError(
        f"init_extent={extent:g} with n_agents={n} and r_sc={r_sc:g} never gave a connected "
        f"network in {_MAX_DEPLOY_TRIES} draws (assumption A3): use a smaller init_extent or a "
        "larger r_sc"
    )


def _redraw_inside_obstacles(pos: np.ndarray, extent: float, rng: np.random.Generator,
                             obstacles: Sequence) -> None:
    """Redraw ``pos[1:]`` (n, 3) in place until no AR but the leader is inside an obstacle."""
    for _ in range(100):
        inside = np.logical_or.reduce([o.contains(pos) for o in obstacles])
        inside[0] = False
        if not inside.any():
            return
        pos[inside] = extent * rng.random((int(inside.sum()), 3))
    raise ValueError(f"obstacles fill too much of the deployment cube [0, {extent:g}]^3 "
                     "(init_extent): ARs keep landing inside them")


def deploy_rendezvoused(n: int, eps: float, rng: np.random.Generator) -> np.ndarray:
    """All ARs uniformly inside the ball of radius ``eps/2`` around the leader (Eq. 7)."""
    pos = np.zeros((n, 3))
    if n > 1:
        v = rng.normal(size=(n - 1, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        pos[1:] = v * (0.5 * eps * rng.random((n - 1, 1)) ** (1.0 / 3.0))
    return pos


class World:
    """Positions and per-AR state of every AR slot.

    Parameters
    ----------
    n_slots : int
        AR slots (initial ARs plus reserve).
    max_speed : (n_slots,) float
        S_i in m/s.

    Attributes
    ----------
    pos : (n_slots, 3) float
        Positions in the inertial frame (hidden from all ARs but the leader).
    alive : (n_slots,) bool
        Present and not destroyed.
    sensing : (n_slots,) bool
        Proximity (coverage) sensor switched on (Algorithm 2).
    max_speed : (n_slots,) float
    path_length : (n_slots,) float
        Distance travelled so far, metres.
    moved : (n_slots,) bool
        Whether the AR has maneuvered since the last reset of the counters.
    destroyed : (n_slots,) bool
    collisions : (n_slots,) int
        Moves refused because they would cross an obstacle.
    velocity : (n_slots, 3) float
        The velocity of the last step's move: the clipped command under Eq. (10),
        the vehicle's velocity ``u(k+1)`` with a :attr:`vehicle`.
    vehicle : Vehicle or None
        The double integrator's state (:mod:`swarm_env.engine.dynamics`), or None.
    """

    def __init__(self, n_slots: int, max_speed: np.ndarray, vehicle: Vehicle | None = None):
        self.n_slots = int(n_slots)
        # The double integrator's state (engine/dynamics.py), or None: Eq. (10) as it is.
        self.vehicle = vehicle
        self.pos = np.zeros((n_slots, 3))
        self.alive = np.zeros(n_slots, dtype=bool)
        self.sensing = np.zeros(n_slots, dtype=bool)
        self.max_speed = np.asarray(max_speed, dtype=np.float64).copy()
        self.path_length = np.zeros(n_slots)
        self.moved = np.zeros(n_slots, dtype=bool)
        self.destroyed = np.zeros(n_slots, dtype=bool)
        self.collisions = np.zeros(n_slots, dtype=np.int64)
        self.velocity = np.zeros((n_slots, 3))

    def place(self, pos: np.ndarray) -> None:
        """Activate the first ``len(pos)`` slots at ``pos`` (n, 3)."""
        n = len(pos)
        self.pos[:] = 0.0
        self.pos[:n] = pos
        self.alive[:] = False
        self.alive[:n] = True
        self.sensing[:] = False
        self.path_length[:] = 0.0
        self.moved[:] = False
        self.destroyed[:] = False
        self.collisions[:] = 0
        self.velocity[:] = 0.0
        if self.vehicle is not None:
            self.vehicle.reset()

    def step(self, velocity: np.ndarray, dt: float, noise: float, rng: np.random.Generator,
             station_noise: bool = False, obstacles: Sequence = (), t: float = 0.0) -> np.ndarray:
        """Advance every alive AR by Eq. (10), or by its :attr:`vehicle`'s dynamics.

        Parameters
        ----------
        velocity : (n_slots, 3) float
            Commanded V_i(k); rescaled to ``||V_i|| <= S_i``.
        dt, noise : float
        rng : numpy.random.Generator
        station_noise : bool
        obstacles : sequence of Shape
            A move whose segment crosses an obstacle is refused (the AR stays,
            and a vehicle's velocity is zeroed).
        t : float
            Time at the start of the step, s (where a current field is read).

        Returns
        -------
        collided : (n_slots,) bool
            ARs whose move was refused this step.
        """
        v = np.empty((self.n_slots, 3))
        maneuver = np.empty(self.n_slots, dtype=bool)
        # Only the shaken ARs (a superset of the maneuvering ones) can change
        # position: work on those rows alone; every other AR stays exactly put.
        idx = _k.clip_velocities(np.ascontiguousarray(velocity, dtype=np.float64), self.alive,
                                 self.max_speed, bool(station_noise), v, maneuver)
        collided = np.zeros(self.n_slots, dtype=bool)
        draws = None
        if self.vehicle is not None:
            # The noise draws stay those of Eq. (10) (the shaken ARs'), so that a vehicle
            # without limits repeats its generator's sequence; drifting ARs move too.
            draws = rng.standard_normal((len(idx), 3)) if noise > 0 and len(idx) else _NO_DRAWS
            v, idx, draws = self.vehicle.track(self.pos, self.alive, v, idx, draws, t)
        self.velocity = v
        if len(idx) == 0:
            return collided
        if not obstacles:
            if draws is None:
                draws = rng.standard_normal((len(idx), 3)) if noise > 0 else _NO_DRAWS
            pos = self.pos.copy()
            _k.apply_moves(pos, idx, v, float(dt), draws, float(noise), self.path_length)
            self.moved |= maneuver
            self.pos = pos
            return collided
        old = self.pos[idx]
        new = old + v[idx] * dt
        if noise > 0:
            new += noise * (rng.standard_normal((len(idx), 3)) if draws is None else draws)
        if obstacles:
            hit = np.zeros(len(idx), dtype=bool)
            for obs in obstacles:
                hit |= obs.segments_blocked(old, new)
            if hit.any():
                collided[idx[hit]] = True
                new[hit] = old[hit]
                self.collisions[idx[hit]] += 1
                if self.vehicle is not None:
                    self.vehicle.stop(idx[hit])
        d = new - old
        self.path_length[idx] += np.sqrt(_sum(d * d, axis=1))
        self.moved |= maneuver
        pos = self.pos.copy()
        pos[idx] = new
        self.pos = pos
        return collided

    def destroy(self, idx: Sequence[int] | np.ndarray) -> None:
        """Destroy ARs (failure or intruder, Section 5). The leader cannot fail."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
        if np.any(idx == LEADER):
            raise ValueError("the leader (u_1) cannot be destroyed")
        if np.any((idx < 0) | (idx >= self.n_slots)):
            raise ValueError(f"AR index out of range 1..{self.n_slots - 1}: {idx.tolist()}")
        self.alive[idx] = False
        self.sensing[idx] = False
        self.destroyed[idx] = True

    def free_slots(self) -> np.ndarray:
        """Slots never used (not alive and not destroyed)."""
        return np.flatnonzero(~self.alive & ~self.destroyed)

    def add(self, m: int, eps: float, rng: np.random.Generator) -> np.ndarray:
        """Add ``m`` new ARs within ``eps/2`` of the leader (Section 5). Returns their slots."""
        free = self.free_slots()
        if m < 1 or m > len(free):
            raise ValueError(f"m={m} is invalid: allowed 1..{len(free)} (free reserve slots)")
        slots = free[:m]
        offsets = deploy_rendezvoused(m + 1, eps, rng)[1:]
        self.pos[slots] = self.pos[LEADER] + offsets
        self.alive[slots] = True
        self.sensing[slots] = False
        if self.vehicle is not None:
            self.vehicle.start(slots)
        return slots
