"""The distributed BFS of Section 4.1 as the robots would run it: hop-count messages over lossy, slow links.

The paper computes hop counts and BFS parents by message passing and assumes
the messages arrive, at once (Section 4.1). :class:`DistributedBFS` simulates
that message passing one round per step: every AR broadcasts its current hop
count to its neighbours; a message is lost on a link with probability
``message_loss`` and arrives ``message_delay`` steps after it was sent; every
AR then takes one more than the least count it heard. Hop counts are thus
stale and, while the network changes, inconsistent, as on robots. The exact
BFS (:func:`swarm_env.kernels.bfs`) stays the simulator's truth (metrics,
``state()``).
"""

from __future__ import annotations

import numpy as np

from .. import _kernels as _k

__all__ = ["DistributedBFS"]


class DistributedBFS:
    """Hop counts and parents of one BFS tree (leader or frontier) by message passing.

    Every AR remembers the hop count it last heard from each neighbour (a
    robot's neighbour table): a lost message leaves that entry stale, a link
    that has just formed starts unheard, a broken one is forgotten.

    Parameters
    ----------
    n_slots : int
    delay : int
        Steps from sending a hop count to its arrival, >= 0.
    p_loss : float
        Probability that a message is lost on a link in a step, in [0, 1).

    Attributes
    ----------
    hops, parent : (n_slots,) int64
        What each AR believes: its hop count (``-1`` unreachable) and parent
        (``-1`` none), after the last round.
    rounds : int
        Rounds run since :meth:`start`.
    """

    def __init__(self, n_slots: int, delay: int, p_loss: float):
        self.n_slots = n_slots
        self.delay = int(delay)
        self.p_loss = float(p_loss)
        # Ring of the counts sent in the last delay + 1 rounds, one row per round.
        self._sent = np.full((self.delay + 1, n_slots), -1, np.int64)
        self.hops = np.full(n_slots, -1, np.int64)
        self.parent = np.full(n_slots, -1, np.int64)
        self._indptr = np.zeros(n_slots + 1, np.int64)
        self._indices = np.zeros(0, np.int64)
        self._heard = np.zeros(0, np.int64)
        self.rounds = 0

    def start(self, hops: np.ndarray, parent: np.ndarray, indptr: np.ndarray | None = None,
              indices: np.ndarray | None = None) -> None:
        """Begin from settled values, as if the network had run long before t = 0.

        Parameters
        ----------
        hops, parent : (n_slots,) int
            The settled counts and parents (the exact BFS).
        indptr, indices : CSR arrays, optional
            The graph they were settled on: every AR has heard each neighbour's
            count. Without them the neighbour tables start empty.
        """
        self.hops = np.array(hops, dtype=np.int64)
        self.parent = np.array(parent, dtype=np.int64)
        self._sent[:] = self.hops
        if indptr is None or indices is None:
            self._indptr = np.zeros(self.n_slots + 1, np.int64)
            self._indices = np.zeros(0, np.int64)
            self._heard = np.zeros(0, np.int64)
        else:
            self._indptr, self._indices = indptr, indices
            self._heard = self.hops[indices]
        self.rounds = 0

    def round(self, indptr: np.ndarray, indices: np.ndarray, is_root: np.ndarray,
              alive: np.ndarray, lost_u: np.ndarray) -> None:
        """One step of message passing over the current neighbour graph.

        Parameters
        ----------
        indptr : (n_slots + 1,) int
        indices : (nnz,) int
            The neighbour graph (CSR, symmetric, each row by increasing index).
        is_root : (n_slots,) bool
            The roots (hop count 0): the leader, or the frontierPt holders.
        alive : (n_slots,) bool
        lost_u : (nnz,) float64
            Uniform draws per directed link, shared by the trees (one message
            carries both hop counts); ignored when ``p_loss`` is 0.
        """
        if indptr is not self._indptr or indices is not self._indices:
            self._heard = _k.remap_links(self._indptr, self._indices, self._heard, indptr,
                                         indices, -1)
            self._indptr, self._indices = indptr, indices
        d1 = self.delay + 1
        sending = self._sent[self.rounds % d1]
        sending[:] = self.hops
        # A root knows it is one: it sends 0 from the round it became a root.
        sending[is_root] = 0
        # With delay d the message read now left its sender d rounds ago.
        sent = self._sent[(self.rounds - self.delay) % d1]
        hops = np.empty(self.n_slots, np.int64)
        parent = np.empty(self.n_slots, np.int64)
        _k.message_bfs_round(indptr, indices, is_root, alive, sent, lost_u, self.p_loss,
                             self.n_slots - 1, self._heard, hops, parent)
        self.hops, self.parent = hops, parent
        self.rounds += 1
