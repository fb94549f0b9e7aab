"""The trained models that ship with the package, each in a folder of its own.

Every folder holds ``model.zip`` (a stable-baselines3 PPO model written by
``train.py``), ``README.md`` (its model card: what it is, how it was trained,
the command, the held-out results and the episode cap they were scored with)
and the JSON files the card's figures come from. The wheel carries them as
package data, so a shipped model is found by name in an installed copy as in
the repository: ``evaluate.py --policy ppo --model paper-sphere-bc``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["MODELS_DIR", "model_names", "model_path"]

MODELS_DIR = Path(__file__).resolve().parent
"""The folder of the shipped models (``swarm_env/models/`` in the repository)."""


def model_names() -> list[str]:
    """Names of the shipped models, sorted.

    Returns
    -------
    names : list of str
        Each is a folder of :data:`MODELS_DIR` that holds a ``model.zip``.
    """
    return sorted(p.parent.name for p in MODELS_DIR.glob("*/model.zip"))


def model_path(name: str) -> Path:
    """The ``model.zip`` of a shipped model.

    Parameters
    ----------
    name : str
        One of :func:`model_names` (e.g. ``"paper-sphere-bc"``).

    Returns
    -------
    path : pathlib.Path
        The model file inside the installed package.

    Raises
    ------
    ValueError
        If no shipped model has that name.
    """
    path = MODELS_DIR / str(name) / "model.zip"
    if str(name) not in model_names():
        raise ValueError(f"model={name!r} is not a shipped model: one of {model_names()}")
    return path
