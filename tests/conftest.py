"""Shared fixtures for the swarm_env test suite.

Everything here is cheap: small swarms, few coverage samples, meshes written
once per session. Tests compare against independent computations (brute force
loops, networkx, analytic formulas), never against the code under test.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable

# The fused step from the first step of every test, whatever the cache holds (a test
# that checks a path must not depend on whether a background compile has finished);
# tests/test_background_compile.py runs its interpreters without it.
os.environ["SWARM_ENV_BACKGROUND_COMPILE"] = "0"

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env.geometry import Box, Sphere

# Formats trimesh writes and reads back as a single watertight mesh.
MESH_FORMATS = ("stl", "obj", "ply", "off", "glb")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20220322)


@pytest.fixture(scope="session")
def mesh_files(tmp_path_factory) -> dict[str, dict[str, str]]:
    """Mesh files of a sphere (r = 10 at (1, 2, 3)) and a box (4 x 6 x 8 at (-1, 0, 2)).

    Returns ``{"sphere": {fmt: path}, "box": {fmt: path}}`` for every format in
    :data:`MESH_FORMATS`.
    """
    root = tmp_path_factory.mktemp("meshes")
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    sphere.apply_translation((1.0, 2.0, 3.0))
    box = trimesh.creation.box(extents=(4.0, 6.0, 8.0))
    box.apply_translation((-1.0, 0.0, 2.0))
    out: dict[str, dict[str, str]] = {"sphere": {}, "box": {}}
    for name, mesh in (("sphere", sphere), ("box", box)):
        for fmt in MESH_FORMATS:
            path = root / f"{name}.{fmt}"
            mesh.export(path)
            out[name][fmt] = str(path)
    return out


@pytest.fixture(scope="session")
def primitive_twins() -> dict[str, object]:
    """The analytic shapes matching :func:`mesh_files` (the icosphere is inscribed)."""
    return {"sphere": Sphere(10.0, (1.0, 2.0, 3.0)), "box": Box((4.0, 6.0, 8.0), (-1.0, 0.0, 2.0))}


@pytest.fixture
def small_env_kwargs() -> dict:
    """A fast configuration: 12 ARs around a 40 m sphere, 2,000 coverage samples."""
    return dict(scenario="small-sphere", n_agents=12, coverage_samples=2000)


@pytest.fixture
def make_env() -> Callable[..., swarm_env.SwarmEnv]:
    """Factory for ParallelEnvs that are closed at teardown."""
    envs = []

    def factory(**kwargs):
        env = swarm_env.parallel_env(**kwargs)
        envs.append(env)
        return env

    yield factory
    for env in envs:
        env.close()


@pytest.fixture
def random_actions() -> Callable[..., dict]:
    """``random_actions(env, rng)``: a uniform action in [-1, 1]^5 for every agent in env.agents."""

    def draw(env, rng: np.random.Generator) -> dict[str, np.ndarray]:
        a = rng.uniform(-1.0, 1.0, size=(len(env.agents), 5)).astype(np.float32)
        return {agent: a[k] for k, agent in enumerate(env.agents)}

    return draw


@pytest.fixture
def still_actions() -> Callable[..., dict]:
    """``still_actions(env, sensor=0.0, **per_agent)``: zero velocity, given sensor command."""

    def make(env, sensor: float = 0.0) -> dict[str, np.ndarray]:
        act = np.zeros(5, np.float32)
        act[3] = sensor
        return {agent: act.copy() for agent in env.agents}

    return make


@pytest.fixture
def no_warnings():
    """Turn every warning raised inside the block into an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.fixture
def vector_actions() -> Callable[..., np.ndarray]:
    """``run(factory, steps, seed, **config)``: the (steps, B, n_slots, 5) actions a
    VectorPolicy of ``factory`` takes on a 2-swarm vector env reset with ``seed``."""

    def run(factory: Callable, steps: int, seed: int, **config) -> np.ndarray:
        from swarm_env.policies import VectorPolicy

        venv = swarm_env.vector_env(num_envs=2, **config)
        obs, infos = venv.reset(seed=seed)
        pol = VectorPolicy(factory)
        pol.reset(venv, seed=seed)
        acts = []
        for _ in range(steps):
            a = pol.act(obs, infos)
            acts.append(a.copy())
            obs, _, _, _, infos = venv.step(a)
        venv.close()
        return np.stack(acts)

    return run
