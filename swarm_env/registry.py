"""Controllers by name: the one registry that :mod:`swarm_env.policies` and :mod:`swarm_env.baselines` fill.

Each provider package registers its own controllers when it is imported
(``register_policy("gas", "swarm_env.baselines.gas:GasPolicy")``), by a
``"module:Class"`` string: the class's module, and its optional extras
(torch, Ray), are imported only when that policy is made. The registry
imports the providers of :data:`PROVIDERS` itself on the first look-up, so
``policies`` need not name ``baselines`` (which builds on ``policies.base``)
and neither package imports the other's modules to be listed.

Examples
--------
>>> from swarm_env.registry import make_policy, policy_names
>>> policy_names()[:3]
['paper', 'random', 'gas']
>>> make_policy("gas").name
'gas'
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any

__all__ = ["PROVIDERS", "POLICIES", "register_policy", "policy_names", "policy_class", "make_policy"]

# Packages whose import registers their controllers, in the order ``policy_names()`` lists them.
PROVIDERS: tuple[str, ...] = ("swarm_env.policies", "swarm_env.baselines")

_ENTRIES: dict[str, str] = {}
_loaded = False


def _load_providers() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True  # first: a provider that looks a name up while it is imported does not recurse
    for package in PROVIDERS:
        importlib.import_module(package)


class _Registry(Mapping[str, str]):
    """``name -> "module:Class"``, read-only; the providers are imported on first access."""

    def __getitem__(self, name: str) -> str:
        _load_providers()
        return _ENTRIES[name]

    def __iter__(self) -> Iterator[str]:
        _load_providers()
        return iter(list(_ENTRIES))

    def __len__(self) -> int:
        _load_providers()
        return len(_ENTRIES)

    def __repr__(self) -> str:
        return f"POLICIES({dict(self)!r})"


#: Every registered controller, ``name -> "module:Class"`` (a read-only view of the registry).
POLICIES: Mapping[str, str] = _Registry()


def register_policy(name: str, target: str, *, replace: bool = False) -> None:
    """Register a controller class under ``name``.

    Parameters
    ----------
    name : str
        The name ``make_policy`` and ``evaluate.py --policy`` take; no ``:``.
    target : str
        ``"package.module:Class"``, imported only when the policy is made.
    replace : bool
        Allow a name that is already registered to point elsewhere.

    Raises
    ------
    ValueError
        For a malformed name or target, or a name registered to another target.
    """
    if not isinstance(name, str) or not name or ":" in name or name != name.strip():
        raise ValueError(f"policy name {name!r} is invalid: allowed a non-empty string without ':'")
    module, sep, cls = target.partition(":") if isinstance(target, str) else ("", "", "")
    if not (module and sep and cls):
        raise ValueError(f"policy {name!r}: target {target!r} is invalid: allowed 'module:Class'")
    old = _ENTRIES.get(name)
    if old is not None and old != target and not replace:
        raise ValueError(f"policy {name!r} is already registered as {old!r}: pass replace=True")
    _ENTRIES[name] = target


def policy_names() -> list[str]:
    """The registered names, in registration order (``paper`` first, then the baselines)."""
    return list(POLICIES)


def policy_class(name: str) -> type:
    """The class behind a registered name or a ``"module:Class"`` spec (imported now).

    Parameters
    ----------
    name : str
        A name of :func:`policy_names`, or ``"module:Class"`` for any importable class.

    Returns
    -------
    type
        The controller class (not instantiated).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the registered ones), or a spec
        whose module cannot be imported or has no such class.
    """
    registry = POLICIES
    target = registry.get(name, name)
    module, sep, cls = target.partition(":")
    if not (sep and module and cls):
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(registry)}, or module:Class")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"policy {name!r} could not be loaded ({module}): {exc}") from None
    try:
        return getattr(mod, cls)
    except AttributeError:
        raise ValueError(f"policy {name!r}: module {module} has no {cls}") from None


def make_policy(name: str, **kwargs: Any) -> Any:
    """Instantiate a registered policy (or ``"module:Class"``) with ``kwargs``.

    Raises
    ------
    ValueError
        As :func:`policy_class`: an unknown name, listing the registered ones.
    """
    return policy_class(name)(**kwargs)
