"""Running and resuming an Optuna study over ``X = (window voltages, pitch)``.

:func:`run_study` drives the physics (an :data:`~qdlib.tuning.loss.Evaluator`) with the loss of
:mod:`qdlib.tuning.loss`; it knows nothing about potentials.

Studies. A study is its database: SQLite by default, any RDB URL for several workers. Rerunning
:func:`run_study` with the same name continues the study: it counts the COMPLETE trials already
stored and runs only the missing ones, so ``n_trials`` is the total. Resume and crash
decisions:

- Trials left RUNNING by a killed process are marked FAIL on resume and not re-run (a point
  that crashed the physics would crash it again); FAIL trials never count towards
  ``n_trials`` and no sampler learns from them. Leaving them RUNNING would be worse:
  ``GPSampler`` treats RUNNING trials as pending points and would steer away from them for
  ever. With several workers on one study pass ``fail_running=False``, or the workers fail
  each other's live trials.
- An exception inside ``evaluate`` marks that trial FAIL (Optuna's rule) and propagates;
  rerunning resumes. Physics that can fail for a valid ``X`` should report a rejected
  :class:`~qdlib.tuning.loss.Evaluation` instead of raising.
- The sampler is seeded with ``seed`` for a new study and with a seed derived from ``(seed,
  number of stored trials)`` on resume. Reseeding with ``seed`` itself would replay the
  random start-up points of the first run (a repeated ``X``); the derived seed keeps a resumed
  study deterministic for a given interruption point, though not identical to an
  uninterrupted run (samplers keep state in memory that the database does not hold).
- The settings that shape the trials (space, ``t`` and ``U`` targets, loss, mode, sampler,
  seed, start-up trials) are stored with the study and checked on resume: a mismatch is a
  ``ValueError``, not a silently mixed study. The tolerances (``t``, ``U``, detuning) only
  judge the trials and may change.

Stopping: by default the study stops at the first trial that meets its targets
(:class:`~qdlib.tuning.loss.Targets`: ``t`` on every targeted bond, ``U`` with a
``U_tolerance``, the detuning with a ``detuning_tolerance_meV``, and a valid model). With a
``U`` target but no ``U_tolerance`` it runs all its trials, and ``U`` ranks those within the
rest (:func:`qdlib.tuning.results.select_trial`).

Threads: ``GPSampler`` repeats its trials for a seed only at a fixed thread count. Optuna
limits PyTorch to one thread only inside its kernel fit and acquisition L-BFGS, not around the
rest of the sampling, so :func:`run_study` pins PyTorch's intra-op threads (``threads``,
default 1) for the whole of a GP study and restores them after. BLAS threads used by the
physics inside ``evaluate`` are the caller's affair (``OMP_NUM_THREADS`` before NumPy loads).

Every COMPLETE trial carries user attributes ``voltages_V`` (as evaluated: with the plungers
corrected, :mod:`qdlib.virtual_gates`), ``suggested_V`` (the sampler's), ``pitch_nm``,
``accepted``, ``invalid_reason`` (why the physics refused an SVM-accepted ``X``; empty
otherwise), ``decision``, ``t_meV``, ``U_meV``, ``e_meV``, ``J_meV``, ``projection_weight``
(per bond/dot lists), ``loss``, ``t_rel_error``, ``U_rel_error``, ``detuning_meV`` and the
times ``sample_time_s`` (the sampler's), ``eval_time_s`` and ``wall_time_s``;
:mod:`qdlib.tuning.results` reads them back.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any, Literal

import numpy as np
import optuna
from numpy.typing import ArrayLike
from optuna.trial import FrozenTrial, TrialState

from qdlib import io
from qdlib.tuning.loss import (
    DEFAULT_TOLERANCE,
    Evaluation,
    Evaluator,
    Mode,
    Targets,
    check_evaluation,
    check_mode,
    penalty,
)
from qdlib.tuning.space import PITCH, SearchSpace

__all__ = [
    "CONSTRAINT_KEY",
    "DEFAULT_N_STARTUP_TRIALS",
    "SAMPLERS",
    "SELECTION_ATTR",
    "SamplerName",
    "hits_target",
    "make_sampler",
    "run_study",
    "stored_settings",
    "stored_targets",
    "trial_objective",
]

SamplerName = Literal["gp", "tpe", "random"]


DEFAULT_N_STARTUP_TRIALS = 10
"""Random trials before the model-based sampler takes over (Optuna's default)."""


SAMPLERS: tuple[str, ...] = ("gp", "tpe", "random")


CONSTRAINT_KEY = "svm"
"""Optuna constraint name of the (negated) SVM decision value in constraint mode."""


# Keys of the study user attributes: existing study databases hold them under these names.
_SETTINGS_ATTR = "qdlib.bo.settings"


SELECTION_ATTR = "qdlib.bo.selection"


_log = logging.getLogger(__name__)


def make_sampler(
    name: SamplerName, *, seed: int, n_startup_trials: int = DEFAULT_N_STARTUP_TRIALS
) -> optuna.samplers.BaseSampler:
    """``GPSampler`` (``"gp"``), ``TPESampler`` (``"tpe"``) or ``RandomSampler`` (``"random"``).

    Constraints reach the GP and TPE samplers through the trials' stored constraint values
    (:meth:`optuna.trial.Trial.set_constraint`), so no sampler option differs between modes.
    """
    if name == "gp":
        # The physics is deterministic (vegas is seeded): a fitted noise term would let the GP
        # explain the sharp dip of the loss at the target away as noise and never refine it.
        with warnings.catch_warnings():  # deterministic_objective is "experimental" in 5.1
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.GPSampler(
                seed=seed, n_startup_trials=n_startup_trials, deterministic_objective=True
            )
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup_trials)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {name!r}")


def trial_objective(
    evaluate: Evaluator,
    *,
    space: SearchSpace,
    targets: Targets,
    mode: Mode = "penalty",
    penalty_slope: float = 0.0,
) -> Callable[[optuna.Trial], float]:
    """The Optuna objective: suggest ``X``, evaluate it, record it, return its loss.

    Parameters
    ----------
    evaluate
        The physics, see :data:`Evaluator`.
    space
        Search space of ``X``.
    targets
        What the study aims at (:class:`~qdlib.tuning.loss.Targets`): the loss of an accepted
        ``X`` is ``targets.loss_of``.
    mode
        ``"penalty"`` or ``"constraint"`` (module docstring).
    penalty_slope
        Rejected (and invalid) ``X`` score ``PENALTY (1 + s log(1 + max(-decision, 0)))``:
        above every accepted loss, and rising away from the SVM boundary, so the surrogate
        sees which way feasibility lies instead of a flat plateau. ``0`` is the paper's
        constant. The logarithm, not a saturating function: an RBF SVM with large ``C`` has
        decision values of -10 to -400 across the box, and a penalty that saturates a few
        units from the boundary leaves the far box flat, where the GP then spends its trials
        on the 64 corners (measured; a tanh slope left GP-penalty at 0 of 10 seeds).
    """
    check_mode(mode)
    if not penalty_slope >= 0:
        raise ValueError(f"penalty_slope must be >= 0, got {penalty_slope!r}")
    n_bond = len(targets.t_meV)

    def objective(trial: optuna.Trial) -> float:
        start = time.perf_counter()
        voltages, pitch = space.suggest(trial)
        sampled = time.perf_counter()
        ev = evaluate(voltages, pitch)
        evaluated = time.perf_counter()
        if not isinstance(ev, Evaluation):
            raise TypeError(f"evaluate must return an Evaluation, got {type(ev).__name__}")
        U_rel, det = math.nan, math.nan
        if ev.accepted:
            check_evaluation(ev, targets.t_meV)
            value = targets.loss_of(ev)
            t_rel, U_rel_row, det_row = targets.errors(ev.t_meV, _dots(ev.U_meV), _dots(ev.e_meV))
            rel, U_rel, det = t_rel[0], float(U_rel_row[0]), float(det_row[0])
        else:
            value = penalty(ev.decision, penalty_slope)
            rel = np.full(n_bond, np.nan)
        if mode == "constraint":
            trial.set_constraint(CONSTRAINT_KEY, -ev.decision)
        evaluated_V = ev.voltages_V if ev.voltages_V.size else voltages
        attrs = {
            "voltages_V": np.asarray(evaluated_V, dtype=float).tolist(),
            "suggested_V": voltages.tolist(),
            "pitch_nm": pitch,
            "accepted": ev.accepted,
            "invalid_reason": ev.invalid_reason,
            "decision": ev.decision,
            "t_meV": _json_list(ev.t_meV),
            "U_meV": _json_list(ev.U_meV),
            "e_meV": _json_list(ev.e_meV),
            "J_meV": _json_list(ev.J_meV),
            "projection_weight": _json_list(ev.projection_weight),
            "loss": value,
            "t_rel_error": _json_list(rel),
            "U_rel_error": None if math.isnan(U_rel) else U_rel,
            "detuning_meV": None if math.isnan(det) else det,
            "sample_time_s": sampled - start,
            "eval_time_s": evaluated - sampled,
            "wall_time_s": time.perf_counter() - start,
        }
        for key, item in attrs.items():
            trial.set_user_attr(key, item)
        return value

    return objective


def _dots(values: np.ndarray) -> np.ndarray:
    """``(1, n)`` row of per-dot values; NaN placeholder when the physics gave none."""
    return values[None, :] if values.size else np.full((1, 1), np.nan)


def run_study(
    evaluate: Evaluator,
    *,
    space: SearchSpace,
    n_trials: int,
    t_target_meV: float | ArrayLike,
    seed: int = 0,
    storage: str | Path | optuna.storages.BaseStorage | None = None,
    study_name: str = "bo",
    mode: Mode = "penalty",
    tolerance: float = DEFAULT_TOLERANCE,
    U_target_meV: float | ArrayLike | None = None,
    U_tolerance: float | None = None,
    detuning_tolerance_meV: float | None = None,
    loss_name: str = "hubbard",
    bond: int = 0,
    sampler: SamplerName = "gp",
    n_startup_trials: int = DEFAULT_N_STARTUP_TRIALS,
    stop_on_target: bool = True,
    fail_running: bool = True,
    threads: int | None = 1,
    metadata: Mapping[str, Any] | None = None,
    initial_points: Sequence[Mapping[str, float]] | None = None,
    penalty_slope: float = 0.0,
    progress: bool = False,
) -> optuna.Study:
    """Run (or resume) a study until it holds ``n_trials`` COMPLETE trials or hits the target.

    Parameters
    ----------
    evaluate
        The physics, see :data:`Evaluator`.
    space
        Search space of ``X``.
    n_trials
        Total COMPLETE trials wanted, counting those already stored, >= 1.
    t_target_meV
        Target ``|t|`` per bond (meV), see :func:`trial_objective`.
    seed
        Sampler seed (see the module docstring for resumed studies).
    storage
        A path (becomes ``sqlite:///<absolute path>``, parent folders created), an RDB URL
        (contains ``://``), an Optuna storage, or ``None`` for an in-memory study.
    study_name
        Name of the study in the storage.
    mode
        ``"penalty"`` or ``"constraint"`` (module docstring).
    tolerance
        Relative tolerance on ``|t|`` for stopping and selection, > 0.
    U_target_meV
        Optional ``U`` target (scalar, or per dot): in the ``"hubbard"`` loss, and for
        :func:`select_trial`.
    U_tolerance
        Relative tolerance on ``U``; ``None``: ``U`` only ranks the trials within the other
        targets, and the study does not stop early.
    detuning_tolerance_meV
        Largest ``max_ij |e_i - e_j|`` of a trial on target (meV), or ``None``.
    loss_name
        ``"hubbard"`` or ``"paper"`` (:mod:`qdlib.tuning.loss`).
    bond
        Bond whose ``t`` enters the loss.
    sampler
        ``"gp"`` (the paper's BO), ``"tpe"`` or ``"random"`` (baselines).
    n_startup_trials
        Random trials before the GP/TPE model is used, >= 1 (ignored by ``"random"``).
    stop_on_target
        Stop at the first trial that meets the targets (:meth:`Targets.met`; not when ``U``
        only ranks); a resumed study that already holds one runs no further trials.
    fail_running
        Mark trials left RUNNING (by a killed process) FAIL before continuing. Pass
        ``False`` when several workers share the study.
    threads
        PyTorch intra-op threads during a GP study (restored afterwards); ``None`` leaves
        them alone, for callers that pin threads themselves.
    metadata
        JSON-able items stored with the settings and checked on resume (e.g. the frozen
        voltages of a chain step).
    initial_points
        ``X`` to evaluate first (``{gate: V, "a": pitch}``), enqueued when the study is new;
        they count towards ``n_trials`` and towards the sampler's start-up trials. A warm
        start from known-accepted voltages, instead of uniform draws that in a box with ~1 %
        accepted volume mostly score the flat penalty.
    penalty_slope
        See :func:`trial_objective` (0: the paper's constant penalty).
    progress
        Show a tqdm bar of COMPLETE trials.

    Returns
    -------
    optuna.Study

    Raises
    ------
    ValueError
        For a bad argument, or a stored study whose settings differ from these.
    """
    targets = Targets(
        t_meV=t_target_meV,
        bond=bond,
        t_tolerance=tolerance,
        U_meV=U_target_meV,
        U_tolerance=U_tolerance,
        detuning_tolerance_meV=detuning_tolerance_meV,
        loss=loss_name,
    )
    _check_run_args(space, n_trials, n_startup_trials, threads, sampler, initial_points, mode)
    settings = io.jsonable(
        {
            "space": space.as_dict(),
            "t_target_meV": targets.t_meV,
            "bond": int(bond),
            "mode": mode,
            "sampler": sampler,
            "seed": int(seed),
            "n_startup_trials": int(n_startup_trials),
            "metadata": dict(metadata or {}),
            "initial_points": [dict(p) for p in initial_points or []],
            "penalty_slope": float(penalty_slope),
            # The loss reads these; the tolerances only judge trials and may change.
            "loss": targets.loss,
            "U_target_meV": targets.U_meV,
        }
    )
    study = _open_study(
        storage,
        study_name,
        settings,
        selection=targets.as_dict(),
        fail_running=fail_running,
        initial_points=initial_points,
    )
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    stop = stop_on_target and targets.stops
    hit = stop and any(hits_target(t.user_attrs, targets) for t in complete)
    remaining = 0 if hit else int(n_trials) - len(complete)
    if remaining <= 0:
        return study
    study.sampler = make_sampler(
        sampler,
        seed=_run_seed(int(seed), len(study.get_trials(deepcopy=False))),
        n_startup_trials=int(n_startup_trials),
    )
    objective = trial_objective(
        evaluate, space=space, targets=targets, mode=mode, penalty_slope=penalty_slope
    )
    callbacks: list[Callable[[optuna.Study, FrozenTrial], None]] = []
    if stop:
        callbacks.append(_stop_on_target(targets))
    pin = _torch_threads(int(threads)) if sampler == "gp" and threads is not None else nullcontext()
    with pin, _progress(progress, total=int(n_trials), initial=len(complete)) as bar:
        if bar is not None:
            callbacks.append(_count_complete(bar))
        study.optimize(objective, n_trials=remaining, callbacks=callbacks, catch=())
    return study


def _check_run_args(
    space: SearchSpace,
    n_trials: int,
    n_startup_trials: int,
    threads: int | None,
    sampler: str,
    initial_points: Sequence[Mapping[str, float]] | None,
    mode: str,
) -> None:
    """The argument checks of :func:`run_study`, before a study is opened."""
    if int(n_trials) != n_trials or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if int(n_startup_trials) != n_startup_trials or n_startup_trials < 1:
        raise ValueError(f"n_startup_trials must be an integer >= 1, got {n_startup_trials!r}")
    if threads is not None and (int(threads) != threads or threads < 1):
        raise ValueError(f"threads must be an integer >= 1 or None, got {threads!r}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    for point in initial_points or []:
        if set(point) != set(space.names):
            raise ValueError(
                f"an initial point has keys {sorted(point)}, the space {list(space.names)}"
            )
        space.check([point[g] for g in space.gates], point[PITCH])
    check_mode(mode)


def _open_study(
    storage: str | Path | optuna.storages.BaseStorage | None,
    study_name: str,
    settings: dict[str, Any],
    *,
    selection: Mapping[str, Any],
    fail_running: bool,
    initial_points: Sequence[Mapping[str, float]] | None,
) -> optuna.Study:
    """Create or load the study, check its stored settings, and enqueue a new one's start."""
    study = optuna.create_study(
        storage=_storage(storage),
        study_name=study_name,
        direction="minimize",
        load_if_exists=True,
        # Placeholder: the real sampler's seed depends on what the storage already holds.
        sampler=optuna.samplers.RandomSampler(seed=0),
    )
    _store_settings(study, settings)
    study.set_user_attr(SELECTION_ATTR, io.jsonable(selection))
    if fail_running:
        _fail_running(study)
    if initial_points and not study.get_trials(deepcopy=False):
        for point in initial_points:
            study.enqueue_trial(dict(point))
    return study


def hits_target(user_attrs: Mapping[str, Any], targets: Targets) -> bool:
    """Whether a recorded trial meets ``targets`` (from its stored errors)."""
    t_rel = np.array([_nan(e) for e in user_attrs.get("t_rel_error", [])], dtype=float)
    if t_rel.size != targets.t_meV.size:
        return False
    met = targets.met(
        np.array([bool(user_attrs.get("accepted"))]),
        t_rel[None, :],
        np.array([_nan(user_attrs.get("U_rel_error"))]),
        np.array([_nan(user_attrs.get("detuning_meV"))]),
    )
    return bool(met[0])


def _nan(x: Any) -> float:
    return math.nan if x is None else float(x)


def _stop_on_target(targets: Targets) -> Callable[[optuna.Study, FrozenTrial], None]:
    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state == TrialState.COMPLETE and hits_target(trial.user_attrs, targets):
            study.stop()

    return callback


def _count_complete(bar: Any) -> Callable[[optuna.Study, FrozenTrial], None]:
    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state == TrialState.COMPLETE:
            bar.update(1)

    return callback


def _fail_running(study: optuna.Study) -> None:
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        _log.warning(
            "study %r: trial %d was left RUNNING (crashed run); marking it FAIL",
            study.study_name,
            trial.number,
        )
        study.tell(trial.number, state=TrialState.FAIL)


def _run_seed(seed: int, n_stored: int) -> int:
    if n_stored == 0:
        return seed
    return int(np.random.SeedSequence([seed, n_stored]).generate_state(1)[0])


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    import torch  # only GP studies need it; it is slow to import

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


@contextmanager
def _progress(enabled: bool, *, total: int, initial: int) -> Iterator[Any]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, initial=initial, unit="trial") as bar:
        yield bar


def _storage(
    storage: str | Path | optuna.storages.BaseStorage | None,
) -> str | optuna.storages.BaseStorage | None:
    if storage is None or isinstance(storage, optuna.storages.BaseStorage):
        return storage
    if isinstance(storage, str) and "://" in storage:
        return storage
    path = Path(storage).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


def _store_settings(study: optuna.Study, settings: dict[str, Any]) -> None:
    stored = study.user_attrs.get(_SETTINGS_ATTR)
    if stored is None:
        if study.get_trials(deepcopy=False):
            raise ValueError(
                f"study {study.study_name!r} holds trials but no qdlib settings: "
                "not made by run_study; use another study_name"
            )
        study.set_user_attr(_SETTINGS_ATTR, settings)
        return
    diff = sorted(k for k in set(stored) | set(settings) if stored.get(k) != settings.get(k))
    if diff:
        raise ValueError(
            f"study {study.study_name!r} was made with other settings ({', '.join(diff)}): "
            f"stored {[stored.get(k) for k in diff]}, given {[settings.get(k) for k in diff]}; "
            "to start afresh delete the study (its SQLite file, e.g. "
            "results/{design}/bo/{study}-{mode}-s{seed}.db) or use another study_name"
        )


def stored_settings(study: optuna.Study) -> dict[str, Any]:
    settings = study.user_attrs.get(_SETTINGS_ATTR)
    if settings is None:
        raise ValueError(
            f"study {study.study_name!r} was not made by qdlib.tuning.engine.run_study"
        )
    return settings


def stored_targets(
    study: optuna.Study,
    *,
    tolerance: float | None = None,
    U_target_meV: float | ArrayLike | None = None,
) -> Targets:
    """The targets of the last :func:`run_study` call, with ``tolerance`` (on ``t``) or
    ``U_target_meV`` replaced when given. Studies stored before targets on the whole model
    hold only a ``t`` tolerance and a ranking ``U`` target."""
    settings = stored_settings(study)
    stored = dict(study.user_attrs.get(SELECTION_ATTR, {}))
    if "t_tolerance" not in stored:
        stored = {
            "t_target_meV": settings["t_target_meV"],
            "bond": settings["bond"],
            "t_tolerance": stored.get("tolerance", DEFAULT_TOLERANCE),
            "U_target_meV": stored.get("U_target_meV"),
            "loss": "paper" if "loss" not in settings else settings["loss"],
        }
    if tolerance is not None:
        stored["t_tolerance"] = tolerance
    if U_target_meV is not None:
        stored["U_target_meV"] = U_target_meV
    return Targets.from_dict(stored)


def _json_list(a: np.ndarray) -> list[float | None]:
    return [None if math.isnan(x) else x for x in np.asarray(a, dtype=float).tolist()]
