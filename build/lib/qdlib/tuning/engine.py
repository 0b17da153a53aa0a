"""Running and resuming an Optuna study over ``X = (window voltages, pitch)``.

:func:`run_study` drives the physics (an :data:`~qdlib.tuning.loss.Evaluator`) with the loss of
:mod:`qdlib.tuning.loss`; it knows nothing about potentials.

Studies. A study is its :class:`~qdlib.tuning.plan.StudyPlan` in its
:class:`~qdlib.tuning.plan.StudyStore` (a SQLite file, an RDB URL or a journal file for several
workers, or memory; :mod:`qdlib.tuning.storage` opens them). Rerunning :func:`run_study` with
the same plan continues the study: it counts the COMPLETE trials already
stored and runs only the missing ones, so ``n_trials`` is the total. Resume and crash
decisions:

- Trials left RUNNING by a killed process are marked FAIL on resume and not re-run (a point
  that crashed the physics would crash it again); FAIL trials never count towards
  ``n_trials`` and no sampler learns from them. Leaving them RUNNING would be worse:
  ``GPSampler`` treats RUNNING trials as pending points and would steer away from them for
  ever.
- Several workers on one study (:func:`open_storage`: a server database such as
  ``postgresql://...``, or ``journal:PATH``). A server storage records a heartbeat of every RUNNING
  trial (every ``heartbeat_s``); a trial whose heartbeat is older than three intervals is failed by
  the next worker to start a trial (Optuna's ``fail_stale_trials``), so a killed worker's trial is
  marked FAIL while the live workers' trials are left alone. Each trial then waits, before its
  physics, until the COMPLETE trials plus the RUNNING ones started before it leave it a place among
  ``n_trials`` (failing stale trials as it waits); once the study holds ``n_trials`` COMPLETE trials
  or one on target, the waiting trial is PRUNED without being evaluated and its worker stops (the
  worker that completes the last trial stops without asking for another). The study so ends with
  exactly ``n_trials`` COMPLETE trials (or at the first on target, plus at most one finishing in
  each other worker), none repeated: two workers can enqueue one start or Newton point at once, and
  the later copy is PRUNED unevaluated. Each worker seeds its sampler from ``(seed, stored trials,
  host:pid)``: a shared study is not reproducible (its order depends on timing), and workers started
  together must not draw the same points. Every trial records its ``worker`` (host:pid) first thing,
  and a RUNNING trial of a worker on this host whose process is gone is marked FAIL too (with a
  heartbeat only once it is two grace periods old, so that the heartbeat goes first): the journal
  file storage has no heartbeat. Optuna records a trial's first beat before the objective runs and
  proposes its point lazily, at the first ``suggest``, so a worker killed inside the sampler's
  proposal is found by the heartbeat too (tested); the worker is recorded before the budget gate.
  Left RUNNING are: a trial killed between its creation and its first beat (inside ``study.ask``),
  and on a journal one of a worker on another host. The others then wait for it at the end of the
  budget: fail it by hand.
- An exception inside ``evaluate`` marks that trial FAIL (Optuna's rule) and propagates;
  rerunning resumes. Physics that can fail for a valid ``X`` should report a rejected
  :class:`~qdlib.tuning.loss.Evaluation` instead of raising.
- The sampler is seeded with ``seed`` for a new study and with a seed derived from ``(seed,
  number of stored trials)`` on resume. Reseeding with ``seed`` itself would replay the
  random start-up points of the first run (a repeated ``X``); the derived seed keeps a resumed
  study deterministic for a given interruption point, though not identical to an
  uninterrupted run (samplers keep state in memory that the database does not hold).
- The settings that shape the trials (:func:`stored_plan`: space, ``t`` and ``U`` targets,
  loss, mode, sampler, seed, start-up trials, start points, penalty slope, refinement, the
  lattice's ``n_dots``, ``metadata``) and the ``inputs`` the
  physics was built from (:func:`qdlib.tuning.studies.inputs_digest`: a SHA-256 of each input
  file, the Hubbard settings, the material, qdlib's version) are stored with the study and
  checked on resume, so a study never resumes on other physics. A mismatch is a ``ValueError``
  naming the differing keys (``on_mismatch="raise"``, the default: the library and ``qdlib
  tune``), or, with ``on_mismatch="set_aside"`` (the workflow's rules, which Snakemake reruns
  when their params or input files change), the old study is kept aside and a fresh one
  started, with a warning: a SQLite file is renamed to ``<file>.stale-<UTC time>``, a study in
  any other storage is copied to ``<name>.stale-<UTC time>`` there and deleted. The tolerances
  (``t``, ``U``, detuning) and ``n_trials`` only judge the trials or set the length and may
  change. Workers sharing one study must agree on all of it: one that sets the study aside
  pulls it from under the others.
- A storage that cannot be opened (bad URL, missing driver, no server) is a
  :class:`~qdlib.tuning.storage.StorageError` naming it, before anything is written.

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
corrected, :mod:`qdlib.hubbard.virtual_gates`), ``suggested_V`` (the sampler's), ``pitch_nm``,
``worker``, ``accepted``, ``invalid_reason`` (why the physics refused an SVM-accepted ``X``; empty
otherwise), ``decision``, ``t_meV``, ``U_meV``, ``e_meV``, ``J_meV``, ``projection_weight``
(per bond/dot lists), ``loss``, ``t_rel_error``, ``U_rel_error``, ``detuning_meV``,
``certified`` and the times ``sample_time_s`` (the sampler's), ``eval_time_s`` and
``wall_time_s``;
:mod:`qdlib.tuning.results` reads them back.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from typing import Any

import numpy as np
import optuna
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
    hits_target,
    penalty,
)
from qdlib.tuning.plan import DEFAULT_N_STARTUP_TRIALS, SAMPLERS, SamplerName, StudyPlan, StudyStore
from qdlib.tuning.refine import NewtonRefiner
from qdlib.tuning.space import SearchSpace
from qdlib.tuning.storage import (
    fail_dead_local,
    local_check_age_s,
    open_storage,
    set_aside,
    shared,
    where_and_fix,
    worker_id,
)

__all__ = [
    "CONSTRAINT_KEY",
    "SELECTION_ATTR",
    "hits_target",
    "make_sampler",
    "run_study",
    "stored_plan",
    "stored_settings",
    "stored_targets",
    "trial_objective",
]


CONSTRAINT_KEY = "svm"
"""Optuna constraint name of the (negated) SVM decision value in constraint mode."""


# Keys of the study user attributes: existing study databases hold them under these names.
_SETTINGS_ATTR = "qdlib.bo.settings"


SELECTION_ATTR = "qdlib.bo.selection"


_log = logging.getLogger(__name__)


def _not_an_interrupt(record: logging.LogRecord) -> bool:
    """Drop Optuna's report, with traceback, of a trial stopped by Ctrl-C: the trial is marked
    FAIL, and the interrupt ends the study with one line of its own."""
    exc = record.exc_info[0] if record.exc_info else None
    return not (exc is not None and issubclass(exc, KeyboardInterrupt))


logging.getLogger("optuna.study._optimize").addFilter(_not_an_interrupt)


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
    n_dots: int | None = None,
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
    n_dots
        Dots of the model (``U``, ``e`` per dot); ``None``: a chain's, one more than the bonds.
    """
    check_mode(mode)
    if not penalty_slope >= 0:
        raise ValueError(f"penalty_slope must be >= 0, got {penalty_slope!r}")
    n_bond = len(targets.t_meV)

    def objective(trial: optuna.Trial) -> float:
        start = time.perf_counter()
        # First, so that a RUNNING trial says whose it is (at call time: forks differ).
        trial.set_user_attr("worker", worker_id())
        voltages, pitch = space.suggest(trial)
        sampled = time.perf_counter()
        ev = evaluate(voltages, pitch)
        evaluated = time.perf_counter()
        if not isinstance(ev, Evaluation):
            raise TypeError(f"evaluate must return an Evaluation, got {type(ev).__name__}")
        U_rel, det = math.nan, math.nan
        if ev.accepted:
            check_evaluation(ev, targets.t_meV, n_dots)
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
            "certified": ev.certified,
            "sample_time_s": sampled - start,
            "eval_time_s": evaluated - sampled,
            "wall_time_s": time.perf_counter() - start,
        }
        if ev.chain_voltages_V.size:
            attrs["chain_voltages_V"] = ev.chain_voltages_V.tolist()
        for key, item in attrs.items():
            trial.set_user_attr(key, item)
        return value

    return objective


def _dots(values: np.ndarray) -> np.ndarray:
    """``(1, n)`` row of per-dot values; NaN placeholder when the physics gave none."""
    return values[None, :] if values.size else np.full((1, 1), np.nan)


def run_study(
    evaluate: Evaluator,
    plan: StudyPlan,
    store: StudyStore | None = None,
    *,
    probe: Evaluator | None = None,
    threads: int | None = 1,
    progress: bool = False,
) -> optuna.Study:
    """Run (or resume) a study until it holds ``plan.n_trials`` COMPLETE trials or hits the
    target.

    Parameters
    ----------
    evaluate
        The physics, see :data:`~qdlib.tuning.loss.Evaluator`.
    plan
        The study: space, targets, length, sampling, start points (:class:`StudyPlan`);
        all of it but the tolerances and ``n_trials`` is stored and checked on resume.
    store
        Its storage and the policy for a stored study that differs (:class:`StudyStore`;
        ``None``: in memory).
    probe
        The deterministic twin of ``evaluate`` that the Newton refinement differentiates
        (default: ``evaluate``).
    threads
        PyTorch intra-op threads during a GP study (restored afterwards); ``None`` leaves
        them alone, for callers that pin threads themselves.
    progress
        Show a tqdm bar of COMPLETE trials.

    Raises
    ------
    StorageError
        If the storage cannot be opened.
    ValueError
        For a bad argument, or (``on_mismatch="raise"``) a stored study whose settings or
        inputs differ from these.
    """
    store = StudyStore() if store is None else store
    if threads is not None and (int(threads) != threads or threads < 1):
        raise ValueError(f"threads must be an integer >= 1 or None, got {threads!r}")
    targets, sampling, n_trials = plan.targets, plan.sampling, int(plan.n_trials)
    settings = stored_plan(plan)
    study, local_age_s = _open_study(
        store,
        plan.study_name,
        settings,
        selection=targets.as_dict(),
        initial_points=[plan.space.params(p) for p in plan.initial_points],
    )
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    stop = sampling.stop_on_target and targets.stops
    hit = stop and any(hits_target(t.user_attrs, targets) for t in complete)
    remaining = 0 if hit else n_trials - len(complete)
    if remaining <= 0:
        return study
    sampler_seed = _run_seed(int(sampling.seed), len(study.get_trials(deepcopy=False)))
    several = local_age_s is not None
    if several:  # workers started together would otherwise draw the same points
        sampler_seed = (sampler_seed + zlib.crc32(worker_id().encode())) % 2**32
    study.sampler = make_sampler(
        sampling.sampler, seed=sampler_seed, n_startup_trials=int(sampling.n_startup_trials)
    )
    objective = trial_objective(
        evaluate, space=plan.space, targets=targets, mode=sampling.mode,
        penalty_slope=sampling.penalty_slope, n_dots=plan.n_dots,
    )
    callbacks: list[Callable[[optuna.Study, FrozenTrial], None]] = []
    if stop:
        callbacks.append(_stop_on_target(targets))
    if sampling.refine is not None:
        refiner = NewtonRefiner(probe or evaluate, plan.space, targets, n_trials,
                                settings=sampling.refine)
        refiner.enqueue_next(study)
        callbacks.append(refiner)
    gp = sampling.sampler == "gp" and threads is not None
    pin = _torch_threads(int(threads)) if gp else nullcontext()
    with pin, _progress(progress, total=n_trials, initial=len(complete)) as bar, \
            _interrupt_stays_an_interrupt():
        if bar is not None:
            callbacks.append(_count_complete(bar))
        if several:
            _optimize_shared(study, objective, n_trials, targets, stop, local_age_s, callbacks)
        else:
            study.optimize(objective, n_trials=remaining, callbacks=callbacks, catch=())
    return study


@contextmanager
def _interrupt_stays_an_interrupt() -> Iterator[None]:
    """A Ctrl-C that lands while Optuna records a finished trial surfaces from its
    ``finally`` or from SQLAlchemy's half-done transaction as another error
    (``AssertionError: Should not reach.``, an ``UnboundLocalError``, ...) raised while the
    interrupt was handled: raise the interrupt instead (the trial, left RUNNING, is failed
    on resume: :func:`~qdlib.tuning.storage.fail_dead_local`)."""
    try:
        yield
    except Exception as err:
        cause: BaseException | None = err.__context__
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__context__
        if cause is not None:
            raise KeyboardInterrupt from None
        raise


def stored_plan(plan: StudyPlan) -> dict[str, Any]:
    """The settings of ``plan`` that shape its trials, JSON-able: stored with the study and
    compared on resume (the tolerances only judge trials and may change)."""
    targets, sampling = plan.targets, plan.sampling
    return io.jsonable(
        {
            "space": plan.space.as_dict(),
            "t_target_meV": targets.t_meV,
            "bond": int(targets.bond),
            "mode": sampling.mode,
            "sampler": sampling.sampler,
            "seed": int(sampling.seed),
            "n_startup_trials": int(sampling.n_startup_trials),
            "metadata": dict(plan.metadata),
            "initial_points": [dict(p) for p in plan.initial_points],
            "penalty_slope": float(sampling.penalty_slope),
            "loss": targets.loss,
            "U_target_meV": targets.U_meV,
            "inputs": None if plan.inputs is None else dict(plan.inputs),
            "refine": None if sampling.refine is None else sampling.refine.as_dict(),
            # only when given: the settings of a chain's or two-dot study stay as stored
            **({} if plan.n_dots is None else {"n_dots": int(plan.n_dots)}),
        }
    )


def _optimize_shared(
    study: optuna.Study,
    objective: Callable[[optuna.Trial], float],
    n_trials: int,
    targets: Targets,
    stop: bool,
    local_age_s: float,
    callbacks: list[Callable[[optuna.Study, FrozenTrial], None]],
) -> None:
    """Trials of one worker among several: each waits at the budget gate first."""
    gate = _budget_gate(n_trials, targets, stop, local_age_s)

    def gated(trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", worker_id())  # before it may wait at the gate
        gate(study, trial)
        return objective(trial)

    study.optimize(gated, n_trials=None, callbacks=[*callbacks, _stop_when_full(n_trials)],
                   catch=())


def _open_study(
    store: StudyStore,
    study_name: str,
    settings: dict[str, Any],
    *,
    selection: Mapping[str, Any],
    initial_points: Sequence[Mapping[str, float]],
) -> tuple[optuna.Study, float | None]:
    """Create or load the study, check its stored settings (raise, or set the study aside),
    and enqueue a new one's start; also, for a storage that workers share, the age from which
    :func:`fail_dead_local` may fail a trial (``None``: not shared)."""
    opened = open_storage(store.storage, heartbeat_s=store.heartbeat_s)
    study = _load_or_create(opened, study_name)
    diff = _settings_differences(study, settings)
    if diff and store.on_mismatch == "raise":
        where, fix = where_and_fix(store.storage, study_name)
        raise ValueError(
            f"study {study_name!r} in {where} was made with other settings or inputs "
            f"({io.describe_differences(diff)}); to start afresh {fix}"
        )
    if diff:
        opened = set_aside(opened, store.storage, study_name, diff, store.keep_on_set_aside)
        study = _load_or_create(opened, study_name)
    if _SETTINGS_ATTR not in study.user_attrs:
        study.set_user_attr(_SETTINGS_ATTR, settings)
    study.set_user_attr(SELECTION_ATTR, io.jsonable(selection))
    several = shared(opened)
    if store.fail_running and not several:  # shared: the heartbeat tells killed trials from live
        _fail_running(study)
    local_age_s = local_check_age_s(opened) if several else None
    if local_age_s is not None:
        fail_dead_local(study, local_age_s)
    if initial_points and not study.get_trials(deepcopy=False):
        for point in initial_points:
            study.enqueue_trial(dict(point), skip_if_exists=True)  # another worker's too
    return study, local_age_s


def _load_or_create(storage: optuna.storages.BaseStorage, study_name: str) -> optuna.Study:
    # Placeholder sampler: the real one's seed depends on what the storage already holds.
    # An existing study is loaded without a create attempt, which would write to the file.
    placeholder = optuna.samplers.RandomSampler(seed=0)
    try:
        storage.get_study_id_from_name(study_name)
    except KeyError:
        return optuna.create_study(
            storage=storage,
            study_name=study_name,
            direction="minimize",
            load_if_exists=True,
            sampler=placeholder,
        )
    return optuna.load_study(study_name=study_name, storage=storage, sampler=placeholder)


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


def _stop_when_full(n_trials: int) -> Callable[[optuna.Study, FrozenTrial], None]:
    """Stop this worker once the study holds ``n_trials`` COMPLETE trials (rather than ask
    for a trial the gate would prune)."""

    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        if len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) >= n_trials:
            study.stop()

    return callback


def _budget_gate(
    n_trials: int, targets: Targets, stop: bool, local_age_s: float, poll_s: float = 1.0
) -> Callable[[optuna.Study, optuna.Trial], None]:
    """Wait until ``trial`` has a place among ``n_trials`` (module docstring); prune it and
    stop the worker when the study is full or on target."""

    def gate(study: optuna.Study, trial: optuna.Trial) -> None:
        repeat = _repeated_point(study, trial.number)
        if repeat is not None:
            raise optuna.TrialPruned(
                f"the point of trial {repeat}, enqueued twice (two workers at once); not "
                "evaluated again"
            )
        while True:
            live = study.get_trials(deepcopy=False,
                                    states=(TrialState.COMPLETE, TrialState.RUNNING))
            complete = [t for t in live if t.state == TrialState.COMPLETE]
            on_target = stop and any(hits_target(t.user_attrs, targets) for t in complete)
            if len(complete) >= n_trials or on_target:
                study.stop()
                raise optuna.TrialPruned("the study is full or on target; not evaluated")
            # Ordered by start, not number: an enqueued trial keeps the number it was queued
            # with and may start after a higher-numbered one.
            mine = (trial.datetime_start, trial.number)
            before = sum(t.state == TrialState.RUNNING and t.number != trial.number
                         and (t.datetime_start, t.number) < mine for t in live)
            if len(complete) + before < n_trials:
                return
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
            fail_dead_local(study, local_age_s)
            time.sleep(poll_s)

    return gate


def _repeated_point(study: optuna.Study, number: int) -> int | None:
    """The lower-numbered trial, evaluated or still to be (not FAIL or PRUNED), whose point
    trial ``number`` was enqueued with, if any. Two workers can enqueue one point at once
    (``skip_if_exists`` reads, then writes): the first copy is evaluated, the later ones are
    not. An enqueued trial's point is its ``fixed_params`` (a RUNNING one may hold only some
    of its ``params`` yet), a sampled trial's its ``params``."""
    trials = study.get_trials(deepcopy=False)
    fixed = next(t for t in trials if t.number == number).system_attrs.get("fixed_params")
    if not fixed:
        return None
    for t in trials:
        if t.number < number and t.state not in (TrialState.FAIL, TrialState.PRUNED) and (
                fixed == (t.system_attrs.get("fixed_params") or t.params)):
            return t.number
    return None


def _settings_differences(
    study: optuna.Study, settings: dict[str, Any]
) -> dict[str, tuple[Any, Any]]:
    """Stored against given settings, by dotted key; empty for a new study."""
    stored = study.user_attrs.get(_SETTINGS_ATTR)
    if stored is None:
        if study.get_trials(deepcopy=False):
            raise ValueError(
                f"study {study.study_name!r} holds trials but no qdlib settings: "
                "not made by run_study; use another study_name"
            )
        return {}
    # Databases made before the inputs were recorded have no "inputs" key: None there.
    diff = io.differences({"inputs": None, **stored}, settings)
    if any(k.startswith("inputs.") and k != "inputs.digest" for k in diff):
        diff.pop("inputs.digest", None)  # the digest of what is named anyway
    return diff


def stored_settings(study: optuna.Study) -> dict[str, Any]:
    settings = study.user_attrs.get(_SETTINGS_ATTR)
    if settings is None:
        raise ValueError(
            f"study {study.study_name!r} was not made by qdlib.tuning.engine.run_study"
        )
    return settings


def stored_targets(study: optuna.Study) -> Targets:
    """The targets of the last :func:`run_study` call. Studies stored before targets on the
    whole model hold only a ``t`` tolerance and a ranking ``U`` target."""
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
    return Targets.from_dict(stored)


def _json_list(a: np.ndarray) -> list[float | None]:
    return [None if math.isnan(x) else x for x in np.asarray(a, dtype=float).tolist()]
