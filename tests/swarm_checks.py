"""Helpers shared by the input-check and fuzz tests: the full state of a swarm, odd shapes."""

from __future__ import annotations

import pickle

import numpy as np
import trimesh

from swarm_env import Sphere

__all__ = ["Hollow", "tiny_mesh", "snapshot", "assert_same"]


class Hollow(Sphere):
    """A shape with nothing inside: no coverage sample can be drawn in it (a microscopic mesh
    fails the same way)."""

    def contains(self, points: np.ndarray) -> np.ndarray:
        return np.zeros(len(points), bool)


def tiny_mesh() -> trimesh.Trimesh:
    """An icosphere of radius 1e-6 m: watertight, but too small for trimesh's ray test."""
    return trimesh.creation.icosphere(subdivisions=3, radius=1e-6)


def snapshot(view, state: np.ndarray, core) -> dict:
    """Everything a swarm shows: every property of its view, its state(), its generator."""
    snap = {"state()": state.copy(), "rng": core.rng.bit_generator.state}
    for name in dir(type(view)):
        if not name.startswith("_") and isinstance(getattr(type(view), name), property):
            snap[name] = pickle.dumps(getattr(view, name))
    snap["alive_names()"] = list(view.alive_names())
    return snap


def assert_same(before: dict, after: dict) -> None:
    """Two :func:`snapshot` equal, naming what changed."""
    assert before.keys() == after.keys()
    changed = [k for k in before if not (np.array_equal(before[k], after[k])
                                         if isinstance(before[k], np.ndarray) else before[k] == after[k])]
    assert not changed, f"changed by the refused call: {changed}"
