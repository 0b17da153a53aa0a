"""Several workers on one study: a real PostgreSQL server, and Optuna's journal file storage.

The ``postgres`` fixture (tests/conftest.py) is a throw-away PostgreSQL server;
tests/shared_worker.py is one worker process: a study of a cheap synthetic objective that sleeps a
fixed time (0.4 s) a trial. Checked: two workers end a study with exactly ``n_trials`` COMPLETE
trials, none repeated, both contributing, each ending by itself; a worker killed with SIGKILL inside
a trial (its fourth hangs, in its physics or in the sampler's proposal, so the kill lands there
whatever the load) leaves that trial FAIL, found by the other worker's heartbeat check, and only
that one, while the other goes on to ``n_trials``; a point enqueued twice (two workers at once) is
evaluated once. The journal storage runs two workers to exactly ``n_trials`` too.

``qdlib tune`` workers on one PostgreSQL study: tests/workflow/test_workflow.py.
"""

from __future__ import annotations

import collections
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from qdlib.tuning.storage import open_storage, shared

WORKER = Path(__file__).with_name("shared_worker.py")
TIMEOUT_S = 300
SLEEP_S = 0.4  # a trial's physics
N_TRIALS = 16


def _workers(storage: str, study: str, hang_after: tuple[int, ...] = (0, 0),
             where: str = "physics") -> list[subprocess.Popen]:
    """One worker per entry of ``hang_after`` (shared_worker.py: 0 never hangs; ``where``
    it hangs)."""
    return [
        subprocess.Popen([sys.executable, str(WORKER), storage, study, str(N_TRIALS),
                          str(SLEEP_S), str(h), where], stdout=subprocess.PIPE,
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


@pytest.mark.parametrize("where", ["physics", "sampler"])
def test_a_killed_worker_leaves_its_trial_failed_and_the_other_finishes(postgres, where):
    """Killed inside its trial's physics, or inside the sampler's proposal (Optuna proposes
    lazily at the first ``suggest``, after the trial's first heartbeat): either way the
    heartbeat finds it."""
    study = f"kill-{where}"
    victim, survivor = _workers(postgres, study, (3, 0), where)  # its 4th trial hangs
    victim_tag = f":{victim.pid}"
    deadline = time.monotonic() + TIMEOUT_S
    running = []
    while not running and time.monotonic() < deadline:  # the victim inside its 4th trial
        time.sleep(0.2)
        try:
            trials = _trials(postgres, study)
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
    trials = _trials(postgres, study)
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


def test_a_point_enqueued_twice_is_evaluated_once(tmp_path):
    """Two workers can enqueue one point at once (``skip_if_exists`` reads, then writes): the
    later copy must be PRUNED unevaluated, not run again, and not counted."""
    from qdlib.tuning.engine import run_study
    from qdlib.tuning.loss import Evaluation, Targets
    from qdlib.tuning.plan import Sampling, StudyPlan, StudyStore
    from qdlib.tuning.space import SearchSpace

    storage = f"journal:{tmp_path / 'study.log'}"
    point = {"B0": 0.25, "B1": -0.5, "a": 100.0}
    seen = []

    def evaluate(voltages_V, pitch_nm):
        if not seen:  # another worker, at this moment, enqueues the same point
            other = optuna.load_study(study_name="twice", storage=open_storage(storage))
            other.enqueue_trial(point, skip_if_exists=False)  # what the race leaves
        seen.append((*voltages_V.tolist(), pitch_nm))
        t = 1e-3 * float(np.exp(voltages_V.sum()))
        return Evaluation(True, 1.0, t_meV=[t], U_meV=[5.0, 5.0], e_meV=[0.0, 0.0],
                          J_meV=[4 * t**2 / 5.0])

    space = SearchSpace.box(("B0", "B1"), voltage_bounds_V=(-1.0, 1.0),
                            pitch_bounds_nm=(90.0, 130.0))
    plan = StudyPlan(space=space, targets=Targets(t_meV=1.0), n_trials=4,
                     sampling=Sampling(sampler="random", n_startup_trials=2),
                     study_name="twice", initial_points=(point,))
    study = run_study(evaluate, plan, StudyStore(storage=storage))
    assert seen.count((0.25, -0.5, 100.0)) == 1 and len(seen) == 4
    states = [t.state for t in study.trials]
    assert states[:2] == [TrialState.COMPLETE, TrialState.PRUNED]
    assert states.count(TrialState.COMPLETE) == 4


def test_a_repeat_is_found_whatever_state_its_first_copy_is_in():
    """The first copy may still be WAITING, RUNNING with only some parameters suggested, or
    COMPLETE: the later copy is a repeat of it in each case; of a PRUNED or FAIL first copy
    (never evaluated) it is not."""
    from optuna.distributions import FloatDistribution

    from qdlib.tuning.engine import _repeated_point

    point = {"B0": 0.25, "B1": -0.5}
    study = optuna.create_study()
    study.enqueue_trial(point)
    study.enqueue_trial(point, skip_if_exists=False)
    assert _repeated_point(study, 1) == 0  # both WAITING
    first = study.ask()  # trial 0, RUNNING
    first.suggest_float("B0", -1.0, 1.0)  # B1 not yet
    assert _repeated_point(study, 1) == 0
    assert _repeated_point(study, 0) is None  # the first copy itself runs
    study.tell(first, state=TrialState.PRUNED)
    assert _repeated_point(study, 1) is None
    sampled = optuna.create_study()
    sampled.add_trial(optuna.trial.create_trial(  # COMPLETE, sampled: no fixed_params
        params=point, distributions={g: FloatDistribution(-1.0, 1.0) for g in point}, value=1.0))
    sampled.enqueue_trial(point, skip_if_exists=False)
    assert _repeated_point(sampled, 1) == 0
