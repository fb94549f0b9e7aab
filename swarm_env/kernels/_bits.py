"""Bit tables the kernels share."""

from __future__ import annotations

import numpy as np

# The index of the lowest set bit of each 8-bit mask (0 for none): a constant table, which
# numba folds into the kernels that read it.
LOWEST_BIT = np.array([0] + [(m & -m).bit_length() - 1 for m in range(1, 256)], np.uint8)
