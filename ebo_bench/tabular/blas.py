"""The thread count of numpy's bundled OpenBLAS, settable at run time.

The tabular matrices are small (|S||A| <= 150) and tall (many particles); on a busy 2-core machine
OpenBLAS's second thread made such products 5-30x slower than one thread. OPENBLAS_NUM_THREADS is
read only when numpy loads, and ``ebo_bench`` loads numpy on import, so this calls OpenBLAS directly
(as threadpoolctl does); where the library is not found every function here is a no-op.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

# numpy >= 2 wheels bundle "scipy_openblas" with suffixed symbols; older ones plain OpenBLAS.
SYMBOL_SUFFIXES = ("scipy_openblas_{}64_", "scipy_openblas_{}", "openblas_{}")


@functools.cache
def _openblas_functions() -> tuple[object, object] | None:
    """(get_num_threads, set_num_threads) of the OpenBLAS numpy loaded, or None."""
    libs_dir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in sorted(glob.glob(os.path.join(libs_dir, "*openblas*"))):
        library = ctypes.CDLL(path)  # already loaded by numpy: dlopen returns the same handle
        for pattern in SYMBOL_SUFFIXES:
            get, set_ = pattern.format("get_num_threads"), pattern.format("set_num_threads")
            if hasattr(library, get) and hasattr(library, set_):
                return getattr(library, get), getattr(library, set_)
    return None


def get_blas_threads() -> int | None:
    functions = _openblas_functions()
    return None if functions is None else int(functions[0]())


def set_blas_threads(n: int) -> bool:
    """Use ``n`` BLAS threads from now on; False where numpy's OpenBLAS was not found."""
    if n < 1:
        raise ValueError(f"the BLAS thread count must be >= 1, got {n}")
    functions = _openblas_functions()
    if functions is None:
        return False
    functions[1](int(n))
    return True


@contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` BLAS threads, restoring the previous count afterwards."""
    previous = get_blas_threads()
    set_blas_threads(n)
    try:
        yield
    finally:
        if previous is not None:
            set_blas_threads(previous)
