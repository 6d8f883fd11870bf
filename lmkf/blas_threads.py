"""Scoped single-threaded BLAS for the filters' small in-place updates.

The covariance updates of the SLAM filters are rank-2 (``dsyrk``/``dgemm`` with k = 2): a
second BLAS thread cannot speed them up, and on a loaded machine OpenBLAS's thread pool makes
them much slower (measured here, 2 shared cores: ``dsyrk`` at n = 1000 took 23 ms with the
default 2 threads against 0.34 ms with 1; the whole Victoria Park LMKF run 140 s against 12 s).

:func:`single_threaded` sets the calling thread's OpenBLAS thread count to 1 for the duration
of a ``with`` block and restores it after (``openblas_set_num_threads_local``, OpenBLAS >= 0.3.27,
about 1 µs a call), on the OpenBLAS that ``scipy.linalg.blas`` uses. Nothing else in the
process is affected. With another BLAS, or none found, it does nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os

import scipy
import scipy.linalg.blas  # noqa: F401  (loads the library)

_UNSET = object()
_setter = _UNSET


def _find_setter():
    """``openblas_set_num_threads_local`` of scipy's OpenBLAS, or None."""
    paths = []
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "/" in line})
    except OSError:
        pass
    libdir = os.path.join(os.path.dirname(os.path.dirname(scipy.__file__)), "scipy.libs")
    paths += sorted(glob.glob(os.path.join(libdir, "*openblas*")))
    for path in paths:
        if "openblas" not in os.path.basename(path).lower() or "scipy.libs" not in path:
            continue
        try:
            lib = ctypes.CDLL(path)
            fn = lib.openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_int]
        return fn
    return None


def _get_setter():
    global _setter
    if _setter is _UNSET:
        _setter = _find_setter()
    return _setter


class single_threaded:
    """Context manager: scipy's OpenBLAS runs with one thread in this thread inside the block."""

    __slots__ = ("_prev",)

    def __enter__(self):
        fn = _get_setter()
        self._prev = fn(1) if fn is not None else None
        return self

    def __exit__(self, *exc):
        if self._prev is not None:
            _setter(self._prev)
        return False


def available() -> bool:
    """Whether the thread limit can be applied here."""
    return _get_setter() is not None
