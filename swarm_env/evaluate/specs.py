"""Scenarios and policies by name: what ``--scenario`` and ``--policy`` accept, constructed."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from typing import Any

from swarm_env.scenario import EVENT_SCENARIOS, PAPER_SCENARIOS, Scenario, get_scenario, scenario_names

from ._util import InputError, user_traceback

__all__ = ["scenario_choices", "make_scenario", "as_scenario", "policy_class", "resolve_policy",
           "policy_label", "takes_model"]


def scenario_choices() -> list[str]:
    """Every name ``--scenario`` accepts (besides ``all`` and ``module:Class``), paper ones first."""
    return list(dict.fromkeys([*PAPER_SCENARIOS, *EVENT_SCENARIOS, *scenario_names()]))


def make_scenario(name: str) -> Scenario:
    """The :class:`~swarm_env.Scenario` of a registered name, ``module:Class`` or ``path/to/file.py:Class``.

    A user's module is looked for in the current directory first
    (:func:`swarm_env.registry.import_module_of`).

    Raises
    ------
    InputError
        For an unknown name, a module not found (saying where it looked) or an
        attribute it lacks. An exception of the user's own code (a
        ``SyntaxError``, a constructor that raises) propagates: the CLI shows
        its traceback and exits 3.
    """
    from swarm_env.registry import import_module_of, split_target

    if name in scenario_names():
        return get_scenario(name)
    parts = split_target(name)
    if parts is None:
        raise InputError(f"unknown scenario {name!r}; allowed: {', '.join(scenario_choices())}, "
                         "module:Class, path/to/file.py:Class or all")
    module, attr = parts
    try:
        mod = import_module_of(module, f"scenario {name!r}")
        return get_scenario(f"{mod.__name__}:{attr}")
    except (ValueError, TypeError) as exc:
        if user_traceback(exc) is not None:
            raise
        raise InputError(str(exc)) from None


def as_scenario(spec: Any) -> Scenario:
    """A :class:`~swarm_env.Scenario` from a name, Scenario (or class), SwarmConfig or dict of config keys."""
    from swarm_env.config import SwarmConfig

    if isinstance(spec, (Scenario, type)):
        return get_scenario(spec)
    if isinstance(spec, str):
        return make_scenario(spec)
    if isinstance(spec, SwarmConfig):
        cfg = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec) if f.name != "scenario"}
        return Scenario(spec.scenario.name if spec.scenario is not None else "custom", cfg,
                        spec.scenario.events if spec.scenario is not None else ())
    if isinstance(spec, Mapping):
        cfg = dict(spec)
        base = cfg.pop("scenario", None)
        if base is None:
            return Scenario("custom", cfg)
        return make_scenario(base).with_overrides(**cfg) if isinstance(base, str) else \
            get_scenario(base).with_overrides(**cfg)
    raise TypeError(f"scenario must be a name, Scenario, SwarmConfig or dict of config keys, got "
                    f"{type(spec).__name__}")


def policy_class(name: str) -> type:
    """Import the class behind a registry name or a ``module:Class`` spec (:mod:`swarm_env.registry`).

    Raises
    ------
    InputError
        For an unknown name (listing the registered ones), a module that does
        not import or a class it lacks.
    """
    from swarm_env import registry

    if ":" not in registry.POLICIES.get(name, name):
        raise InputError(f"unknown policy {name!r}; allowed: {', '.join(registry.POLICIES)}, all, or "
                         "module:Class")
    try:
        return registry.policy_class(name)
    except ValueError as exc:
        if user_traceback(exc) is not None:
            raise  # the user's module raised it while imported: shown with its traceback
        raise InputError(str(exc)) from None


def resolve_policy(name: str, model: str | None = None) -> Any:
    """Construct a policy by registry name (or ``module:Class``), passing ``model`` if it takes one."""
    cls = policy_class(name)
    kwargs: dict[str, Any] = {}
    if model is not None:
        try:
            params = inspect.signature(cls).parameters
        except (TypeError, ValueError):
            params = {}
        key = next((k for k in ("model", "model_path", "path") if k in params), None)
        if key is None:
            raise InputError(f"policy {name!r} takes no model file; drop --model")
        kwargs[key] = model
    if not callable(cls):
        raise InputError(f"policy {name!r} is {type(cls).__name__}, not a class: allowed a policy class")
    try:
        policy = cls(**kwargs)
    except (ValueError, OSError) as exc:
        if user_traceback(exc) is not None:
            raise
        raise InputError(f"policy {name!r}: {exc}") from None
    except TypeError as exc:
        if user_traceback(exc) is not None:
            raise
        if model is None and "model" in str(exc):
            raise InputError(f"policy {name!r} needs --model PATH ({exc})") from None
        raise InputError(f"policy {name!r} could not be constructed: {exc}") from None
    missing = [m for m in ("reset", "act") if not callable(getattr(policy, m, None))]
    if missing:
        raise InputError(f"policy {name!r} has no {' or '.join(m + '()' for m in missing)} method: allowed "
                         "a controller with reset(env, seed) and act(observations) "
                         "(e.g. a swarm_env.policies.Policy)")
    return policy


def policy_label(policy: Any, name: str | None) -> str:
    """The name records give a policy: ``name`` if given, else its ``name`` attribute or class name."""
    if name is not None:
        return name
    label = getattr(policy, "name", None)
    return label if isinstance(label, str) and label != "policy" else type(policy).__name__


def takes_model(name: str) -> bool:
    """Whether the policy's class takes a model file (a ``model``, ``model_path`` or ``path`` argument)."""
    try:
        cls = policy_class(name)
    except InputError:
        return False
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):  # not a class, or a builtin without a signature
        return False
    return any(k in params for k in ("model", "model_path", "path"))
