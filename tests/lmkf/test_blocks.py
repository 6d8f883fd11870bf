"""lmkf.blocks.diagonal_blocks: the fancy-indexed 2x2 diagonal blocks, bit for bit."""

import numpy as np

from lmkf_gym.lmkf.blocks import diagonal_blocks


def test_diagonal_blocks_are_the_fancy_indexed_blocks_as_a_fresh_array():
    rng = np.random.default_rng(2)
    for L in (0, 1, 2, 7, 40):
        big = rng.normal(size=(2 * L + 9, 2 * L + 9))
        for M in (big[3:3 + 2 * L, 3:3 + 2 * L], big[:2 * L, :2 * L].copy(), big[2:2 + 2 * L, 5:5 + 2 * L].T):
            ar = np.arange(L)
            want = M.reshape(L, 2, L, 2)[ar, :, ar, :]
            got = diagonal_blocks(M, L)
            assert got.shape == (L, 2, 2) and got.flags.c_contiguous and got.tobytes() == want.tobytes()
            if L:
                got[0, 0, 0] += 1.0          # a copy: the matrix is untouched
                assert M[0, 0] == want[0, 0, 0]
