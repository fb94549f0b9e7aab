"""Scenarios: a task as one object -- configuration, timeline of world events, reward, end.

A :class:`Scenario` (in the spirit of VMAS's ``BaseScenario``, but over the
arrays of a whole swarm) declares

* ``config``: :class:`~swarm_env.config.SwarmConfig` keys (the shape, the
  deployment, N, r_sc, ...); a value may be a callable without arguments,
  called for each env (e.g. a fresh shape); explicit keywords override them;
* ``events``: a timeline of world :class:`Event` s -- ARs destroyed, ARs
  added, the shape changed -- each at a time or once the formation is
  complete ("formed", Theorem 1), applied by the core in every env flavour
  (ParallelEnv, AEC, vector env) and reported in ``infos["event"]``;
* :meth:`Scenario.reward` and :meth:`Scenario.covered` hooks (by default
  the env's team reward and "no frontierPt left").

Scenarios are registered by name (:func:`register_scenario`);
``scenario="name"`` or ``scenario="module:Class"`` (a user's own file, e.g.
``--scenario my_tasks:Ring`` in ``evaluate.py``) selects one. The presets --
the paper's four (Section 6), ``tunnel``, ``small-sphere``, ``curriculum``,
``shape-change`` (Section 6.1.2-6.1.3) and ``failures`` (Section 5) -- are
registered here. This module knows nothing of Gymnasium or PettingZoo.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .engine.dynamics import Gusts
from .geometry import Box, Shape, Sphere, Union

__all__ = [
    "Event",
    "Scenario",
    "ScenarioError",
    "hook_reward",
    "hook_covered",
    "register_scenario",
    "get_scenario",
    "scenario_names",
    "choose_failures",
    "formed",
    "paper_sphere",
    "paper_box",
    "paper_two_boxes",
    "tunnel_shape",
    "PAPER_SCENARIOS",
    "PRESET_VERSIONS",
    "scenario_fingerprint",
    "EVENT_SCENARIOS",
    "MEDIA",
    "FAILURE_FRACTION",
    "STEPS_PER_PHASE",
]

EVENT_KINDS = ("destroy", "add", "shape")
FAILURE_FRACTION = 0.2
# Steps allowed per phase of a multi-phase preset (max_steps counts the whole episode).
STEPS_PER_PHASE = 20_000
PAPER_SCENARIOS = ("paper-sphere", "paper-sphere-rsc70", "paper-box", "paper-two-boxes")
EVENT_SCENARIOS = ("shape-change", "failures")
# The media of the vehicle presets (paper-sphere-underwater, ...): the double integrator's keys.
# Underwater: a small AUV at the paper's S = 1 m/s; its 0.3 m/s^2 of thrust holds full speed
# against the drag and the 0.2 m/s current (0.2 x (1 + 0.2) = 0.24 m/s^2 needed).
UNDERWATER = dict(dynamics="double-integrator", max_accel=0.3, drag=0.2, current=(0.2, 0.0, 0.0),
                  body_radius=0.5)
# Aerial: a small multirotor (1 m/s^2 of thrust to spare, drag time constant 1/0.3 = 3.3 s) in
# gusts up to 1.5 m/s across and 0.5 m/s vertical, 20 s apart, sweeping the swarm over 120 m;
# full speed into the strongest gust takes 0.3 x (1 + 2.2) = 0.95 m/s^2.
AERIAL = dict(dynamics="double-integrator", max_accel=1.0, drag=0.3,
              current=Gusts(mean=(0.0, 0.0, 0.0), amplitude=(1.5, 1.5, 0.5), period=20.0, length=120.0),
              body_radius=0.25)
MEDIA = {"underwater": UNDERWATER, "aerial": AERIAL}


def paper_box() -> Box:
    """Section 6.1.2: x 300 m, y 200/3 m, z 200/3 m, centred on the leader's origin."""
    return Box((300.0, 200.0 / 3.0, 200.0 / 3.0))


def paper_two_boxes() -> Union:
    """Section 6.1.3: the paper box united with a box x 200/3, y 200/3, z 200 m.

    Both boxes are centred on the origin, so the union is a cross whose arms
    meet where the leader starts.
    """
    return Union([paper_box(), Box((200.0 / 3.0, 200.0 / 3.0, 200.0))])


def tunnel_shape() -> Union:
    """Two 40 m cubes joined by a 12 m x 12 m x 120 m tunnel along x (cf. Figure 1)."""
    return Union([
        Box((40.0, 40.0, 40.0), center=(0.0, 0.0, 0.0)),
        Box((120.0, 12.0, 12.0), center=(80.0, 0.0, 0.0)),
        Box((40.0, 40.0, 40.0), center=(160.0, 0.0, 0.0)),
    ])


def paper_sphere() -> Sphere:
    """Section 6.1.1: a sphere of radius 100 m centred on the leader's origin."""
    return Sphere(100.0)


def _sphere(radius: float) -> Callable[[], Sphere]:
    # A partial of a module-level class, not a lambda: presets must pickle.
    return functools.partial(Sphere, radius)


@dataclass(frozen=True)
class Event:
    """One world event of a scenario's timeline.

    Parameters
    ----------
    kind : {"destroy", "add", "shape"}
        ``"destroy"``: ``fraction`` of the deployed ARs (never the leader, drawn
        so that the survivors stay connected when possible), or the slots in
        ``agents``; ``"add"``: ``count`` reserve ARs near the leader
        (``n_reserve`` slots needed); ``"shape"``: the leader gets ``shape``
        (a Shape, mesh, path, or a callable returning one).
    when : "formed" or float
        ``"formed"``: at the end of the first step in which the current
        formation is complete (no frontierPt left), events one per formation
        in timeline order; a number: at the first step with ``t >= when``
        seconds (applied before the step's observations, as a failure).
    fraction, agents, count, shape
        The event's content (see ``kind``).
    """

    kind: str
    when: float | str = "formed"
    fraction: float = 0.0
    agents: tuple[int, ...] = ()
    count: int = 0
    shape: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in EVENT_KINDS:
            raise ValueError(f"Event kind={self.kind!r} is invalid: allowed one of {list(EVENT_KINDS)}")
        def integer(x: Any) -> bool:
            # int() would turn 2.7 into slot 2 and True into 1.
            return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))

        def real(x: Any) -> bool:
            return (isinstance(x, (int, float, np.integer, np.floating))
                    and not isinstance(x, (bool, np.bool_)))

        def time(x: Any) -> bool:
            # (np.isfinite raises TypeError on an int beyond float, 10**400.)
            try:
                return real(x) and math.isfinite(float(x)) and x >= 0
            except OverflowError:
                return False

        if not ((isinstance(self.when, str) and self.when == "formed") or time(self.when)):
            raise ValueError(f"Event when={self.when!r} is invalid: allowed 'formed' or a time >= 0 s")
        if not real(self.fraction) or not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"Event fraction={self.fraction!r} is invalid: allowed a number in [0, 1]")
        agents = self.agents
        if isinstance(agents, (str, bytes)) or not isinstance(agents, (tuple, list, np.ndarray)) \
                or not all(integer(a) for a in agents):
            raise ValueError(f"Event agents={agents!r} is invalid: allowed a sequence of slot indices (int)")
        if any(int(a) < 1 for a in agents):
            raise ValueError(f"Event agents={agents!r} is invalid: slot indices >= 1 (the leader, slot 0, "
                             "cannot be destroyed)")
        if self.kind == "destroy" and not (0.0 < self.fraction <= 1.0 or len(agents)):
            raise ValueError(f"Event('destroy') needs 0 < fraction <= 1 or agents, got "
                             f"fraction={self.fraction!r}, agents={self.agents!r}")
        if not integer(self.count) or self.count < 0 or (self.kind == "add" and self.count < 1):
            raise ValueError(f"Event({self.kind!r}) count={self.count!r} is invalid: allowed an int "
                             f"{'>= 1' if self.kind == 'add' else '>= 0'}")
        if self.kind == "shape" and self.shape is None:
            raise ValueError("Event('shape') needs shape=")
        object.__setattr__(self, "agents", tuple(int(a) for a in agents))
        object.__setattr__(self, "count", int(self.count))
        if self.when != "formed":
            object.__setattr__(self, "when", float(self.when))  # (np.float32(2.0): its records as JSON)

    def check(self, n_slots: int, n_reserve: int) -> Shape | None:
        """ValueError unless this event can happen in a swarm of ``n_slots`` slots, ``n_reserve``
        of them reserves (its slots exist; a shape resolves), before any episode runs.

        Returns
        -------
        Shape or None
            A "shape" event's shape, resolved (the config checks it further); None for the others.
        """
        bad = [a for a in self.agents if a >= n_slots]
        if bad:
            raise ValueError(f"Event('destroy') agents={self.agents!r}: slots {bad} do not exist "
                             f"(allowed 1..{n_slots - 1})")
        if self.kind == "add" and self.count > n_reserve:
            raise ValueError(f"Event('add') count={self.count} needs n_reserve >= {self.count} "
                             f"(the config has n_reserve={n_reserve})")
        if self.kind == "shape":
            from .geometry import as_shape

            shape = self.shape() if callable(self.shape) and not isinstance(self.shape, Shape) else self.shape
            return as_shape(shape, "Event('shape') shape")
        return None

    @property
    def at_time(self) -> bool:
        return self.when != "formed"


class Scenario:
    """A swarm formation task: configuration, timeline, reward and termination.

    Use it directly (``Scenario("ring", {"shape": ring_mesh, "n_agents": 60},
    [Event("destroy", when=300.0, agents=(5,))])``) or subclass it and
    override the class attributes and hooks; register it with
    :func:`register_scenario` or name it ``"module:Class"``.

    Parameters
    ----------
    name : str, optional
        Default: the class attribute ``name``.
    config : mapping, optional
        SwarmConfig keys; values may be zero-argument callables.
    events : sequence of Event, optional
    """

    name: str = "custom"
    config: Mapping[str, Any] = {}
    events: tuple[Event, ...] = ()

    def __init__(self, name: str | None = None, config: Mapping[str, Any] | None = None,
                 events: Sequence[Event] | None = None):
        if name is not None:
            self.name = str(name)
        if config is not None:
            self.config = dict(config)
        if events is not None:
            self.events = tuple(events)
        bad = [e for e in self.events if not isinstance(e, Event)]
        if bad:
            raise TypeError(f"scenario {self.name!r}: events must be Event objects, got {bad[0]!r}")
        if "scenario" in self.config:
            raise ValueError(f"scenario {self.name!r}: its config cannot name another scenario")

    # --------------------------------------------------------------- config
    def make_config(self) -> dict[str, Any]:
        """The config keys for one env (callables called)."""
        return {k: (v() if callable(v) else v) for k, v in self.config.items()}

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy whose config has ``overrides`` on top (``None`` values are ignored)."""
        return self.with_config({**self.config, **{k: v for k, v in overrides.items()
                                                   if v is not None}})

    def with_config(self, config: Mapping[str, Any]) -> Scenario:
        """A copy (same class, hooks and timeline) with ``config`` as its config."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.config = dict(config)
        return new

    # ---------------------------------------------------------------- hooks
    def reward(self, terms: Mapping[str, float], core: Any) -> float:
        """The team reward of a step from its terms (``reward_coverage``,
        ``reward_disconnect``, ``reward_time``: the config-weighted coverage
        gain, disconnection and time). ``core`` is the
        :class:`~swarm_env.engine.core.SwarmCore` (hidden state: a training signal,
        never an observation). Default: their sum."""
        return terms["reward_coverage"] + terms["reward_disconnect"] + terms["reward_time"]

    def covered(self, info: Mapping[str, Any], core: Any) -> bool:
        """Whether the current formation is complete (default: :func:`formed`). Ends the
        episode (with ``terminate_on_cover``) once the timeline has no "formed" event left."""
        return formed(info)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, events={len(self.events)})"


class ScenarioError(ValueError):
    """A scenario's hook returned a value the env cannot use; the message names the scenario
    and the hook. (The CLI reports it as the user's code when the scenario is theirs.)"""


def hook_reward(sc: Scenario, value: Any) -> float:
    """``sc.reward()``'s ``value`` as a float; :class:`ScenarioError` unless a finite real number
    (float() would read ``"1.5"``, ``True`` or a one-element array as one)."""
    if isinstance(value, (float, int, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_)):
        reward = float(value)
        if math.isfinite(reward):
            return reward
    raise ScenarioError(f"scenario {sc.name!r}: reward() returned {value!r}; allowed a finite number")


def hook_covered(sc: Scenario, value: Any) -> bool:
    """``sc.covered()``'s ``value``; :class:`ScenarioError` unless a bool (a string or a number
    would end the formation by its truth value)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ScenarioError(f"scenario {sc.name!r}: covered() returned {value!r}; allowed a bool")


def formed(info: Mapping[str, Any]) -> bool:
    """No frontierPt left while the sensing ARs touch the shape (Theorem 1), from a team info.

    They touch it by a shapePt or -- for a shape smaller than one ball -- by covering it.
    """
    return info["n_frontier"] == 0 and (info["n_shape_pts"] > 0 or info["coverage"] > 0.0)


def choose_failures(swarm: Any, fraction: float, rng: np.random.Generator,
                    max_tries: int = 1000) -> tuple[np.ndarray, bool]:
    """Pick ``fraction`` of the deployed ARs (never the leader) to destroy.

    Draws are repeated until the surviving ARs are one network (Section 5
    assumes the ARs left in the shape form the tree T). ``swarm`` is a
    :class:`~swarm_env.engine.view.SwarmView`, or an env (or wrapper) whose
    ``unwrapped.view`` it reads.

    Returns
    -------
    slots : (k,) int
        AR slots to destroy (k = round(fraction * deployed), at least 1).
    connected : bool
        Whether the survivors are connected (False only if no draw kept them so).
    """
    from .network import build_network

    w = getattr(getattr(swarm, "unwrapped", swarm), "view", swarm)
    deployed = np.flatnonzero(w.sensing & w.alive)
    k = max(1, int(round(fraction * len(deployed))))
    cand = deployed[deployed != 0]
    k = min(k, len(cand))
    if k == 0:
        return np.zeros(0, dtype=np.intp), True
    pick = cand[:k]
    for _ in range(max_tries):
        pick = np.sort(rng.choice(cand, size=k, replace=False))
        alive = w.alive.copy()
        alive[pick] = False
        if build_network(w.pos, alive, w.r_sc, w.obstacles).n_components == 1:
            return pick, True
    return pick, False


# ------------------------------------------------------------------ registry
_REGISTRY: dict[str, Scenario | type[Scenario]] = {}


def register_scenario(name: str, scenario: Scenario | type[Scenario] | Callable[[], Scenario],
                      replace: bool = False) -> None:
    """Register a scenario (an instance, a Scenario subclass or a factory) under ``name``."""
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"scenario name {name!r} is invalid: allowed a non-empty str without ':'")
    if name in _REGISTRY and not replace:
        raise ValueError(f"scenario {name!r} is already registered (pass replace=True)")
    if not (isinstance(scenario, Scenario) or callable(scenario)):
        raise TypeError(f"register_scenario({name!r}, ...) takes a Scenario, a Scenario subclass or "
                        f"a factory, got {type(scenario).__name__}")
    _REGISTRY[name] = scenario


def scenario_names() -> list[str]:
    """Registered scenario names, sorted."""
    return sorted(_REGISTRY)


def _instance(obj: Any, label: str) -> Scenario:
    sc = obj() if (isinstance(obj, type) or (callable(obj) and not isinstance(obj, Scenario))) else obj
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario={label!r} does not give a swarm_env.Scenario (got "
                        f"{type(sc).__name__})")
    return sc


def get_scenario(spec: Any) -> Scenario:
    """The :class:`Scenario` of a registered name, ``"module:Class"``, class or instance.

    Raises ``ValueError`` naming ``scenario`` for an unknown name or a module
    that cannot be imported, ``TypeError`` for something that is not a scenario.
    """
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, type) and issubclass(spec, Scenario):
        return spec()
    if not isinstance(spec, str):
        raise TypeError(f"scenario={spec!r} is invalid: allowed a registered name, 'module:Class', "
                        "or a swarm_env.Scenario")
    if spec in _REGISTRY:
        sc = _instance(_REGISTRY[spec], spec)
        return sc if sc.name == spec else _renamed(sc, spec)
    module, sep, attr = spec.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"scenario={spec!r} is unknown; allowed: {', '.join(scenario_names())} or "
                         "'module:Class'")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"scenario={spec!r}: module {module!r} could not be imported ({exc})") from None
    try:
        obj = getattr(mod, attr)
    except AttributeError:
        raise ValueError(f"scenario={spec!r}: module {module!r} has no {attr!r}") from None
    return _instance(obj, spec)


def _renamed(sc: Scenario, name: str) -> Scenario:
    new = sc.with_config(sc.config)
    new.name = name
    return new


class _Configs(Mapping):
    """``SCENARIOS``: each registered scenario's config keys, by name (a live view)."""

    def __getitem__(self, name: str) -> Mapping[str, Any]:
        if name not in _REGISTRY:
            raise KeyError(name)
        return get_scenario(name).config

    def __iter__(self) -> Iterator[str]:
        return iter(scenario_names())

    def __len__(self) -> int:
        return len(_REGISTRY)


SCENARIOS: Mapping[str, Mapping[str, Any]] = _Configs()


# ------------------------------------------------------------------- presets
# Each preset's version: a change to a preset's config or timeline gets a new version (a new
# name, ``paper-sphere-v2``) instead of silently changing published numbers; the bare name is
# an alias of the latest. tests/test_scenario.py holds each version's fingerprint.
PRESET_VERSIONS: dict[str, int] = {}


def _preset(name: str, config: dict[str, Any], events: tuple[Event, ...] = (), version: int = 1) -> None:
    sc = Scenario(name, config, events)
    register_scenario(f"{name}-v{version}", sc)
    register_scenario(name, sc)
    PRESET_VERSIONS[name] = version


def _canonical(value: Any) -> str:
    """A text that changes exactly when a preset's value does (factories called, shapes by repr)."""
    if callable(value) and not isinstance(value, type):
        value = value()
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_canonical(v) for v in value) + ")"
    if isinstance(value, np.ndarray):
        return repr(value.tolist())
    return repr(value)


def scenario_fingerprint(spec: Any) -> str:
    """A SHA-256 of a scenario's class, config and timeline: equal fingerprints, equal task."""
    import hashlib

    sc = get_scenario(spec)
    parts = [f"{type(sc).__module__}.{type(sc).__qualname__}"]
    parts += [f"{k}={_canonical(v)}" for k, v in sorted(sc.config.items())]
    parts += [f"event {e.kind} when={e.when!r} fraction={e.fraction!r} agents={e.agents!r} "
              f"count={e.count!r} shape={_canonical(e.shape)}" for e in sc.events]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


_PAPER = dict(r_sc=50.0, n_agents=100, noise=1.0)
_preset("paper-sphere", dict(shape=paper_sphere, **_PAPER))
_preset("paper-sphere-rsc70", dict(shape=paper_sphere, **{**_PAPER, "r_sc": 70.0}))
_preset("paper-box", dict(shape=paper_box, **_PAPER))
_preset("paper-two-boxes", dict(shape=paper_two_boxes, **_PAPER))
# The paper's four with vehicles instead of points (issue 26): same tasks, each medium's dynamics.
for _medium, _keys in MEDIA.items():
    for _name, _shape, _rsc in (("paper-sphere", paper_sphere, 50.0),
                                ("paper-sphere-rsc70", paper_sphere, 70.0),
                                ("paper-box", paper_box, 50.0),
                                ("paper-two-boxes", paper_two_boxes, 50.0)):
        _preset(f"{_name}-{_medium}", dict(shape=_shape, **{**_PAPER, "r_sc": _rsc}, **_keys))
_preset("tunnel", dict(shape=tunnel_shape, r_sc=20.0, n_agents=100, noise=0.5, init_extent=20.0,
                       max_steps=40_000))
_preset("small-sphere", dict(shape=_sphere(40.0), r_sc=25.0, n_agents=30, noise=0.5,
                             init_extent=20.0, max_steps=2_000))
# Small enough to learn on two CPU cores (train.py): 8 ARs start rendezvoused
# at the centre of a 30 m sphere and must spread out without disconnecting.
_preset("curriculum", dict(shape=_sphere(30.0), r_sc=20.0, n_agents=8, noise=0.2,
                           init="rendezvoused", max_steps=60, coverage_samples=4_000,
                           reward_coverage=10.0, reward_disconnect=2.0, reward_time=0.0))
# Sections 6.1.2-6.1.3: the formed sphere becomes the box, then the two boxes.
_preset("shape-change", dict(shape=paper_sphere, **_PAPER, max_steps=3 * STEPS_PER_PHASE),
        (Event("shape", shape=paper_box), Event("shape", shape=paper_two_boxes)))
# Section 5: once the sphere is formed, 20 % of the deployed ARs fail at once.
_preset("failures", dict(shape=paper_sphere, **_PAPER, max_steps=2 * STEPS_PER_PHASE),
        (Event("destroy", fraction=FAILURE_FRACTION),))
