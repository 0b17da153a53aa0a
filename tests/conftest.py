"""Shared test set-up.

BLAS threads are pinned to one: the solvers here make many small LAPACK/ARPACK calls, for
which OpenBLAS threading costs more than it gives on a 2-core machine (measured 5-10x slower
test files), and a fixed thread count keeps results bit-reproducible.

`make test` runs the files on parallel workers (pytest-xdist, ``--dist loadfile``: a file's
tests, and its module fixtures, stay on one worker). The longest files are collected first
(:data:`FIRST`), so that no worker is left alone with one at the end; a PostgreSQL server is
one per worker (its own port).
"""

import fcntl
import os
import subprocess
import tempfile
from collections.abc import Callable, Iterator

import pytest
from threadpoolctl import threadpool_limits

from qdlib.config import PROJECT_ROOT
from qdlib.layouts.heterostructure import Layer

FIRST = ("tests/workflow/test_workflow.py", "tests/test_slurm.py")
"""The files that take longest (minutes each): scheduled before the others."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        path = item.path.relative_to(PROJECT_ROOT).as_posix()
        return FIRST.index(path) if path in FIRST else len(FIRST)

    items.sort(key=rank)  # stable: the order within each file is kept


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


@pytest.fixture(scope="session")
def postgres() -> Iterator[str]:
    """URL of a throw-away PostgreSQL server (tools/postgres_server.sh: as the user
    ``postgres`` when run as root, on 127.0.0.1), stopped after the session.

    Where it cannot be brought up (no root to install it, no apt-get) the test is skipped
    with the script's reason; under CI (CI=true) that is a failure instead.
    """
    server = PROJECT_ROOT / "tools" / "postgres_server.sh"
    # Not under pytest's temp folder: as root the server runs as `postgres`, who cannot
    # enter root's 0700 /tmp/pytest-of-root. One port per xdist worker (gw0, gw1, ...).
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    env = {**os.environ, "PG_DIR": tempfile.mkdtemp(prefix="qdlib-postgres-"),
           "PG_PORT": str(55432 + int(worker or 0))}
    # One worker at a time: the first may apt-get install the server (dpkg takes one).
    with open(os.path.join(tempfile.gettempdir(), "qdlib-postgres.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        started = subprocess.run([str(server), "start"], env=env, capture_output=True,
                                 text=True)
    if started.returncode != 0:
        reason = f"no PostgreSQL server: {started.stderr.strip()}"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    url = subprocess.run([str(server), "url"], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    yield url
    subprocess.run([str(server), "stop"], env=env, capture_output=True, text=True)
