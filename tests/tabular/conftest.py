import pytest

from ebo_bench.tabular.blas import blas_threads


@pytest.fixture(autouse=True)
def one_blas_thread():
    """The tabular products are small and tall; one BLAS thread is the fast setting (see blas.py)."""
    with blas_threads(1):
        yield
