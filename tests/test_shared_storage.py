"""Several workers on one study: a real PostgreSQL server, and Optuna's journal file storage.

tools/postgres_server.sh starts a throw-away PostgreSQL (as the user ``postgres`` when run as
root, on 127.0.0.1) for the module; tests/shared_worker.py is one worker process: a study of a
cheap synthetic objective that sleeps a fixed time (0.4 s) a trial. Checked: two workers end a study
with exactly ``n_trials`` COMPLETE trials, none repeated, both contributing, each ending by
itself; a worker killed with SIGKILL inside a trial (its fourth hangs, so the kill lands
there whatever the load) leaves that trial FAIL, found by the other worker's heartbeat check,
and only that one, while the other goes on to ``n_trials``. The journal
storage runs two workers to exactly ``n_trials`` too.

Where the server cannot be brought up (no root to install it, no apt-get) the PostgreSQL
tests are skipped with the script's reason; under CI (CI=true) that is a failure instead.
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from qdlib.config import PROJECT_ROOT
from qdlib.tuning.engine import open_storage, shared

SERVER = PROJECT_ROOT / "tools" / "postgres_server.sh"
WORKER = Path(__file__).with_name("shared_worker.py")
TIMEOUT_S = 300
SLEEP_S = 0.4  # a trial's physics
N_TRIALS = 16


@pytest.fixture(scope="module")
def postgres() -> str:
    # Not under pytest's temp folder: as root the server runs as `postgres`, who cannot
    # enter root's 0700 /tmp/pytest-of-root.
    env = {**os.environ, "PG_DIR": tempfile.mkdtemp(prefix="qdlib-postgres-")}
    started = subprocess.run([str(SERVER), "start"], env=env, capture_output=True, text=True)
    if started.returncode != 0:
        reason = f"no PostgreSQL server: {started.stderr.strip()}"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    url = subprocess.run([str(SERVER), "url"], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    yield url
    subprocess.run([str(SERVER), "stop"], env=env, capture_output=True, text=True)


def _workers(storage: str, study: str, hang_after: tuple[int, ...] = (0, 0)
             ) -> list[subprocess.Popen]:
    """One worker per entry of ``hang_after`` (shared_worker.py: 0 never hangs)."""
    return [
        subprocess.Popen([sys.executable, str(WORKER), storage, study, str(N_TRIALS),
                          str(SLEEP_S), str(h)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
        for h in hang_after
    ]


def _finish(procs: list[subprocess.Popen]) -> list[str]:
    out = []
    for p in procs:
        try:
            out.append(p.communicate(timeout=TIMEOUT_S)[0])
        except subprocess.TimeoutExpired:
            p.kill()
            pytest.fail(f"worker {p.pid} did not end by itself within {TIMEOUT_S} s")
        assert p.returncode in (0, -signal.SIGKILL), out[-1]
    return out


def _trials(storage: str, study: str) -> list[optuna.trial.FrozenTrial]:
    return optuna.load_study(study_name=study, storage=open_storage(storage)).trials


def _check_exact(trials: list[optuna.trial.FrozenTrial]) -> list[optuna.trial.FrozenTrial]:
    states = collections.Counter(t.state for t in trials)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(complete) == N_TRIALS, states
    assert states[TrialState.RUNNING] == states[TrialState.WAITING] == 0, states
    assert states[TrialState.PRUNED] <= 1, states  # the other worker's last ask, never run
    points = [tuple(t.params.values()) for t in complete]
    assert len(set(points)) == len(points)  # no trial repeated
    return complete


def test_two_workers_share_a_postgres_study(postgres):
    storage = optuna.storages.RDBStorage(postgres)
    assert not shared(storage) and shared(open_storage(postgres))  # heartbeat: qdlib's
    _finish(_workers(postgres, "two"))
    complete = _check_exact(_trials(postgres, "two"))
    workers = collections.Counter(t.user_attrs["worker"] for t in complete)
    assert len(workers) == 2 and min(workers.values()) >= N_TRIALS // 4, workers
    # Side by side: trials of the two workers overlap in time.
    a, b = ([t for t in complete if t.user_attrs["worker"] == w] for w in workers)
    assert any(s.datetime_start < t.datetime_complete and t.datetime_start < s.datetime_complete
               for s in a for t in b)


def test_a_killed_worker_leaves_its_trial_failed_and_the_other_finishes(postgres):
    victim, survivor = _workers(postgres, "kill", hang_after=(3, 0))  # its 4th trial hangs
    victim_tag = f":{victim.pid}"
    deadline = time.monotonic() + TIMEOUT_S
    running = []
    while not running and time.monotonic() < deadline:  # the victim inside its 4th trial
        time.sleep(0.2)
        try:
            trials = _trials(postgres, "kill")
        except KeyError:  # the study does not exist yet
            continue
        mine = [t for t in trials if str(t.user_attrs.get("worker", "")).endswith(victim_tag)]
        if sum(t.state == TrialState.COMPLETE for t in mine) == 3:
            running = [t for t in mine if t.state == TrialState.RUNNING]
    assert running, "the victim never reached its hanging trial"
    time.sleep(1.5)  # past the trial's first heartbeat, well inside its hang
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    (log,) = _finish([survivor])
    assert f"trial {running[0].number} of worker" in log and "stopped beating" in log, log
    trials = _trials(postgres, "kill")
    _check_exact(trials)
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert [t.number for t in failed] == [running[0].number]  # the killed one, no other
    after = [t for t in trials if t.number > failed[0].number and t.state == TrialState.COMPLETE]
    assert after and all(t.user_attrs["worker"].endswith(f":{survivor.pid}") for t in after)


def test_two_workers_share_a_journal_file(tmp_path):
    storage = f"journal:{tmp_path / 'study.log'}"
    assert shared(open_storage(storage))
    _finish(_workers(storage, "journal"))
    complete = _check_exact(_trials(storage, "journal"))
    assert len({t.user_attrs["worker"] for t in complete}) == 2
