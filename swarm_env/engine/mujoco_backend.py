"""``dynamics="mujoco"``: the swarm as rigid spheres in MuJoCo, moved by thrust through a fluid.

Each AR slot is a free body (a sphere of ``body_radius`` and the density of
water, so neutrally buoyant under water; gravity is off: buoyancy or hover
thrust carries the weight) with three velocity actuators, one per world axis,
that track the commanded velocity: force ``m (V - u) / TRACK_TIME_S`` per
axis, clamped to ``m max_accel / sqrt(3)`` so that the thrust's norm stays
within ``m max_accel``. MuJoCo's fluid model of the ``medium`` (density and
viscosity of water or air) drags the bodies, relative to the medium's wind:
the ``current`` (uniform; MuJoCo has one wind). The ARs collide with each
other as MuJoCo contacts.

A sample time ``dt`` is ``ceil(dt / physics_timestep)`` MuJoCo steps (the
timestep shortened to divide ``dt``), with the command held. Before the steps
the bodies are set to the world's positions and the ARs' velocities (so Eq.
10's noise, failures and additions act as in the other models), after them
the move of each AR is read back; the world adds the noise as for the double
integrator (:mod:`swarm_env.engine.dynamics`). Destroyed ARs and reserve
slots leave the scene (no contacts, parked far away).

``mujoco`` is the optional extra ``physics`` (``pip install 'swarm-env[physics]'``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _kernels as _k
from .dynamics import VehicleModel

__all__ = ["MEDIUM", "TRACK_TIME_S", "BODY_DENSITY", "MujocoVehicle", "require_mujoco"]

# (density kg/m^3, dynamic viscosity Pa s) of each medium.
MEDIUM = {"water": (1000.0, 1.0e-3), "air": (1.204, 1.81e-5)}
# Time constant of the velocity-tracking actuators, s. Four MuJoCo steps of the default 0.05 s:
# explicit (Euler) integration of the tracking and the fluid forces stays stable and smooth, at
# half the cost of the implicit integrators.
TRACK_TIME_S = 0.2
# Density of an AR's body, kg/m^3: neutrally buoyant in water.
BODY_DENSITY = 1000.0
# Where slots without an alive AR are parked (x), m, spaced 10 m apart.
_PARK = 1.0e6


def require_mujoco() -> Any:
    """The ``mujoco`` module; ``ValueError`` naming the extra to install when it is missing."""
    try:
        import mujoco
    except ImportError:
        raise ValueError("dynamics='mujoco' needs the mujoco package: pip install 'swarm-env[physics]' "
                         "(or pip install mujoco)") from None
    return mujoco


class MujocoVehicle(VehicleModel):
    """MuJoCo's rigid-body step behind the :class:`~swarm_env.engine.dynamics.Vehicle` interface.

    Parameters
    ----------
    n_slots : int
    dt : float
        Sample time, s.
    max_accel : float
        Thrust limit, m/s^2 (finite).
    current : None or (3,) float
        The medium's velocity (MuJoCo's wind), m/s.
    medium : {"water", "air"}
    body_radius : float
        Sphere radius, m; > 0.
    timestep : float
        MuJoCo timestep asked for, s (adjusted to divide ``dt``).

    Attributes
    ----------
    u, command, thrust : (n_slots, 3) float
        Velocity, commanded velocity and the step's mean thrust acceleration.
    energy : (n_slots,) float
        Integral of ``||thrust|| dt`` since reset, m/s.
    substeps : int
        MuJoCo steps per sample time.
    """

    def __init__(self, n_slots: int, dt: float, max_accel: float, current: Any, medium: str,
                 body_radius: float, timestep: float):
        mujoco = self._mj = require_mujoco()
        n = int(n_slots)
        self.dt = float(dt)
        # The fewest MuJoCo steps that divide dt into steps no longer than ``timestep``.
        self.substeps = max(1, math.ceil(self.dt / float(timestep) - 1e-9))
        self.mass = BODY_DENSITY * 4.0 / 3.0 * math.pi * float(body_radius) ** 3
        force = self.mass * float(max_accel) / math.sqrt(3.0)
        kv = self.mass / TRACK_TIME_S
        rho, mu = MEDIUM[medium]
        wind = (0.0, 0.0, 0.0) if current is None else tuple(float(c) for c in current)
        bodies, acts = [], []
        for i in range(n):
            bodies.append(f'<body name="ar{i}" pos="{_PARK + 10.0 * i} 0 0"><freejoint name="j{i}"/>'
                          f'<geom type="sphere" size="{body_radius!r}" mass="{self.mass!r}"/></body>')
            for d in range(3 if force > 0.0 else 0):  # max_accel = 0: no thruster at all
                gear = " ".join("1" if k == d else "0" for k in range(6))
                acts.append(f'<velocity joint="j{i}" gear="{gear}" kv="{kv!r}" forcelimited="true" '
                            f'forcerange="{-force!r} {force!r}"/>')
        xml = (f'<mujoco><option timestep="{self.dt / self.substeps!r}" density="{rho!r}" '
               f'viscosity="{mu!r}" wind="{wind[0]!r} {wind[1]!r} {wind[2]!r}" gravity="0 0 0" '
               f'integrator="Euler"/><worldbody>{"".join(bodies)}</worldbody>'
               f'<actuator>{"".join(acts)}</actuator></mujoco>')
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self._park = np.zeros((n, 3))
        self._park[:, 0] = _PARK + 10.0 * np.arange(n)
        self._contact_alive: bytes | None = None
        super().__init__(n)

    def reset(self) -> None:
        """Every AR at rest, no thrust, no energy spent; MuJoCo's state cleared."""
        self._mj.mj_resetData(self.model, self.data)
        super().reset()

    def track(self, pos: np.ndarray, alive: np.ndarray, v: np.ndarray, shaken: np.ndarray,
              draws: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample time of MuJoCo; the same contract as :meth:`Vehicle.track`."""
        m, d, n = self.model, self.data, self.n_slots
        key = alive.tobytes()
        if key != self._contact_alive:
            # Only alive ARs touch anything.
            self._contact_alive = key
            m.geom_contype[:] = alive
            m.geom_conaffinity[:] = alive
        self.command = v
        self.u[~alive] = 0.0
        qpos = d.qpos.reshape(n, 7)
        qvel = d.qvel.reshape(n, 6)
        qpos[:, :3] = np.where(alive[:, None], pos, self._park)
        qpos[:, 3:] = (1.0, 0.0, 0.0, 0.0)
        qvel[:, :3] = self.u
        qvel[:, 3:] = 0.0
        force_sum = np.zeros((n, 3))
        norm_sum = np.zeros(n)
        step = self._mj.mj_step
        if m.nu == 0:
            step(m, d, self.substeps)
        else:
            d.ctrl[:] = np.where(alive[:, None], v, 0.0).reshape(-1)
            for _ in range(self.substeps):
                step(m, d)
                f = d.actuator_force.reshape(n, 3)
                force_sum += f
                norm_sum += np.sqrt(np.einsum("ij,ij->i", f, f))
        thrust = force_sum / (self.substeps * self.mass)
        new = qpos[:, :3]
        v_move = np.where(alive[:, None], (new - pos) / self.dt, 0.0)
        self.u = np.where(alive[:, None], qvel[:, :3], 0.0)
        self.thrust = np.where(alive[:, None], thrust, 0.0)
        # (The integral over the MuJoCo steps: the thrust varies within a sample time.)
        self.energy += np.where(alive, norm_sum, 0.0) * (self.dt / (self.substeps * self.mass))
        moving = alive & np.logical_or.reduce(v_move != 0.0, axis=1)
        idx, rows = _k.expand_draws(np.asarray(shaken, dtype=np.int64), draws, moving)
        return v_move, idx, rows
