"""Shapes the leader starts outside of (issue 13): the metrics' move counts and the controllers.

The paper's scenarios all contain the leader's start; on these the leader's
Section 4.2 approach moves the whole gathered swarm first.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from swarm_env.evaluate import run_episode
from swarm_env.geometry import Box, Sphere


def _ring() -> trimesh.Trimesh:
    """A ring (annulus) around the leader's start: its hole (30 m) is wider than r_sc (20 m)."""
    return trimesh.creation.annulus(r_min=30.0, r_max=50.0, height=16.0)


RING = dict(n_agents=40, r_sc=20.0, noise=0.5, coverage_samples=2000, max_steps=8000)


def test_the_ring_does_not_contain_the_leaders_start():
    ring = _ring()
    assert not ring.contains(np.zeros((1, 3)))[0]
    # The leader's senseSphere (r_sc) reaches no point of the ring: it must approach.
    assert np.min(np.linalg.norm(ring.vertices[:, :2], axis=1)) > RING["r_sc"]


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_counts_formation_moves_apart_from_the_leaders_approach(seed):
    rec = run_episode("paper", dict(RING, shape=_ring()), seed=seed)
    assert rec["outcome"] == "formed" and rec["coverage"] >= 0.99
    assert rec["connected_all_steps"]
    # Every AR followed the leader's approach ...
    assert rec["ars_moved_total"] == RING["n_agents"]
    # ... but only the deployed followers maneuvered for the shape (Algorithm 1
    # sends one AR per deployment; the leader deploys where it stopped).
    assert rec["ars_moved"] == rec["ars_deployed"] - 1
    assert rec["ars_deployed"] < RING["n_agents"] - 5


def _wide_ring() -> trimesh.Trimesh:
    """A wider ring (hole 60 m, r_sc 30 m): the concurrent plan's trains are long here."""
    return trimesh.creation.annulus(r_min=60.0, r_max=100.0, height=30.0)


@pytest.mark.parametrize("shape, n, r_sc, seeds", [
    (_wide_ring, 80, 30.0, (1, 2, 3)),
    (_ring, 40, 20.0, (0, 1)),
])
def test_concurrent_stays_connected_on_shapes_the_leader_starts_outside_of(shape, n, r_sc, seeds):
    for seed in seeds:
        rec = run_episode("concurrent", dict(shape=shape(), n_agents=n, r_sc=r_sc, noise=1.0,
                                             coverage_samples=2000, max_steps=20000), seed=seed)
        assert rec["outcome"] == "formed" and rec["coverage"] >= 0.99, (seed, rec["coverage"])
        assert rec["connected_all_steps"], (seed, rec["min_connected_fraction"])
        assert rec["ars_moved"] <= rec["ars_deployed"] + 1 < n


# A box and a sphere beside the leader's start (r_sc = 25 m, 1 m noise): on the
# approach some followers trail the leader by more than r_sc / 2.
BESIDE = [(Box((60.0, 60.0, 60.0), center=(90.0, 0.0, 0.0))),
          (Sphere(40.0, (0.0, 0.0, 100.0)))]


@pytest.mark.parametrize("shape", BESIDE, ids=["box", "sphere"])
def test_both_controllers_on_shapes_beside_the_leader(shape):
    assert not shape.contains(np.zeros((1, 3)))[0]
    cfg = dict(shape=shape, n_agents=60, r_sc=25.0, noise=1.0, coverage_samples=2000,
               max_steps=20000)
    for policy in ("paper", "concurrent"):
        for seed in (0, 1):
            rec = run_episode(policy, cfg, seed=seed)
            assert rec["outcome"] == "formed" and rec["coverage"] >= 0.99, (policy, seed)
            assert rec["connected_all_steps"], (policy, seed, rec["min_connected_fraction"])
            assert rec["ars_moved_total"] == 60
            if policy == "paper":
                assert rec["ars_moved"] == rec["ars_deployed"] - 1, (seed, rec["ars_moved"])
            else:
                assert abs(rec["ars_moved"] - rec["ars_deployed"]) <= 1
