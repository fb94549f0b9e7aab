"""The dense proximity update when few ARs moved (``kernels/proximity.py``: ``proximity_few``).

Algorithm 1 moves one AR at a time, so most dense updates rescan only the rows a move can
change. Every result of such an update, and every array it writes (the scratch of the
adjacency past its end, the squared distances, the recorded positions), must be the bytes of
the full all-pairs update: here the two are run side by side from the same state over
sequences of steps that move 1 to ``FEW_MAX`` ARs (lattice positions for exact ties, moves
across the closeAR and neighbour bounds, swarms with dead slots), and compared after each.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from swarm_env import _kernels
from swarm_env.engine.proximity import Proximity
from swarm_env.kernels.proximity import FEW_MAX


def _full_update(pos: np.ndarray, alive: np.ndarray, rec: tuple) -> tuple:
    """The update before proximity_few: record_changes, proximity_all, proximity_changes."""
    (p_pos, p_alive, k, t_close, t_nb, t_edge, hint, d2, buf, close_idx, _valid, close_nb, indptr0,
     indices0) = rec
    n = len(pos)
    changed = _kernels.record_changes(pos, alive, p_pos, p_alive)
    if len(changed) == 0:
        none = np.zeros((0, k), bool)
        return changed, hint, none, none, np.zeros(0, np.int32), np.zeros(0, np.int32), False, False, buf
    a = np.flatnonzero(alive).astype(np.int64)
    m = len(a)
    idx = hint.copy()
    near = np.empty((n, k), bool)
    indptr = np.empty(n + 1, np.int32)
    if len(buf) < m * m:
        buf = np.zeros(m * m, np.int32)
    _kernels.proximity_all(pos, a, k, t_close, t_nb, t_edge, idx, d2, near, indptr, buf)
    cc, sc = _kernels.proximity_changes(idx, close_idx, near, close_nb, indptr, indptr0, buf, indices0)
    indices = buf[:indptr[n]].copy() if sc else np.zeros(0, np.int32)
    valid = idx >= 0 if cc else np.zeros((0, k), bool)
    return changed, idx, near, valid, indptr, indices, cc, sc, buf


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _check_step(prox: Proximity, pos: np.ndarray, alive: np.ndarray) -> None:
    ref = copy.deepcopy(prox)
    rec_ref = ref.dense_record()
    want = _full_update(pos, alive, rec_ref)
    rec = prox.dense_record()
    got = _kernels.proximity_dense(pos, alive, rec)
    names = ("changed", "idx", "near", "valid", "indptr", "indices", "close_changed", "csr_changed")
    for name, g, w in zip(names, got[:8], want[:8]):
        assert _same(g, w), name
    # The adjacency scratch (past the adjacency too), and the arrays written in place.
    assert _same(got[8], want[8]), "buf"
    for name, g, w in (("p_pos", rec[0], rec_ref[0]), ("p_alive", rec[1], rec_ref[1]),
                       ("d2", rec[7], rec_ref[7])):
        assert _same(g, w), name
    prox.commit(*got)


@pytest.mark.parametrize("seed", range(12))
def test_few_movers_update_is_the_full_update_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 90))
    k = int(rng.integers(1, 9))
    r_sc = float(rng.uniform(8.0, 30.0))
    lattice = seed % 3 == 0
    if lattice:
        side = int(np.ceil(n ** (1 / 3)))
        g = np.arange(side) * 10.0
        pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)[:n].copy()
        r_sc = 10.0 * float(rng.choice([1.0, 1.5, 2.0]))
    else:
        pos = rng.uniform(-40.0, 40.0, (n, 3))
    alive = rng.random(n) < (0.7 if seed % 2 else 1.0)
    alive[0] = True
    prox = Proximity(n, r_sc, k)
    _check_step(prox, pos, alive)  # the first update: all of them
    few = 0
    for _ in range(40):
        live = np.flatnonzero(alive)
        movers = rng.choice(live, size=min(len(live), int(rng.integers(1, FEW_MAX + 1))),
                            replace=False)
        pos = pos.copy()
        if lattice:
            # Whole lattice steps: the moved ARs tie with others, exactly.
            pos[movers] += 10.0 * rng.integers(-1, 2, (len(movers), 3))
        else:
            pos[movers] += rng.normal(scale=rng.choice([0.5, 5.0, 20.0]), size=(len(movers), 3))
        _check_step(prox, pos, alive)
        few += len(live) >= 2
    assert few  # (the few-movers path ran)


def test_more_movers_or_a_death_take_the_full_update():
    rng = np.random.default_rng(5)
    n = 40
    pos = rng.uniform(-30.0, 30.0, (n, 3))
    alive = np.ones(n, bool)
    prox = Proximity(n, 20.0, 6)
    _check_step(prox, pos, alive)
    pos = pos.copy()
    pos[: FEW_MAX + 1] += 3.0  # one mover more than the few
    _check_step(prox, pos, alive)
    alive = alive.copy()
    alive[7] = False  # a death with one mover
    pos = pos.copy()
    pos[3] += 1.0
    _check_step(prox, pos, alive)
    pos = pos.copy()
    pos[9] += 2.0  # then one mover again, the dead slot staying dead
    _check_step(prox, pos, alive)
