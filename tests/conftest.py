# ebo_bench first: under EBO_BENCH_REPRODUCIBLE=1 it sets torch's, MKL's and numpy's kernel
# choices, which act only if torch and numpy load after it (ebo_bench.numerics).
import ebo_bench  # noqa: F401, I001

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One intra-op thread, the runner's and the sweep workers' default: on a busy 2-core
    machine two were many times slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
