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
import importlib.util
import os
import sys
from collections.abc import Iterator, Mapping
from types import ModuleType
from typing import Any

__all__ = ["PROVIDERS", "POLICIES", "register_policy", "policy_names", "policy_class", "make_policy",
           "split_target", "import_module_of"]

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


def split_target(target: str) -> tuple[str, str] | None:
    """``(module, attribute)`` of a ``"module:Class"`` or ``"path/to/file.py:Class"`` spec, else None.

    The attribute is what follows the last ``:`` (so a Windows path ``C:\\x\\f.py:Cls``
    splits at its second colon).
    """
    module, sep, attr = target.rpartition(":")
    if not (sep and module and attr):
        return None
    return module, attr


def _is_path(module: str) -> bool:
    return module.endswith(".py") or "/" in module or os.sep in module


def _in_cwd(module: str) -> str | None:
    """The current directory, when ``module`` (``a`` or ``a.b``) is a file or package there."""
    cwd = os.getcwd()
    base = os.path.join(cwd, *module.split("."))
    if os.path.isfile(base + ".py") or os.path.isfile(os.path.join(base, "__init__.py")):
        return cwd
    return None


def import_module_of(module: str, what: str) -> ModuleType:
    """Import a user's module by name or file path, looking in the current directory first.

    ``my_file`` is found as ``./my_file.py`` whatever script runs the command
    (``swarm-env evaluate``, ``python path/to/evaluate.py`` and
    ``python -m swarm_env.evaluate`` alike), then on ``sys.path``;
    ``path/to/file.py`` is loaded from that file (its folder added to
    ``sys.path``, so its own imports of sibling files work, as for a script).

    Parameters
    ----------
    module : str
        A dotted module name, or a path ending in ``.py``.
    what : str
        The spec for messages, e.g. ``"policy 'my_file:P'"``.

    Returns
    -------
    module

    Raises
    ------
    ValueError
        When the module or file is not found, naming where it looked. Errors
        raised by the module's own code (a ``SyntaxError``, an import it lacks)
        propagate unchanged, except a missing import, a ``ValueError`` naming it.
    """
    if _is_path(module):
        path = os.path.abspath(module)
        if not os.path.isfile(path):
            raise ValueError(f"{what}: file {module!r} does not exist (looked at {path})")
        name = os.path.splitext(os.path.basename(path))[0]
        folder = os.path.dirname(path)
        if folder not in sys.path:
            sys.path.insert(0, folder)  # its sibling imports, and pickling by module name
        old = sys.modules.get(name)
        old_file = getattr(old, "__file__", None)
        if old is not None and old_file and os.path.exists(old_file) and os.path.samefile(old_file, path):
            return old
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ValueError(f"{what}: {module!r} is not a Python file")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        return mod
    cwd = _in_cwd(module)
    if cwd is not None and cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)  # as `python -m` would have it
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        itself = exc.name is None or module == exc.name or module.startswith(exc.name + ".")
        if not itself:  # the module was found, but an import of its own failed
            raise ValueError(f"{what} could not be loaded ({module}): {exc}") from None
        raise ValueError(f"{what} could not be loaded ({module}): no module {module!r} in the current "
                         f"directory ({os.getcwd()}) or on the Python path; give path/to/file.py:Class "
                         "for a file elsewhere") from None


def policy_names() -> list[str]:
    """The registered names, in registration order (``paper`` first, then the baselines)."""
    return list(POLICIES)


def policy_class(name: str) -> type:
    """The class behind a registered name or a ``"module:Class"`` spec (imported now).

    Parameters
    ----------
    name : str
        A name of :func:`policy_names`, ``"module:Class"`` for any importable class
        (``module`` looked for in the current directory first), or
        ``"path/to/file.py:Class"``.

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
    parts = split_target(target)
    if parts is None:
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(registry)}, or module:Class")
    module, cls = parts
    mod = import_module_of(module, f"policy {name!r}")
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
