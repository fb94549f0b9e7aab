"""Wrappers around :class:`swarm_env.SwarmEnv`, one concern each.

* :class:`MetricsRecorder` (``metrics.py``): episode metrics for any policy.
* ``flatten.py`` and ``single_agent.py``: flat-array and Gymnasium single-agent
  views; their public names (``__all__``) are re-exported here when present.
"""

from __future__ import annotations

import importlib

from .metrics import MetricsRecorder

__all__ = ["MetricsRecorder"]

for _name in ("flatten", "single_agent"):
    try:
        _module = importlib.import_module(f"{__name__}.{_name}")
    except ModuleNotFoundError as _exc:
        # Only a missing module is optional; an import error inside one is a bug to surface.
        if _exc.name != f"{__name__}.{_name}":
            raise
        continue
    for _attr in getattr(_module, "__all__", ()):
        globals()[_attr] = getattr(_module, _attr)
        __all__.append(_attr)

del _name
