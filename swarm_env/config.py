"""Validated, frozen environment configuration and the paper's scenarios.

``SwarmConfig.from_kwargs(scenario=..., **overrides)`` applies the named
scenario first and the explicit keywords on top; unknown keys and out-of-range
values raise :class:`ValueError` naming the parameter and its allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .engine.dynamics import DYNAMICS
from .engine.frontier import coverage_grid_cells
from .geometry import Shape, Sphere, as_shape, sample_interior

# The presets and shapes are re-exported so that `from swarm_env.config import SCENARIOS`
# keeps working for code that reads the configuration and its presets together.
from .scenario import (  # noqa: F401
    SCENARIOS,
    Scenario,
    get_scenario,
    paper_box,
    paper_two_boxes,
    scenario_names,
    tunnel_shape,
)

__all__ = ["SwarmConfig", "SCENARIOS", "scenario_names", "paper_box", "paper_two_boxes",
           "tunnel_shape", "FLOAT_MAX", "DEFAULT_MEMORY_CAP_GIB"]

# Upper bound of every real-valued key (and of max_speed * dt): observations
# are float32 (max 3.4e38), and positions, distances and sums of them must stay
# inside that range with room to spare.
FLOAT_MAX = 1e30
# Largest rgb_array frame side, pixels.
MAX_RENDER_SIZE = 16384
# Per-AR rewards (SwarmConfig.agent_reward).
AGENT_REWARDS = ("team", "difference")
# Default of memory_cap_gib: a config estimated to need more is refused.
DEFAULT_MEMORY_CAP_GIB = 4.0


def _doc(text: str, **kw) -> Any:
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class SwarmConfig:
    """Every parameter of the swarm world. Units are SI (metres, seconds)."""

    scenario: Any = _doc("A registered scenario name (SCENARIOS), 'module:Class', or a "
                         "swarm_env.Scenario: its config keys first, the other keys override "
                         "them; its timeline of world events runs in the env.", default=None)
    shape: Any = _doc("Shape to cover: Shape object, trimesh.Trimesh or mesh file path. "
                      "Default: sphere of radius 100 m at the origin.", default=None)
    n_agents: int = _doc("N, number of ARs at reset (u_1 is the leader); >= 1.", default=100)
    n_reserve: int = _doc("Extra AR slots that can be added later near the leader "
                          "(Section 5); >= 0.", default=0)
    r_sc: float = _doc("r_sc = min(r_s, r_c), Eq. (1), metres; > 0.", default=50.0)
    dt: float = _doc("Sample time of Eq. (10), seconds; > 0.", default=1.0)
    max_speed: Any = _doc("S_i, maximum speed in m/s: one number or one per AR slot; > 0.",
                          default=1.0)
    noise: float = _doc("Process-noise strength N of Eq. (10), metres per step (std per axis); "
                        ">= 0.", default=1.0)
    station_noise: bool = _doc("Apply process noise to stationary ARs too (default: only to "
                               "ARs that are commanded to move).", default=False)
    dynamics: str = _doc("How a command moves an AR: 'kinematic' (Eq. 10: by the commanded "
                         "velocity), 'double-integrator' (the command is the velocity a "
                         "controller tracks under max_accel, with drag and current) or 'mujoco' "
                         "(rigid spheres in MuJoCo, extra 'physics'); see the Vehicle dynamics "
                         "page.", default="kinematic")
    max_accel: float = _doc("Thrust limit of the double integrator, m/s^2; >= 0 (0: no thrust, "
                            "the ARs drift), inf allowed (the command is reached in one step).",
                            default=1.0)
    drag: float = _doc("Linear drag of the double integrator, 1/s: du/dt = a - drag (u - current); "
                       ">= 0. Time constant of an unthrusted AR: 1 / drag seconds.", default=0.0)
    current: Any = _doc("Water current or wind of the double integrator, m/s: None, 3 numbers "
                        "(uniform) or a field with velocity(pos (n, 3), t) -> (n, 3) such as "
                        "swarm_env.engine.dynamics.Gusts; acts through the drag (needs drag > 0).",
                        default=None)
    medium: str = _doc("Fluid of dynamics='mujoco': 'water' or 'air' (MuJoCo's fluid model with "
                       "its density and viscosity; the current is its velocity).", default="water")
    physics_timestep: float = _doc("Longest MuJoCo timestep of dynamics='mujoco', seconds; > 0 and "
                                   "<= 0.1 (ceil(dt / physics_timestep) MuJoCo steps per sample "
                                   "time).", default=0.05)
    body_radius: float = _doc("Radius of an AR's body, metres, for the contact metrics (two ARs "
                              "closer than 2 body_radius touch); >= 0.", default=0.25)
    sense_noise: float = _doc("Range error of the measured relative coordinates (closeARs, BFS "
                              "parents, frontierPt vectors), metres: std of a Gaussian added "
                              "to each distance, drawn afresh every step; >= 0. 0: exact (A1).",
                              default=0.0)
    sense_noise_bearing: float = _doc("Bearing error of the same measurements, radians: std of "
                                      "the Gaussian tilt of each direction, per axis of its "
                                      "tangent plane, fresh every step; >= 0 and <= pi.",
                                      default=0.0)
    message_loss: float = _doc("Probability that a hop-count (BFS) message on a link is lost in "
                               "a step; in [0, 1). > 0 (or message_delay > 0): hops and parents "
                               "come from a simulated distributed BFS (Section 4.1).",
                               default=0.0)
    message_delay: int = _doc("Steps a hop-count message takes over a link (0: the same step); "
                              "an integer >= 0 (memory cap).", default=0)
    broadcast_loss: float = _doc("Probability that an AR misses the leader's broadcast (A4) in "
                                 "a step (its broadcast row is then zeros); in [0, 1).",
                                 default=0.0)
    max_steps: int = _doc("Episode truncation, steps; >= 1.", default=20_000)
    render_mode: str | None = _doc("None, 'human' or 'rgb_array'.", default=None)
    render_size: tuple = _doc("(width, height) of rgb_array frames in pixels; each in 64..16384.",
                              default=(640, 480))
    sense_grid: int = _doc("Angles per axis of the senseSphere construction (paper: 20, "
                           "i.e. Q = 20 x 20, 182 distinct points); >= 2.", default=20)
    k_close: int = _doc("closeARs listed in each observation (nearest first); >= 1.",
                        default=16)
    init: str = _doc("'paper' (Eq. 9: leader at origin, others uniform in [0, init_extent]^3, "
                     "resampled until connected), 'rendezvoused' (all within rendezvous_eps "
                     "of the leader) or 'given' (init_positions).", default="paper")
    init_positions: Any = _doc("(n_agents, 3) positions for init='given'; must be connected "
                               "(A3).", default=None)
    init_extent: float | None = _doc(
        "Side of the deployment cube of Eq. (9), metres; > 0. None: "
        "min(70, 70 (r_sc / 50) (n_agents / 100)^(1/3)), see deployment_extent().",
        default=None)
    rendezvous_eps: float = _doc("epsilon of Eq. (7), metres; > 0 and < r_sc.", default=2.0)
    obstacles: tuple = _doc("Obstacle shapes (Shape objects or watertight mesh paths).",
                            default=())
    coverage_samples: int = _doc("Quasi-random interior points for the coverage estimate; "
                                 ">= 100.", default=4_096)
    coverage_target: float = _doc("Coverage counted as complete (metrics); in (0, 1].",
                                  default=0.99)
    terminate_on_cover: bool = _doc("Terminate when no frontierPt remains.", default=True)
    reward_coverage: float = _doc("Weight of coverage gained (fraction) in the team reward; "
                                  ">= 0.", default=100.0)
    reward_disconnect: float = _doc("Weight of the fraction of alive ARs cut off from the "
                                    "leader, per step; >= 0.", default=1.0)
    reward_time: float = _doc("Cost per simulated second; >= 0.", default=0.01)
    agent_reward: str = _doc("Per-AR rewards: 'team' (each AR gets the team reward) or "
                             "'difference' (its coverage term is the change of the shape "
                             "fraction only it covers, G(z) - G(z without i)).", default="team")
    missing_actions: str = _doc("An alive agent without an action in step(): 'error' (a "
                                "ValueError naming it) or 'zero' (it gets the zero action: "
                                "holds still, keeps its sensor).", default="error")
    fixed_agents: bool = _doc("Every AR slot (reserves included) is an agent for the whole "
                              "episode: inactive ones (destroyed, or reserves not added yet) get "
                              "zero observations, reward 0 and the info active = 0, and their "
                              "actions are ignored (for libraries that need a fixed agent set).",
                              default=False)
    failures: tuple = _doc("Scheduled failures: (time_s, agent_index) pairs; the AR is "
                           "destroyed at the first step with t >= time_s.", default=())
    memory_cap_gib: float = _doc("Refuse configs whose estimated memory (see "
                                 "estimate_memory) exceeds this many GiB; > 0.",
                                 default=DEFAULT_MEMORY_CAP_GIB)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> SwarmConfig:
        """Build from keywords, applying ``scenario`` first. Unknown keys raise.

        ``max_cycles`` is accepted as PettingZoo's name of ``max_steps``; giving
        both with different values raises.
        """
        if "max_cycles" in kwargs:
            cycles = kwargs.pop("max_cycles")
            if "max_steps" in kwargs and not _same(kwargs["max_steps"], cycles):
                raise ValueError(
                    f"max_cycles={cycles!r} and max_steps={kwargs['max_steps']!r} disagree: "
                    "give one of them (max_cycles is PettingZoo's name of max_steps)"
                )
            kwargs["max_steps"] = cycles
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise ValueError(
                f"unknown config key(s) {unknown}; allowed keys: {sorted(names)}"
            )
        scenario = kwargs.get("scenario")
        merged: dict[str, Any] = {}
        if scenario is not None:
            scenario = kwargs["scenario"] = _check_scenario(scenario)
            merged.update(scenario.make_config())
            unknown = sorted(set(merged) - names)
            if unknown:
                raise ValueError(f"unknown config key(s) {unknown} in scenario {scenario.name!r}; "
                                 f"allowed keys: {sorted(names)}")
        if kwargs.get("init_positions") is not None:
            init = kwargs.get("init", "given")
            if not (isinstance(init, str) and init == "given"):
                raise ValueError(f"init={init!r} conflicts with init_positions: allowed "
                                 "init='given' (or no init) together with init_positions")
            # Explicit positions win over a preset's init, like any explicit keyword.
            merged["init"] = "given"
        merged.update(kwargs)
        return cls(**merged)

    def replace(self, **changes: Any) -> SwarmConfig:
        return dataclasses.replace(self, **changes)

    def deployment_extent(self) -> float:
        """Side of the Eq. (9) deployment cube, metres: ``init_extent`` or the default.

        The default is ``min(70, 70 (r_sc / 50) (n_agents / 100)^(1/3))``: the
        paper's 70 m whenever the swarm is at least as dense as the paper's
        (N = 100 in 70 m with r_sc = 50 m, about 150 neighbours per AR in
        expectation), else the cube that keeps that density in units of r_sc, so
        that a small swarm or a short r_sc still starts connected (A3) at the
        first draws instead of failing after a thousand.
        """
        if self.init_extent is not None:
            return float(self.init_extent)
        return float(min(70.0, 70.0 * (self.r_sc / 50.0) * (self.n_agents / 100.0) ** (1.0 / 3.0)))

    @property
    def is_ideal_sensing(self) -> bool:
        """No sensing noise, lossless instant messages and broadcast: the paper's ideal."""
        return (self.sense_noise == 0.0 and self.sense_noise_bearing == 0.0
                and self.message_loss == 0.0 and self.message_delay == 0
                and self.broadcast_loss == 0.0)

    @property
    def n_slots(self) -> int:
        """AR slots: the N initial ARs plus the reserve."""
        return self.n_agents + self.n_reserve

    # ------------------------------------------------------------- validation
    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> None:
            raise ValueError(f"{name}={_short_repr(getattr(self, name))} is invalid: allowed {allowed}")

        def number(name: str, lo: float, strict: bool = True, hi: float | None = FLOAT_MAX,
                   integer: bool = False) -> None:
            v = getattr(self, name)
            # Strings, bytes, bools and Decimals are refused rather than converted:
            # "2.0" or True where a number belongs is a mistake in the caller.
            ok = _is_real(v)
            if ok and integer:
                # Python ints stay exact: 10**30 must neither overflow nor round.
                ok = isinstance(v, (int, np.integer)) or (math.isfinite(v) and float(v).is_integer())
                v = int(v) if ok else v
            elif ok:
                try:
                    v = float(v)
                except OverflowError:  # an int beyond float64
                    ok = False
                ok = ok and math.isfinite(v)
            ok = ok and (v > lo if strict else v >= lo) and (hi is None or v <= hi)
            if not ok:
                rng = f"{'>' if strict else '>='} {lo}" + (f" and <= {hi}" if hi is not None else "")
                bad(name, ("an integer " if integer else "a finite number ") + rng)
            object.__setattr__(self, name, v)

        if self.scenario is not None:
            object.__setattr__(self, "scenario", _check_scenario(self.scenario))
        # Integer keys have no fixed upper bound: the memory estimate below caps
        # what they allocate, and max_steps allocates nothing.
        number("n_agents", 1, strict=False, hi=None, integer=True)
        number("n_reserve", 0, strict=False, hi=None, integer=True)
        number("r_sc", 0.0)
        number("dt", 0.0)
        number("noise", 0.0, strict=False)
        number("max_steps", 1, strict=False, hi=None, integer=True)
        number("sense_grid", 2, strict=False, hi=None, integer=True)
        number("k_close", 1, strict=False, hi=None, integer=True)
        if self.init_extent is not None:
            number("init_extent", 0.0)
        number("sense_noise", 0.0, strict=False)
        self._check_dynamics(bad, number)
        number("sense_noise_bearing", 0.0, strict=False, hi=math.pi)
        # A probability of 1 would cut every link (or every AR) for good: refused.
        for name in ("message_loss", "broadcast_loss"):
            v = getattr(self, name)
            if not (_is_real(v) and 0.0 <= float(v) < 1.0):
                bad(name, "a finite number >= 0 and < 1 (a probability)")
            object.__setattr__(self, name, float(v))
        number("message_delay", 0, strict=False, hi=None, integer=True)
        number("rendezvous_eps", 0.0)
        number("coverage_samples", 100, strict=False, hi=None, integer=True)
        number("coverage_target", 0.0, hi=1.0)
        number("reward_coverage", 0.0, strict=False)
        number("reward_disconnect", 0.0, strict=False)
        number("reward_time", 0.0, strict=False)
        number("memory_cap_gib", 0.0)
        if self.rendezvous_eps >= self.r_sc:
            bad("rendezvous_eps", f"> 0 and < r_sc ({self.r_sc:g})")
        if not isinstance(self.agent_reward, str) or self.agent_reward not in AGENT_REWARDS:
            bad("agent_reward", "'team' or 'difference'")
        if not isinstance(self.missing_actions, str) or self.missing_actions not in ("error", "zero"):
            bad("missing_actions", "'error' or 'zero'")
        for name in ("station_noise", "terminate_on_cover", "fixed_agents"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                bad(name, "True or False")
        # isinstance first: an array compared with the tuple would raise numpy's
        # truth-value error instead of naming the key.
        if not (self.render_mode is None or (isinstance(self.render_mode, str)
                                             and self.render_mode in ("human", "rgb_array"))):
            bad("render_mode", "None, 'human' or 'rgb_array'")
        size = tuple(self.render_size) if np.ndim(self.render_size) == 1 else ()
        # A frame is width * height * 3 bytes: 10**9 x 10**9 would be an exabyte.
        ok = len(size) == 2 and all(
            _is_real(s) and (isinstance(s, (int, np.integer)) or (math.isfinite(s) and s.is_integer()))
            and 64 <= s <= MAX_RENDER_SIZE for s in size)
        if not ok:
            bad("render_size", f"(width, height) integers >= 64 and <= {MAX_RENDER_SIZE}")
        object.__setattr__(self, "render_size", tuple(int(s) for s in size))

        speed = _real_array(self.max_speed)
        if speed is None or speed.ndim > 1 or (speed.ndim == 1 and len(speed) != self.n_slots) \
                or not np.all(np.isfinite(speed)) or np.any(speed <= 0) or np.any(speed > FLOAT_MAX):
            bad("max_speed", f"a number > 0 or {self.n_slots} numbers > 0 (one per AR slot), "
                f"each <= {FLOAT_MAX:g}")
        object.__setattr__(self, "max_speed",
                           float(speed) if speed.ndim == 0 else tuple(speed.tolist()))
        step = float(np.max(speed)) * self.dt
        if step > FLOAT_MAX:
            # Observations are float32: one step must not leave its range.
            raise ValueError(f"max_speed * dt = {step:g} m is invalid: allowed <= {FLOAT_MAX:g} "
                             f"(max_speed={self.max_speed!r}, dt={self.dt!r})")

        object.__setattr__(self, "shape",
                           Sphere(100.0) if self.shape is None else as_shape(self.shape, "shape"))
        # Before any array of the env exists: refuse what would not fit.
        self.check_memory()
        obstacles = self.obstacles
        if isinstance(obstacles, (Shape, str)) or hasattr(obstacles, "__fspath__"):
            obstacles = (obstacles,)
        try:
            obstacles = tuple(as_shape(o, "obstacles") for o in obstacles)
        except TypeError:
            bad("obstacles", "a sequence of Shape objects or watertight mesh paths")
        object.__setattr__(self, "obstacles", obstacles)

        if not isinstance(self.init, str) or self.init not in ("paper", "rendezvoused", "given"):
            bad("init", "'paper', 'rendezvoused' or 'given'")
        if self.init_positions is not None and self.init == "rendezvoused":
            bad("init", "'given' (or the default 'paper') together with init_positions")
        if self.init == "given" or self.init_positions is not None:
            p = _real_array(self.init_positions)
            if p is None or p.shape != (self.n_agents, 3) or not np.all(np.isfinite(p)) \
                    or np.any(np.abs(p) > FLOAT_MAX):
                raise ValueError(
                    f"init_positions is invalid: allowed a finite array of shape "
                    f"({self.n_agents}, 3) (n_agents rows) of real numbers, each |value| <= "
                    f"{FLOAT_MAX:g}, got "
                    + (f"shape {p.shape}" if p is not None else
                       f"{type(self.init_positions).__name__} (not real numbers)")
                )
            p.setflags(write=False)
            object.__setattr__(self, "init_positions", p)
            object.__setattr__(self, "init", "given")
        leader = self.init_positions[0] if self.init == "given" else np.zeros(3)
        for k, obs in enumerate(obstacles):
            if obs.contains(np.asarray(leader, dtype=np.float64).reshape(1, 3))[0]:
                raise ValueError(
                    f"obstacles is invalid: obstacle {k} contains the leader's start "
                    f"({', '.join(f'{c:g}' for c in leader)}); the leader (u_1) must start "
                    "outside every obstacle (A3)"
                )

        fails = []
        try:
            if isinstance(self.failures, (str, bytes)):
                raise TypeError(self.failures)
            for pair in self.failures:
                # A string would unpack into two characters ("12" -> "1", "2").
                if isinstance(pair, (str, bytes)) or len(pair) != 2:
                    raise ValueError(pair)
                t, i = pair
                # int() would silently truncate an index such as 2.5.
                if not (_is_real(t) and _is_real(i)) or not float(i).is_integer():
                    raise ValueError(pair)
                fails.append((float(t), int(i)))
        except (TypeError, ValueError, OverflowError):
            bad("failures", "a sequence of (time_s, agent_index) pairs of numbers")
        for t, i in fails:
            if not np.isfinite(t) or t < 0 or not 1 <= i < self.n_slots:
                bad("failures", f"(time_s >= 0, agent_index in 1..{self.n_slots - 1}) pairs; "
                    "the leader (index 0) cannot fail")
        object.__setattr__(self, "failures", tuple(fails))
        if self.scenario is not None:
            # A timeline event that cannot happen fails here, not when it fires mid-episode.
            added = 0
            for ev in self.scenario.events:
                shape = ev.check(self.n_slots, self.n_reserve)
                added += ev.count if ev.kind == "add" else 0
                if shape is not None:
                    # What the leader's set_shape would refuse when the event fires,
                    # after the step's moves: its memory, and a coverage sample in it.
                    try:
                        self.check_memory(shape)
                        sample_interior(shape, self.coverage_samples, np.random.default_rng(0))
                    except ValueError as exc:
                        raise ValueError(f"Event('shape') shape: {exc}") from None
            if added > self.n_reserve:
                raise ValueError(f"the timeline of scenario {self.scenario.name!r} adds {added} ARs "
                                 f"in all: allowed n_reserve >= {added} (n_reserve={self.n_reserve})")

    def _check_dynamics(self, bad: Any, number: Any) -> None:
        """Validate ``dynamics``, ``max_accel``, ``drag``, ``current`` and ``body_radius``."""
        if not isinstance(self.dynamics, str) or self.dynamics not in DYNAMICS:
            bad("dynamics", " or ".join(repr(d) for d in DYNAMICS))
        a = self.max_accel
        if not (_is_real(a) and (float(a) == math.inf or 0.0 <= float(a) <= FLOAT_MAX)):
            bad("max_accel", f"a number >= 0 and <= {FLOAT_MAX:g}, or inf (no thrust limit)")
        object.__setattr__(self, "max_accel", float(a))
        number("drag", 0.0, strict=False)
        number("body_radius", 0.0, strict=False)
        number("physics_timestep", 0.0)
        if not isinstance(self.medium, str) or self.medium not in ("water", "air"):
            bad("medium", "'water' or 'air'")
        if self.dynamics == "mujoco":
            self._check_mujoco(bad)
        cur = self.current
        if cur is None:
            return
        if hasattr(cur, "velocity"):
            try:
                probe = np.asarray(cur.velocity(np.zeros((2, 3)), 0.0), dtype=np.float64)
            except Exception as exc:  # a user's field: whatever it raises is reported here
                raise ValueError(f"current={_short_repr(cur)} is invalid: its velocity(pos, t) "
                                 f"raised {type(exc).__name__}: {exc}") from None
            if probe.shape != (2, 3) or not np.all(np.isfinite(probe)):
                bad("current", "a field whose velocity(pos (n, 3), t) returns finite (n, 3) m/s")
            nonzero = True
        else:
            c = _real_array(cur)
            if c is None or c.shape != (3,) or not np.all(np.isfinite(c)) \
                    or np.any(np.abs(c) > FLOAT_MAX):
                bad("current", "None, 3 finite numbers (m/s) or a field with velocity(pos, t)")
            object.__setattr__(self, "current", tuple(float(x) for x in c))
            nonzero = bool(np.any(c != 0.0))
        if nonzero and self.dynamics == "double-integrator" and self.drag == 0.0:
            raise ValueError(f"current={_short_repr(self.current)} needs drag > 0 (the current moves "
                             "the ARs through the drag): allowed drag > 0 with a current, or "
                             "current=None")

    def _check_mujoco(self, bad: Any) -> None:
        """What dynamics='mujoco' needs besides the ranges: the package, bodies, one wind."""
        from .engine.mujoco_backend import TRACK_TIME_S, require_mujoco

        require_mujoco()
        if self.body_radius <= 0.0:
            bad("body_radius", "> 0 with dynamics='mujoco' (the ARs are spheres)")
        if self.max_accel == math.inf:
            bad("max_accel", "a finite number with dynamics='mujoco' (a thrust force)")
        limit = TRACK_TIME_S / 2.0
        if self.physics_timestep > limit:
            bad("physics_timestep", f"> 0 and <= {limit:g} s with dynamics='mujoco' (the explicit "
                f"integration of the {TRACK_TIME_S:g} s velocity tracking)")
        if hasattr(self.current, "velocity"):
            bad("current", "None or 3 numbers with dynamics='mujoco' (MuJoCo's medium has one "
                "velocity: a field needs dynamics='double-integrator')")

    # ----------------------------------------------------------------- memory
    def estimate_memory(self, shape: Shape | None = None) -> dict[tuple[str, ...], float]:
        """Rough bytes the env allocates, by the config keys that drive them.

        An upper estimate from the array sizes of the env's pieces (world,
        network, observations, senseSphere, frontier map, coverage sample and
        its grid), made before anything is allocated so that a config that
        cannot fit fails at once with the keys to blame, not with a bare
        ``MemoryError`` after minutes.

        Returns
        -------
        dict
            ``{(key, ...): bytes}``; the keys of each entry are the config keys
            whose values set its size.
        """
        n, k, g, s = self.n_slots, self.k_close, self.sense_grid, self.coverage_samples
        q = g * g // 2 + 2  # distinct senseSphere points (182 for g = 20)
        slots = ("n_agents", "n_reserve")
        # Python ints all through: 2**70 must give a large number, not wrap.
        est: dict[tuple[str, ...], Any] = {
            slots: 1024 * n,                        # world, network, BFS state per slot
            (*slots, "message_delay"): 2 * 16 * n * self.message_delay,  # messages in flight
            ("k_close",): 128 * k,                  # the observation space's bounds
            (*slots, "k_close"): 160 * n * k,       # closeAR lists and their observations
            ("sense_grid",): 64 * g * g,            # the raw grid**2 construction
            (*slots, "sense_grid"): 48 * n * q,     # frontier masks, witnesses, observations
            ("coverage_samples",): 320 * s,         # the sample, its Sobol draws and sorting
            (*slots, "coverage_samples"): n * ((s + 63) // 64) * 8 * 2,  # per-AR ball bitsets
        }
        lo, hi = np.asarray((self.shape if shape is None else shape).bounds, dtype=np.float64)
        est[("shape", "r_sc")] = 16 * coverage_grid_cells(hi - lo, s, self.r_sc)
        return {key: _as_float(v) for key, v in est.items()}

    def check_memory(self, shape: Shape | None = None) -> None:
        """Raise ``ValueError`` naming the keys if :meth:`estimate_memory` exceeds ``memory_cap_gib``
        (with ``shape`` instead of the config's, where given: a later shape of the leader)."""
        est = self.estimate_memory(shape)
        total = sum(est.values())
        cap = self.memory_cap_gib * 2.0**30
        if total <= cap:
            return
        parts = []
        for keys, size in sorted(est.items(), key=lambda kv: -kv[1]):
            if size < 0.1 * total:
                break
            named = ", ".join(_describe_key(self, key, shape) for key in keys)
            parts.append(f"{named}: {size / 2**30:.3g} GiB")
        raise ValueError(
            f"memory_cap_gib={self.memory_cap_gib:g} is exceeded: this config needs about "
            f"{total / 2**30:.3g} GiB ({'; '.join(parts)}); lower those keys or raise "
            "memory_cap_gib"
        )

    def max_speeds(self) -> np.ndarray:
        """(n_slots,) float: S_i per AR slot."""
        return np.broadcast_to(np.asarray(self.max_speed, dtype=np.float64), (self.n_slots,)).copy()

    @classmethod
    def describe(cls) -> list[tuple[str, str, str]]:
        """(name, default, doc) for every parameter, for the documentation and --help."""
        out = []
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else None
            out.append((f.name, repr(default), f.metadata.get("doc", "")))
        return out


def _check_scenario(scenario: Any) -> Scenario:
    """The Scenario of a name, ``module:Class``, class or instance; ValueError naming ``scenario``."""
    try:
        return get_scenario(scenario)
    except TypeError as exc:
        raise ValueError(str(exc)) from None


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except (TypeError, ValueError):  # arrays and other odd values: not the same
        return False


def _is_real(value: Any) -> bool:
    """A real number: int or float, Python or numpy; not bool, str, bytes or Decimal."""
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)))


def _real_array(value: Any) -> np.ndarray | None:
    """``value`` as a float64 array if it holds only real numbers (see :func:`_is_real`), else None."""
    if _is_real(value):
        try:
            return np.asarray(float(value))
        except OverflowError:
            return None
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf" or value.size == 0:
            return None
        return value.astype(np.float64)
    if value is None or isinstance(value, (str, bytes)):
        return None
    try:
        # Element by element: numpy would turn True into 1.0 and "2" into 2.0.
        obj = np.asarray(value, dtype=object)
        if obj.size == 0 or not all(_is_real(x) for x in obj.flat):
            return None
        return obj.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        return None


def _as_float(value: Any) -> float:
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _describe_key(cfg: SwarmConfig, key: str, shape: Shape | None = None) -> str:
    if key == "shape":
        lo, hi = np.asarray((cfg.shape if shape is None else shape).bounds, dtype=np.float64)
        return f"shape (extent {float(np.max(hi - lo)):g} m)"
    return f"{key}={_short_repr(getattr(cfg, key))}"


def _short_repr(value: Any) -> str:
    """repr, with a huge int (10**400 has 401 digits) written as a power of ten."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**16:
        return f"~10**{len(str(abs(value))) - 1}"
    text = repr(value)
    return text if len(text) <= 200 else text[:200] + "..."
