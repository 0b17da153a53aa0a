"""One worker of a shared study, for tests/test_shared_storage.py (run as a script).

``python tests/shared_worker.py STORAGE STUDY N_TRIALS SLEEP_S [HANG_AFTER [WHERE]]`` runs
:func:`qdlib.tuning.engine.run_study` (random sampler) on a cheap synthetic objective
(log-linear ``t``, the target out of reach so that the study runs all its trials) that sleeps
``SLEEP_S`` a trial, so that several workers overlap. With ``HANG_AFTER`` = k > 0 the worker's
(k + 1)-th trial hangs inside its physics (``WHERE`` = ``physics``, the default) or inside the
sampler's proposal of its first parameter (``sampler``): a worker to kill mid-trial, whatever
the load.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import optuna

from qdlib.tuning.engine import run_study
from qdlib.tuning.loss import Evaluation, Targets
from qdlib.tuning.plan import Sampling, StudyPlan, StudyStore
from qdlib.tuning.space import SearchSpace

SPACE = SearchSpace.box(("B0", "B1"), voltage_bounds_V=(-1.0, 1.0), pitch_bounds_nm=(90.0, 130.0))


def main(storage: str, study: str, n_trials: int, sleep_s: float, hang_after: int,
         where: str) -> None:
    done = 0
    propose = optuna.samplers.RandomSampler.sample_independent

    def slow_proposal(self, *args, **kwargs):
        if hang_after and done >= hang_after:
            time.sleep(3600)
        return propose(self, *args, **kwargs)

    if where == "sampler":
        optuna.samplers.RandomSampler.sample_independent = slow_proposal

    def evaluate(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        nonlocal done
        done += 1
        hang = where == "physics" and hang_after and done > hang_after
        time.sleep(3600 if hang else sleep_s)
        t = 1e-3 * np.exp(voltages_V.sum() - (pitch_nm - 110.0) / 20.0)  # <= 0.03 meV
        return Evaluation(True, 1.0, t_meV=t, U_meV=[5.0, 5.0], e_meV=[0.0, 0.0],
                          J_meV=4 * t**2 / 5.0)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    plan = StudyPlan(space=SPACE, targets=Targets(t_meV=1.0), n_trials=n_trials,
                     sampling=Sampling(sampler="random", n_startup_trials=2), study_name=study)
    run_study(evaluate, plan, StudyStore(storage=storage, heartbeat_s=1.0))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]),
         int(sys.argv[5]) if len(sys.argv) > 5 else 0,
         sys.argv[6] if len(sys.argv) > 6 else "physics")
