"""A permutation-invariant features extractor over the closeARs (deep sets), for SB3 policies.

An AR's flat observation (:class:`~swarm_env.wrappers.flatten.ObsFlattener`)
holds its K closeARs as K rows of the same features -- relative position,
mask, hop counts, flags -- in nearest-first order. An MLP on the flat vector
must learn the same function K times and reads "the 3rd nearest closeAR" as a
different input from "the 4th". :class:`CloseARSetExtractor` applies one
shared network phi to every closeAR row, pools the rows the mask marks as real
(mean and max, Zaheer et al. 2017), and joins the pooled vector with the AR's
other inputs (own state, BFS parents, frontierPt mask, the leader's
broadcast): the result does not depend on the order of the closeARs and has
the same weights for any K.

The extractor needs the flat layout (``ObsFlattener.layout``); ``train.py
--extractor deepsets`` passes it in ``policy_kwargs``, so a saved model.zip
rebuilds the same network on load.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["CloseARSetExtractor", "ROW_KEYS", "extractor_kwargs"]

# Observation keys with one row per closeAR (``close_id``, a slot number, is left out).
ROW_KEYS = ("close_rel", "close_hops", "close_flags")
# Hop counts enter divided by this (they grow with the swarm; -1 is "unreachable").
HOP_SCALE = 8.0


def extractor_kwargs(layout: Sequence[tuple[str, int, int, tuple[int, ...]]], hidden: int = 32,
                     features_dim: int = 128) -> dict[str, Any]:
    """``features_extractor_kwargs`` for a flattener's ``layout`` (JSON-ready: saved with the model)."""
    return {"layout": [[k, int(a), int(b), [int(s) for s in shape]] for k, a, b, shape in layout],
            "hidden": int(hidden), "features_dim": int(features_dim)}


class CloseARSetExtractor(BaseFeaturesExtractor):
    """Deep sets over the closeAR rows of the flat observation, joined with the other inputs.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
        The flat per-AR space, ``(D,)``.
    layout : sequence of (key, start, stop, shape)
        ``ObsFlattener.layout`` of that space; must hold ``close_mask`` and
        ``close_rel`` (the rows' other keys of :data:`ROW_KEYS` are used when present).
    hidden : int
        Width of phi (two layers) and of each pooled vector.
    features_dim : int
        Output width (one layer after the join).

    Notes
    -----
    ``forward`` maps ``(batch, D)`` to ``(batch, features_dim)``; padding
    rows (mask 0) change nothing, and an AR without closeARs pools zeros.
    """

    def __init__(self, observation_space: spaces.Box,
                 layout: Sequence[Sequence[Any]], hidden: int = 32, features_dim: int = 128):
        super().__init__(observation_space, features_dim)
        blocks = {str(k): (int(a), int(b), tuple(int(s) for s in shape)) for k, a, b, shape in layout}
        for key in ("close_rel", "close_mask"):
            if key not in blocks:
                raise ValueError(f"layout has no {key!r} block: the extractor needs the closeAR rows "
                                 f"(it has {sorted(blocks)})")
        dim = int(np.prod(observation_space.shape))
        if max(b for _, b, _ in blocks.values()) != dim:
            raise ValueError(f"layout ends at {max(b for _, b, _ in blocks.values())} but the "
                             f"observation space has {dim} entries")
        self.k = blocks["close_rel"][2][0]
        rows: list[tuple[int, int, int]] = []  # (start, stop, width per row)
        row_keys = [k for k in ROW_KEYS if k in blocks]
        for key in row_keys:
            a, b, shape = blocks[key]
            rows.append((a, b, int(np.prod(shape[1:])) if len(shape) > 1 else 1))
        self._rows = rows
        self._hop_cols: tuple[int, int] | None = None  # the hop counts' columns in a row
        off = 0
        for key, (_, _, w) in zip(row_keys, rows):
            if key == "close_hops":
                self._hop_cols = (off, off + w)
            off += w
        self._mask = blocks["close_mask"][:2]
        taken = np.zeros(dim, bool)
        for key in (*row_keys, "close_mask", "close_id"):
            if key in blocks:
                a, b, _ = blocks[key]
                taken[a:b] = True
        self.register_buffer("_rest", torch.as_tensor(np.flatnonzero(~taken), dtype=torch.long),
                             persistent=False)
        row_width = sum(w for _, _, w in rows)
        self.phi = nn.Sequential(nn.Linear(row_width, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU())
        self.rho = nn.Sequential(nn.Linear(2 * hidden + int((~taken).sum()), features_dim), nn.ReLU())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        n = obs.shape[0]
        x = torch.cat([obs[:, a:b].reshape(n, self.k, w) for a, b, w in self._rows], dim=2)
        if self._hop_cols is not None:
            lo, hi = self._hop_cols
            x = torch.cat([x[..., :lo], x[..., lo:hi] / HOP_SCALE, x[..., hi:]], dim=2)
        mask = obs[:, self._mask[0]:self._mask[1]].unsqueeze(-1)
        h = self.phi(x) * mask
        count = mask.sum(dim=1).clamp(min=1.0)
        mean = h.sum(dim=1) / count
        # Padding rows hold zeros after the mask and phi's ReLU is >= 0: the max is unaffected.
        peak = h.max(dim=1).values
        return self.rho(torch.cat([mean, peak, obs.index_select(1, self._rest)], dim=1))
