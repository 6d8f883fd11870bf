"""lmkf.blas_threads: the scoped one-thread BLAS limit is applied and restored."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import blas

from lmkf_gym.lmkf import blas_threads


def test_single_threaded_sets_one_thread_and_restores():
    if not blas_threads.available():
        pytest.skip("scipy's BLAS is not an OpenBLAS with openblas_set_num_threads_local")
    fn = blas_threads._get_setter()
    before = fn(3)                       # set a known value, remember the original
    try:
        with blas_threads.single_threaded():
            assert fn(1) == 1            # inside: one thread
        assert fn(3) == 3                # restored after the block
    finally:
        fn(before)


def test_results_are_unchanged_inside_the_block():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(300, 2))
    C = np.eye(300)
    out = blas.dsyrk(1.0, A, beta=1.0, c=C.copy(order="F"))
    with blas_threads.single_threaded():
        inside = blas.dsyrk(1.0, A, beta=1.0, c=C.copy(order="F"))
    np.testing.assert_allclose(np.triu(inside), np.triu(out), rtol=1e-14)
