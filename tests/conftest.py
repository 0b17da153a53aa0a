"""Shared test set-up.

BLAS threads are pinned to one: the solvers here make many small LAPACK/ARPACK calls, for
which OpenBLAS threading costs more than it gives on a 2-core machine (measured 5-10x slower
test files), and a fixed thread count keeps results bit-reproducible.
"""

from collections.abc import Callable

import pytest
from threadpoolctl import threadpool_limits

from qdlib.heterostructure import Layer


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    with threadpool_limits(limits=1):
        yield


def _paper_layers(well_nm: float = 56.0) -> tuple[Layer, ...]:
    """The paper's heterostructure, top to bottom: vacuum 30 nm (eps 1), gates 10 nm and
    spacer 30 nm (eps 10), well ``well_nm`` (eps 16); the 2DEG is 70 nm deep."""
    return (
        Layer("vacuum", 30.0, 1.0),
        Layer("gates", 10.0, 10.0),
        Layer("spacer", 30.0, 10.0),
        Layer("well", well_nm, 16.0),
    )


@pytest.fixture(scope="session")
def paper_layers() -> Callable[..., tuple[Layer, ...]]:
    """The paper's layer stack as a function of the well thickness (default 56 nm)."""
    return _paper_layers
