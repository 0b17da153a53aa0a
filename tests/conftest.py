"""Shared test set-up.

BLAS threads are pinned to one: the solvers here make many small LAPACK/ARPACK calls, for
which OpenBLAS threading costs more than it gives on a 2-core machine (measured 5-10x slower
test files), and a fixed thread count keeps results bit-reproducible.
"""

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    with threadpool_limits(limits=1):
        yield
