"""The 2x2 diagonal blocks of a covariance matrix: the landmarks' marginal covariances of a SLAM
state (LMKF's map block, the dense Gaussian filters' map)."""

from __future__ import annotations

import numpy as np


def diagonal_blocks(M: np.ndarray, n_blocks: int) -> np.ndarray:
    """The blocks ``M[2i:2i+2, 2i:2i+2]``, i < ``n_blocks``, of a (2L, 2L) array or view, as a
    fresh C-ordered (L, 2, 2) array.

    The values of ``M.reshape(L, 2, L, 2)[ar, :, ar, :]`` (ar = arange(L)), copied through one
    strided view of the block diagonal (splitting the axes of any strided array is a view)
    instead of fancy indexing: 2.5 against 7 us at L = 30.
    """
    L = int(n_blocks)
    return M.reshape(L, 2, L, 2).diagonal(0, 0, 2).transpose(2, 0, 1).copy()


__all__ = ["diagonal_blocks"]
