"""Bayesian optimisation of gate voltages and dot pitch for a target hopping (paper section IV).

The physics enters as one callable, ``evaluate(voltages_V, pitch_nm) -> Evaluation``: it
classifies the point (the SVM of the paper's section II, plus any later physical check) and,
for an accepted point, computes the Hubbard parameters. This module turns evaluations into a
loss, runs an Optuna study over ``X = (window voltages, pitch)``, picks the final ``X`` and
exports the trials; it knows nothing about potentials.

Loss (:func:`loss`). ``f = |log10((|t/t~| + 1)/2)|`` for an accepted ``X``: 0 at the target,
slowly varying where ``|t| << |t~|``. For a rejected ``X`` the paper prints ``C = log10(1/2) =
-0.301``; under minimisation that makes every rejected point look better than a perfect hit
(``f >= 0``). We use :data:`PENALTY` ``= +log10(2)``, the value ``f`` takes for ``t -> 0`` (and
at ``|t| = 3 |t~|``), as the project design (section 8) prescribes. Only the magnitude of
``t`` counts: its sign is a basis convention (``t < 0`` for the bonding-below-antibonding
order).

Modes.

``"penalty"``
    The paper's: a rejected ``X`` scores :data:`PENALTY`; the sampler sees nothing else.
``"constraint"``
    The SVM decision value ``d`` is also passed to Optuna as the constraint ``c = -d``
    (:meth:`optuna.trial.Trial.set_constraint`, key :data:`CONSTRAINT_KEY`; Optuna counts
    ``c <= 0`` as feasible, so ``d > 0`` accepted maps onto feasible up to the measure-zero
    boundary). ``GPSampler`` then fits a second GP to ``c`` and weights expected improvement
    by the probability of feasibility; TPE splits off infeasible trials. Rejected trials still
    need a finite objective value: a NaN would make Optuna mark the trial FAIL and drop its
    constraint, and ``GPSampler`` fits its objective GP to every COMPLETE trial, feasible or
    not. They score :data:`PENALTY` as in the penalty mode, so the two modes differ only by the
    constraint model.

Studies (:func:`run_study`). A study is its database: SQLite by default, any RDB URL for
several workers. Rerunning :func:`run_study` with the same name continues the study: it counts
the COMPLETE trials already stored and runs only the missing ones, so ``n_trials`` is the
total. Resume and crash decisions:

- Trials left RUNNING by a killed process are marked FAIL on resume and not re-run (a point
  that crashed the physics would crash it again); FAIL trials never count towards
  ``n_trials`` and no sampler learns from them. Leaving them RUNNING would be worse:
  ``GPSampler`` treats RUNNING trials as pending points and would steer away from them for
  ever. With several workers on one study pass ``fail_running=False``, or the workers fail
  each other's live trials.
- An exception inside ``evaluate`` marks that trial FAIL (Optuna's rule) and propagates;
  rerunning resumes. Physics that can fail for a valid ``X`` should report a rejected
  :class:`Evaluation` instead of raising.
- The sampler is seeded with ``seed`` for a new study and with a seed derived from ``(seed,
  number of stored trials)`` on resume. Reseeding with ``seed`` itself would replay the
  random start-up points of the first run (a repeated ``X``); the derived seed keeps a resumed
  study deterministic for a given interruption point, though not identical to an
  uninterrupted run (samplers keep state in memory that the database does not hold).
- The settings that shape the trials (space, targets, mode, sampler, seed, start-up trials)
  are stored with the study and checked on resume: a mismatch is a ``ValueError``, not a
  silently mixed study. ``tolerance`` and the ``U`` target only affect the selection and may change.

Stopping: by default the study stops at the first trial whose every targeted bond satisfies
``| |t|/|t~| - 1 | <= tolerance``; with a ``U`` target, pass ``stop_on_target=False`` to
collect several such trials to choose from (:func:`select_trial`).

Threads: ``GPSampler`` repeats its trials for a seed only at a fixed thread count
(``docs/design.md`` section 10). Optuna 5.1 limits PyTorch to one thread only inside its kernel
fit and acquisition L-BFGS, not around the rest of the sampling, so :func:`run_study` pins
PyTorch's intra-op threads (``threads``, default 1) for the whole of a GP study and restores
them after. BLAS threads used by the physics inside ``evaluate`` are the caller's affair
(``OMP_NUM_THREADS`` before NumPy loads).

Start-up trials: ``n_startup_trials`` (default 10, Optuna's) uniform points precede the model.
Measured on the 6D synthetic problem of ``benchmarks/bo.py`` (13 % of the box accepted): in
penalty mode the GP sees a near-flat plateau and spends many trials on the corners of the box;
in constraint mode the decision-value GP keeps it away from them, and it needs fewer trials.

Every COMPLETE trial carries user attributes ``voltages_V``, ``pitch_nm``, ``accepted``,
``decision``, ``t_meV``, ``U_meV``, ``e_meV``, ``J_meV`` (per bond/dot lists), ``loss``,
``t_rel_error`` and the times ``sample_time_s`` (the sampler's), ``eval_time_s`` and
``wall_time_s``. :func:`study_dataset` and :func:`study_summary` read them back.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import optuna
import xarray as xr
from numpy.typing import ArrayLike
from optuna.trial import FrozenTrial, TrialState

from qdlib._util import attrs as _attrs
from qdlib._util import freeze_vectors as _freeze_vectors
from qdlib._util import read_only as _read_only

__all__ = [
    "CONSTRAINT_KEY",
    "DEFAULT_N_STARTUP_TRIALS",
    "DEFAULT_TOLERANCE",
    "MODES",
    "PENALTY",
    "PITCH",
    "SAMPLERS",
    "Evaluation",
    "Evaluator",
    "Mode",
    "SamplerName",
    "SearchSpace",
    "Selection",
    "TrialTable",
    "jsonable",
    "loss",
    "make_sampler",
    "median_trials",
    "relative_error",
    "run_study",
    "select_trial",
    "studies_table",
    "study_dataset",
    "study_summary",
    "trial_objective",
    "trial_table",
]

Mode = Literal["penalty", "constraint"]
SamplerName = Literal["gp", "tpe", "random"]

PENALTY = math.log10(2.0)
"""Loss of a rejected ``X``: ``+log10(2)``, not the paper's ``log10(1/2)`` (module docstring)."""

DEFAULT_TOLERANCE = 0.01
"""Relative tolerance on ``|t|`` that counts as reaching the target."""

DEFAULT_N_STARTUP_TRIALS = 10
"""Random trials before the model-based sampler takes over (Optuna's default)."""

MODES: tuple[str, ...] = ("penalty", "constraint")
SAMPLERS: tuple[str, ...] = ("gp", "tpe", "random")

PITCH = "a"
"""Optuna parameter name of the dot pitch (nm); gate names must differ from it."""

CONSTRAINT_KEY = "svm"
"""Optuna constraint name of the (negated) SVM decision value in constraint mode."""

_SETTINGS_ATTR = "qdlib.bo.settings"
_SELECTION_ATTR = "qdlib.bo.selection"
_log = logging.getLogger(__name__)


def loss(t_meV: ArrayLike, t_target_meV: float) -> float | np.ndarray:
    """BO loss ``|log10((|t/t~| + 1)/2)|`` of an accepted ``X`` (paper Eq. 5).

    Parameters
    ----------
    t_meV
        Hopping(s) (meV); only the magnitude counts.
    t_target_meV
        Target ``t~`` (meV), finite and non-zero; only the magnitude counts.

    Returns
    -------
    float or numpy.ndarray
        0 at ``|t| = |t~|``; ``log10(2)`` (:data:`PENALTY`) at ``t = 0`` and ``|t| = 3 |t~|``.
    """
    target = _target(t_target_meV)
    r = np.abs(np.asarray(t_meV, dtype=float)) / target
    f = np.abs(np.log10((r + 1.0) / 2.0))
    return float(f) if f.ndim == 0 else f


def relative_error(t_meV: ArrayLike, t_target_meV: float) -> float | np.ndarray:
    """``| |t|/|t~| - 1 |``, the quantity the tolerance applies to."""
    target = _target(t_target_meV)
    err = np.abs(np.abs(np.asarray(t_meV, dtype=float)) / target - 1.0)
    return float(err) if err.ndim == 0 else err


@dataclass(frozen=True)
class SearchSpace:
    """Box of ``X = (window voltages, pitch)``.

    Attributes
    ----------
    gates
        Names of the optimised gates, in the order of the voltage vector.
    low_V, high_V
        Voltage bounds per gate (V), ``low < high``.
    pitch_nm
        Pitch bounds ``(low, high)`` (nm), ``0 < low < high``.
    """

    gates: tuple[str, ...]
    low_V: tuple[float, ...]
    high_V: tuple[float, ...]
    pitch_nm: tuple[float, float]

    def __post_init__(self) -> None:
        gates = tuple(str(g) for g in self.gates)
        low = tuple(float(v) for v in self.low_V)
        high = tuple(float(v) for v in self.high_V)
        pitch = tuple(float(v) for v in self.pitch_nm)
        if not gates or len(set(gates)) != len(gates) or PITCH in gates:
            raise ValueError(f"gates must be non-empty, unique and not {PITCH!r}, got {gates}")
        if not len(low) == len(high) == len(gates):
            raise ValueError(
                f"{len(gates)} gates but {len(low)} low and {len(high)} high voltage bounds"
            )
        for g, lo, hi in zip(gates, low, high, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"gate {g}: voltage bounds need finite low < high, got {lo, hi}")
        if len(pitch) != 2 or not (0 < pitch[0] < pitch[1] < math.inf):
            raise ValueError(f"pitch_nm must be (low, high) with 0 < low < high, got {pitch}")
        object.__setattr__(self, "gates", gates)
        object.__setattr__(self, "low_V", low)
        object.__setattr__(self, "high_V", high)
        object.__setattr__(self, "pitch_nm", pitch)

    @classmethod
    def box(
        cls,
        gates: Sequence[str],
        *,
        voltage_bounds_V: ArrayLike = (-2.0, 2.0),
        pitch_bounds_nm: ArrayLike,
    ) -> SearchSpace:
        """Space from ``(low, high)`` for every gate, or ``(n_gates, 2)`` bounds, in V."""
        b = np.asarray(voltage_bounds_V, dtype=float)
        if b.shape == (2,):
            b = np.broadcast_to(b, (len(gates), 2))
        if b.shape != (len(gates), 2):
            raise ValueError(
                f"voltage_bounds_V must have shape (2,) or ({len(gates)}, 2), got {b.shape}"
            )
        return cls(tuple(gates), tuple(b[:, 0]), tuple(b[:, 1]), tuple(np.ravel(pitch_bounds_nm)))

    @property
    def names(self) -> tuple[str, ...]:
        """Optuna parameter names: the gates, then :data:`PITCH`."""
        return (*self.gates, PITCH)

    @property
    def low(self) -> np.ndarray:
        """Lower bounds of all parameters (V..., nm)."""
        return np.array([*self.low_V, self.pitch_nm[0]])

    @property
    def high(self) -> np.ndarray:
        """Upper bounds of all parameters (V..., nm)."""
        return np.array([*self.high_V, self.pitch_nm[1]])

    def suggest(self, trial: optuna.Trial) -> tuple[np.ndarray, float]:
        """Ask ``trial`` for ``X``: ``(voltages_V, pitch_nm)``."""
        voltages = np.array(
            [
                trial.suggest_float(g, lo, hi)
                for g, lo, hi in zip(self.gates, self.low_V, self.high_V, strict=True)
            ]
        )
        return voltages, trial.suggest_float(PITCH, *self.pitch_nm)

    def check(self, voltages_V: ArrayLike, pitch_nm: float) -> tuple[np.ndarray, float]:
        """``(voltages_V, pitch_nm)`` as arrays, or a ``ValueError`` naming what lies outside."""
        v = np.asarray(voltages_V, dtype=float)
        if v.shape != (len(self.gates),):
            raise ValueError(f"expected {len(self.gates)} voltages, got shape {v.shape}")
        outside = [
            f"{g} = {x!r} V not in [{lo}, {hi}]"
            for g, x, lo, hi in zip(self.gates, v.tolist(), self.low_V, self.high_V, strict=True)
            if not lo <= x <= hi
        ]
        if not self.pitch_nm[0] <= pitch_nm <= self.pitch_nm[1]:
            outside.append(f"{PITCH} = {pitch_nm!r} nm not in {list(self.pitch_nm)}")
        if outside:
            raise ValueError("outside the search space: " + "; ".join(outside))
        return v, float(pitch_nm)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form, stored with a study."""
        return {
            "gates": list(self.gates),
            "low_V": list(self.low_V),
            "high_V": list(self.high_V),
            "pitch_nm": list(self.pitch_nm),
        }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """What the physics says about one ``X``.

    For ``N`` dots in a line there are ``N - 1`` bonds (the pair ``j, j + 1``). A two-dot study
    has one bond; from :func:`qdlib.hubbard.hubbard_parameters` take ``t_meV =
    np.diag(hp.t_meV, 1)``, ``J_meV = np.diag(hp.J_meV, 1)``, ``U_meV = hp.U_meV``,
    ``e_meV = hp.e_meV``.

    Attributes
    ----------
    accepted
        Whether ``X`` is usable (SVM accepted and any physical check passed). A rejected
        ``X`` scores :data:`PENALTY` and may leave the Hubbard arrays empty.
    decision
        SVM decision value, > 0 for accepted by the SVM (finite).
    t_meV, J_meV
        ``(N - 1,)`` hopping and superexchange per bond (meV); a scalar is one bond.
    U_meV, e_meV
        ``(N,)`` on-site Coulomb and on-site energies per dot (meV).
    """

    accepted: bool
    decision: float
    t_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    U_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    e_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    J_meV: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        if not math.isfinite(float(self.decision)):
            raise ValueError(f"decision must be finite, got {self.decision!r}")
        object.__setattr__(self, "accepted", bool(self.accepted))
        object.__setattr__(self, "decision", float(self.decision))
        _freeze_vectors(self, ("t_meV", "U_meV", "e_meV", "J_meV"))


Evaluator = Callable[[np.ndarray, float], Evaluation]
"""``evaluate(voltages_V, pitch_nm) -> Evaluation``: the physics of one ``X``."""


@dataclass(frozen=True, eq=False)
class TrialTable:
    """The COMPLETE trials of a study as arrays, in trial order.

    ``number`` is Optuna's trial number (FAIL trials leave gaps); rows of rejected trials hold
    whatever ``evaluate`` returned (NaN where it returned nothing). ``constraint`` is NaN in
    penalty mode.
    """

    number: np.ndarray
    voltages_V: np.ndarray
    pitch_nm: np.ndarray
    accepted: np.ndarray
    decision: np.ndarray
    constraint: np.ndarray
    t_meV: np.ndarray
    U_meV: np.ndarray
    e_meV: np.ndarray
    J_meV: np.ndarray
    loss: np.ndarray
    sample_time_s: np.ndarray
    eval_time_s: np.ndarray
    wall_time_s: np.ndarray

    def __len__(self) -> int:
        return len(self.number)


@dataclass(frozen=True, eq=False)
class Selection:
    """The chosen trial of a study (:func:`select_trial`).

    Attributes
    ----------
    number, iteration
        Optuna trial number, and the 1-based count of COMPLETE trials up to it.
    within_tolerance
        Whether every targeted bond is within the tolerance; ``False`` flags a fallback to
        the best loss.
    voltages_V, pitch_nm
        Its ``X``.
    t_meV, U_meV, e_meV, J_meV
        Its Hubbard parameters (NaN if no trial was accepted).
    t_rel_error
        ``(n_bonds,)`` relative error of ``|t|`` per bond, NaN for untargeted bonds.
    U_rel_error
        Largest relative error of ``U`` over the dots, NaN without a ``U`` target.
    loss
        Its study loss.
    """

    number: int
    iteration: int
    within_tolerance: bool
    voltages_V: np.ndarray
    pitch_nm: float
    t_meV: np.ndarray
    U_meV: np.ndarray
    e_meV: np.ndarray
    J_meV: np.ndarray
    t_rel_error: np.ndarray
    U_rel_error: float
    loss: float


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
    t_target_meV: float | ArrayLike,
    bond: int = 0,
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
    t_target_meV
        Target ``|t|`` per bond (meV); a scalar is one bond. NaN marks a bond without a
        target (a chain's later bonds).
    bond
        The bond whose ``t`` enters the loss; its target must be finite.
    mode
        ``"penalty"`` or ``"constraint"`` (module docstring).
    penalty_slope
        Rejected ``X`` score ``PENALTY (1 + s log(1 + max(-decision, 0)))``: still above every
        physical loss, but rising away from the SVM boundary, so the surrogate sees which way
        feasibility lies instead of a flat plateau. ``0`` is the paper's constant. The
        logarithm, not a saturating function: an RBF SVM with large ``C`` has decision
        values of -10 to -400 across the box, and a penalty that saturates a few units from
        the boundary leaves the far box flat, where the GP then spends its trials on the 64
        corners (measured; a tanh slope left GP-penalty at 0 of 10 seeds).
    """
    targets = _targets(t_target_meV, bond)
    _check_mode(mode)
    if not penalty_slope >= 0:
        raise ValueError(f"penalty_slope must be >= 0, got {penalty_slope!r}")

    def objective(trial: optuna.Trial) -> float:
        start = time.perf_counter()
        voltages, pitch = space.suggest(trial)
        sampled = time.perf_counter()
        ev = evaluate(voltages, pitch)
        evaluated = time.perf_counter()
        if not isinstance(ev, Evaluation):
            raise TypeError(f"evaluate must return an Evaluation, got {type(ev).__name__}")
        if ev.accepted:
            _check_shapes(ev, targets)
            value = float(loss(ev.t_meV[bond], targets[bond]))
            rel = _rel_errors(ev.t_meV, targets)
        else:
            value = PENALTY * (1.0 + penalty_slope * math.log1p(max(-ev.decision, 0.0)))
            rel = np.full(len(targets), np.nan)
        if mode == "constraint":
            trial.set_constraint(CONSTRAINT_KEY, -ev.decision)
        attrs = {
            "voltages_V": voltages.tolist(),
            "pitch_nm": pitch,
            "accepted": ev.accepted,
            "decision": ev.decision,
            "t_meV": _json_list(ev.t_meV),
            "U_meV": _json_list(ev.U_meV),
            "e_meV": _json_list(ev.e_meV),
            "J_meV": _json_list(ev.J_meV),
            "loss": value,
            "t_rel_error": _json_list(rel),
            "sample_time_s": sampled - start,
            "eval_time_s": evaluated - sampled,
            "wall_time_s": time.perf_counter() - start,
        }
        for key, item in attrs.items():
            trial.set_user_attr(key, item)
        return value

    return objective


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
        Optional ``U`` target (scalar, or per dot) for :func:`select_trial`.
    bond
        Bond whose ``t`` enters the loss.
    sampler
        ``"gp"`` (the paper's BO), ``"tpe"`` or ``"random"`` (baselines).
    n_startup_trials
        Random trials before the GP/TPE model is used, >= 1 (ignored by ``"random"``).
    stop_on_target
        Stop at the first trial with every targeted bond within ``tolerance``; a resumed
        study that already holds one runs no further trials.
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
    _check_tolerance(tolerance)
    targets = _targets(t_target_meV, bond)
    _check_mode(mode)
    U_targets = _U_targets(U_target_meV)
    settings = jsonable(
        {
            "space": space.as_dict(),
            "t_target_meV": targets,
            "bond": int(bond),
            "mode": mode,
            "sampler": sampler,
            "seed": int(seed),
            "n_startup_trials": int(n_startup_trials),
            "metadata": dict(metadata or {}),
            "initial_points": [dict(p) for p in initial_points or []],
            "penalty_slope": float(penalty_slope),
        }
    )
    study = optuna.create_study(
        storage=_storage(storage),
        study_name=study_name,
        direction="minimize",
        load_if_exists=True,
        # Placeholder: the real sampler's seed depends on what the storage already holds.
        sampler=optuna.samplers.RandomSampler(seed=0),
    )
    _store_settings(study, settings)
    study.set_user_attr(
        _SELECTION_ATTR, jsonable({"tolerance": tolerance, "U_target_meV": U_targets})
    )
    if fail_running:
        _fail_running(study)
    if initial_points and not study.get_trials(deepcopy=False):
        for point in initial_points:
            study.enqueue_trial(dict(point))
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    hit = stop_on_target and any(_hits(t.user_attrs, tolerance) for t in complete)
    remaining = 0 if hit else int(n_trials) - len(complete)
    if remaining <= 0:
        return study
    study.sampler = make_sampler(
        sampler,
        seed=_run_seed(int(seed), len(study.get_trials(deepcopy=False))),
        n_startup_trials=int(n_startup_trials),
    )
    objective = trial_objective(
        evaluate,
        space=space,
        t_target_meV=targets,
        bond=bond,
        mode=mode,
        penalty_slope=penalty_slope,
    )
    callbacks: list[Callable[[optuna.Study, FrozenTrial], None]] = []
    if stop_on_target:
        callbacks.append(_stop_on_target(tolerance))
    pin = _torch_threads(int(threads)) if sampler == "gp" and threads is not None else nullcontext()
    with pin, _progress(progress, total=int(n_trials), initial=len(complete)) as bar:
        if bar is not None:
            callbacks.append(_count_complete(bar))
        study.optimize(objective, n_trials=remaining, callbacks=callbacks, catch=())
    return study


def trial_table(study: optuna.Study) -> TrialTable:
    """Arrays of the COMPLETE trials of a study made by :func:`run_study`."""
    settings = _settings(study)
    n_bond = len(settings["t_target_meV"])
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    trials = sorted(trials, key=lambda t: t.number)
    n_gate = len(settings["space"]["gates"])

    def column(key: str) -> np.ndarray:
        return np.array([float(t.user_attrs[key]) for t in trials], dtype=float)

    def matrix(key: str, width: int) -> np.ndarray:
        out = np.full((len(trials), width), np.nan)
        for i, t in enumerate(trials):
            row = np.array(t.user_attrs[key], dtype=float)
            out[i, : row.size] = row[:width]
        return out

    return TrialTable(
        number=np.array([t.number for t in trials], dtype=np.int64),
        voltages_V=matrix("voltages_V", n_gate),
        pitch_nm=column("pitch_nm"),
        accepted=np.array([bool(t.user_attrs["accepted"]) for t in trials], dtype=bool),
        decision=column("decision"),
        constraint=np.array(
            [t.constraints.get(CONSTRAINT_KEY, np.nan) for t in trials], dtype=float
        ),
        t_meV=matrix("t_meV", n_bond),
        U_meV=matrix("U_meV", n_bond + 1),
        e_meV=matrix("e_meV", n_bond + 1),
        J_meV=matrix("J_meV", n_bond),
        loss=column("loss"),
        sample_time_s=column("sample_time_s"),
        eval_time_s=column("eval_time_s"),
        wall_time_s=column("wall_time_s"),
    )


def select_trial(
    study: optuna.Study,
    *,
    tolerance: float | None = None,
    U_target_meV: float | ArrayLike | None = None,
) -> Selection:
    """The final ``X`` of a study.

    Among the accepted trials with every targeted bond within ``tolerance``: the one closest
    to the ``U`` target (largest relative error over the dots) when one is given, else the one
    closest in ``t`` (largest relative error over the targeted bonds). If no trial is within
    tolerance: the lowest total loss (the sum of the per-bond losses over the targeted bonds;
    the study loss for one bond), flagged ``within_tolerance = False``. Ties go to the earlier
    trial.

    Parameters
    ----------
    study
        A study made by :func:`run_study`.
    tolerance, U_target_meV
        Default: the values of the last :func:`run_study` call.

    Raises
    ------
    ValueError
        If the study has no COMPLETE trial.
    """
    tol, U_targets = _selection_args(study, tolerance, U_target_meV)
    table = trial_table(study)
    if len(table) == 0:
        raise ValueError(f"study {study.study_name!r} has no COMPLETE trial to select from")
    targets = _stored_targets(study)
    i, within = _select(table, targets, tol, U_targets)
    return Selection(
        number=int(table.number[i]),
        iteration=i + 1,
        within_tolerance=bool(within[i]),
        voltages_V=_read_only(table.voltages_V[i]),
        pitch_nm=float(table.pitch_nm[i]),
        t_meV=_read_only(table.t_meV[i]),
        U_meV=_read_only(table.U_meV[i]),
        e_meV=_read_only(table.e_meV[i]),
        J_meV=_read_only(table.J_meV[i]),
        t_rel_error=_read_only(_rel_errors(table.t_meV[i], targets)),
        U_rel_error=float(_U_errors(table.U_meV[i : i + 1], U_targets)[0]),
        loss=float(table.loss[i]),
    )


def study_dataset(
    study: optuna.Study,
    *,
    tolerance: float | None = None,
    U_target_meV: float | ArrayLike | None = None,
) -> xr.Dataset:
    """The COMPLETE trials of a study as a dataset (dims ``trial``, ``gate``, ``bond``, ``dot``).

    Every variable and coordinate has ``units`` and ``long_name``; the settings and the
    selected trial (:func:`select_trial`, ``tolerance`` and ``U_target_meV`` as there) are
    global attributes. ``constraint`` is present in constraint mode only.
    """
    settings = _settings(study)
    tol, U_targets = _selection_args(study, tolerance, U_target_meV)
    table = trial_table(study)
    targets = _stored_targets(study)
    space = settings["space"]
    n = len(table)
    rel = _rel_errors(table.t_meV, targets)
    within = _within(table, targets, tol)
    T, TB, TD = ("trial",), ("trial", "bond"), ("trial", "dot")
    data_vars: dict[str, Any] = {
        "voltage": (("trial", "gate"), table.voltages_V, _attrs("V", "gate voltage")),
        "pitch": (T, table.pitch_nm, _attrs("nm", "dot pitch a")),
        "accepted": (
            T,
            table.accepted.astype(np.int8),
            _attrs("1", "accepted by the SVM and the physics (0/1)"),
        ),
        "decision": (T, table.decision, _attrs("1", "SVM decision value (> 0: SVM accepts)")),
        "t": (TB, table.t_meV, _attrs("meV", "hopping t of the bond")),
        "t_rel_error": (TB, rel, _attrs("1", "| |t|/|t_target| - 1 | (NaN: no target)")),
        "within_tolerance": (
            T,
            within.astype(np.int8),
            _attrs("1", "accepted, every targeted bond within tolerance (0/1)"),
        ),
        "U": (TD, table.U_meV, _attrs("meV", "on-site Coulomb energy U")),
        "e": (TD, table.e_meV, _attrs("meV", "on-site energy e")),
        "J": (TB, table.J_meV, _attrs("meV", "superexchange J of the bond")),
        "loss": (T, table.loss, _attrs("1", "BO loss of the trial")),
        "sample_time": (T, table.sample_time_s, _attrs("s", "time the sampler took")),
        "eval_time": (T, table.eval_time_s, _attrs("s", "time evaluate took")),
        "wall_time": (T, table.wall_time_s, _attrs("s", "wall time of the trial")),
        "t_target": ("bond", targets, _attrs("meV", "target |t| (NaN: no target)")),
        "voltage_low": ("gate", np.array(space["low_V"]), _attrs("V", "lower voltage bound")),
        "voltage_high": ("gate", np.array(space["high_V"]), _attrs("V", "upper voltage bound")),
        "pitch_low": ((), space["pitch_nm"][0], _attrs("nm", "lower pitch bound")),
        "pitch_high": ((), space["pitch_nm"][1], _attrs("nm", "upper pitch bound")),
    }
    if settings["mode"] == "constraint":
        data_vars["constraint"] = (
            T,
            table.constraint,
            _attrs("1", "Optuna constraint -decision (<= 0: feasible)"),
        )
    coords = {
        "trial": ("trial", table.number, _attrs("1", "Optuna trial number")),
        "iteration": (
            "trial",
            np.arange(1, n + 1),
            _attrs("1", "COMPLETE trials up to and including this one"),
        ),
        "gate": ("gate", list(space["gates"]), _attrs("1", "optimised gate name")),
        "bond": ("bond", np.arange(len(targets)), _attrs("1", "bond between dots j and j + 1")),
        "dot": ("dot", np.arange(len(targets) + 1), _attrs("1", "dot number along the chain")),
    }
    attrs: dict[str, Any] = {
        "study_name": study.study_name,
        "mode": settings["mode"],
        "sampler": settings["sampler"],
        "seed": settings["seed"],
        "n_startup_trials": settings["n_startup_trials"],
        "loss_bond": settings["bond"],
        "tolerance": tol,
    }
    if U_targets is not None:
        attrs["U_target_meV"] = U_targets
    if n:
        i, sel_within = _select(table, targets, tol, U_targets)
        attrs.update(
            selected_trial=int(table.number[i]), selected_within_tolerance=int(sel_within[i])
        )
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def study_summary(
    study: optuna.Study,
    *,
    tolerance: float | None = None,
    U_target_meV: float | ArrayLike | None = None,
) -> dict[str, Any]:
    """JSON-able summary: settings, trial counts and the selected trial (NaN becomes None).

    ``trials_to_target`` is the number of COMPLETE trials up to the first one within
    tolerance (None if none is).
    """
    settings = _settings(study)
    tol, U_targets = _selection_args(study, tolerance, U_target_meV)
    table = trial_table(study)
    targets = _stored_targets(study)
    within = _within(table, targets, tol)
    summary: dict[str, Any] = {
        "study_name": study.study_name,
        "mode": settings["mode"],
        "sampler": settings["sampler"],
        "seed": settings["seed"],
        "n_startup_trials": settings["n_startup_trials"],
        "t_target_meV": settings["t_target_meV"],
        "loss_bond": settings["bond"],
        "U_target_meV": U_targets,
        "tolerance": tol,
        "trials_used": len(table),
        "trials_failed": len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))),
        "accepted_fraction": float(table.accepted.mean()) if len(table) else None,
        "trials_to_target": int(np.argmax(within)) + 1 if within.any() else None,
        "selected": None,
    }
    if len(table):
        sel = select_trial(study, tolerance=tol, U_target_meV=U_targets)
        summary["selected"] = {
            "trial": sel.number,
            "iteration": sel.iteration,
            "within_tolerance": sel.within_tolerance,
            "voltages_V": dict(zip(settings["space"]["gates"], sel.voltages_V, strict=True)),
            "pitch_nm": sel.pitch_nm,
            "t_meV": sel.t_meV,
            "U_meV": sel.U_meV,
            "e_meV": sel.e_meV,
            "J_meV": sel.J_meV,
            "t_rel_error": sel.t_rel_error,
            "U_rel_error": sel.U_rel_error,
            "loss": sel.loss,
        }
    return jsonable(summary)


def median_trials(trials: Sequence[int | None]) -> int | None:
    """Trials by which half the seeds had reached the target: the lower median.

    ``None`` marks a seed that never reached it (a right-censored count); the result is
    ``None`` when fewer than half the seeds reached. The lower median avoids averaging a
    censored count into the middle pair of an even number of seeds.
    """
    if not trials:
        return None
    ranked = sorted(trials, key=lambda k: math.inf if k is None else k)
    middle = ranked[(len(ranked) - 1) // 2]
    return None if middle is None else int(middle)


def studies_table(summaries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Seeds of each study pooled: how many reached the tolerance, in how many trials.

    ``summaries`` are :func:`study_summary` outputs named ``{study}-{mode}-s{seed}``; one row
    per (study, sampler, mode): ``seeds``, ``reached``, ``median_trials`` (the lower median,
    :func:`median_trials`), ``trials`` (per seed, None if not reached),
    ``median_error``, ``min_error`` and ``max_error`` of the pick's worst bond ``|t/t~ - 1|``
    (the first hit, or the lowest-loss trial when none hit), and ``tolerance``.
    """
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for s in summaries:
        key = (str(s["study_name"]).rsplit("-", 2)[0], str(s["sampler"]), str(s["mode"]))
        groups.setdefault(key, []).append(s)
    rows = []
    for (study, sampler, mode), members in groups.items():
        members = sorted(members, key=lambda m: int(m["seed"]))
        trials = [m["trials_to_target"] for m in members]
        errors = np.array(
            [
                max((e for e in (m["selected"] or {}).get("t_rel_error") or [] if e is not None),
                    default=np.nan)
                for m in members
            ]
        )
        finite = errors[np.isfinite(errors)]
        rows.append(
            {
                "study": study,
                "sampler": sampler,
                "mode": mode,
                "seeds": [int(m["seed"]) for m in members],
                "reached": sum(k is not None for k in trials),
                "median_trials": median_trials(trials),
                "trials": trials,
                "median_error": float(np.median(finite)) if finite.size else None,
                "min_error": float(finite.min()) if finite.size else None,
                "max_error": float(finite.max()) if finite.size else None,
                "tolerance": members[0]["tolerance"],
            }
        )
    return rows


def _select(
    table: TrialTable, targets: np.ndarray, tol: float, U_targets: np.ndarray | None
) -> tuple[int, np.ndarray]:
    """Index of the selected row (see :func:`select_trial`) and the within-tolerance mask."""
    within = _within(table, targets, tol)
    if within.any():
        rows = np.flatnonzero(within)
        key = _U_errors(table.U_meV, U_targets) if U_targets is not None else _worst(table, targets)
        # A within-tolerance row without U (NaN) ranks last, but still beats any other row.
        return int(rows[np.argmin(np.nan_to_num(key[rows], nan=np.inf))]), within
    targeted = ~np.isnan(targets)
    t = table.t_meV[:, targeted]
    total = np.sum(np.abs(np.log10((np.abs(t) / targets[targeted] + 1.0) / 2.0)), axis=1)
    # Rejected rows (NaN t) all score PENALTY in the study; none beats an accepted row.
    return int(np.argmin(np.where(table.accepted, total, np.inf))), within


def _worst(table: TrialTable, targets: np.ndarray) -> np.ndarray:
    """Largest relative error of ``|t|`` over the targeted bonds, per row (NaN if rejected)."""
    return np.max(_rel_errors(table.t_meV, targets)[:, ~np.isnan(targets)], axis=1)


def _within(table: TrialTable, targets: np.ndarray, tol: float) -> np.ndarray:
    if len(table) == 0:
        return np.zeros(0, dtype=bool)
    with np.errstate(invalid="ignore"):
        return table.accepted & (_worst(table, targets) <= tol)


def _hits(user_attrs: Mapping[str, Any], tol: float) -> bool:
    """Whether a recorded trial is accepted with every targeted bond within ``tol``."""
    errors = [e for e in user_attrs.get("t_rel_error", []) if e is not None]
    return bool(user_attrs.get("accepted")) and bool(errors) and max(errors) <= tol


def _stop_on_target(tol: float) -> Callable[[optuna.Study, FrozenTrial], None]:
    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state == TrialState.COMPLETE and _hits(trial.user_attrs, tol):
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


def _settings(study: optuna.Study) -> dict[str, Any]:
    settings = study.user_attrs.get(_SETTINGS_ATTR)
    if settings is None:
        raise ValueError(f"study {study.study_name!r} was not made by qdlib.bo.run_study")
    return settings


def _stored_targets(study: optuna.Study) -> np.ndarray:
    return np.array(_settings(study)["t_target_meV"], dtype=float)


def _selection_args(
    study: optuna.Study, tolerance: float | None, U_target_meV: float | ArrayLike | None
) -> tuple[float, np.ndarray | None]:
    stored = study.user_attrs.get(_SELECTION_ATTR, {})
    tol = stored.get("tolerance", DEFAULT_TOLERANCE) if tolerance is None else tolerance
    _check_tolerance(tol)
    U = stored.get("U_target_meV") if U_target_meV is None else U_target_meV
    return float(tol), _U_targets(U)


def _target(t_target_meV: float) -> float:
    t = float(t_target_meV)
    if not (math.isfinite(t) and t != 0):
        raise ValueError(f"t_target_meV must be finite and non-zero, got {t_target_meV!r}")
    return abs(t)


def _targets(t_target_meV: float | ArrayLike, bond: int) -> np.ndarray:
    """Per-bond ``|t~|`` (NaN: no target); the loss bond's must be finite and non-zero."""
    t = np.atleast_1d(np.array(t_target_meV, dtype=float))
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t_target_meV must be a scalar or 1D per bond, got shape {t.shape}")
    if np.any(np.isinf(t)) or np.any(t == 0):
        raise ValueError(f"t_target_meV must be finite and non-zero (or NaN), got {t.tolist()}")
    if int(bond) != bond or not 0 <= bond < t.size:
        raise ValueError(f"bond must be an integer in [0, {t.size}), got {bond!r}")
    if np.isnan(t[bond]):
        raise ValueError(f"the loss bond {bond} needs a target, t_target_meV = {t.tolist()}")
    return np.abs(t)


def _U_targets(U_target_meV: float | ArrayLike | None) -> np.ndarray | None:
    if U_target_meV is None:
        return None
    U = np.atleast_1d(np.array(U_target_meV, dtype=float))
    if U.ndim != 1 or not np.all(np.isfinite(U) & (U > 0)):
        raise ValueError(f"U_target_meV must be positive and finite, got {U_target_meV!r}")
    return U


def _U_errors(U_meV: np.ndarray, U_targets: np.ndarray | None) -> np.ndarray:
    """Largest ``|U_i/U~_i - 1|`` over the dots, per row (NaN without a target)."""
    if U_targets is None:
        return np.full(len(U_meV), np.nan)
    if U_targets.size not in (1, U_meV.shape[1]):
        raise ValueError(f"U_target_meV has {U_targets.size} values for {U_meV.shape[1]} dots")
    with np.errstate(invalid="ignore"):
        return np.max(np.abs(U_meV / U_targets - 1.0), axis=1)


def _rel_errors(t_meV: np.ndarray, targets: np.ndarray) -> np.ndarray:
    return np.abs(np.abs(t_meV) / targets - 1.0)


def _check_shapes(ev: Evaluation, targets: np.ndarray) -> None:
    n_bond = len(targets)
    sizes = {
        "t_meV": (n_bond,),
        "J_meV": (0, n_bond),
        "U_meV": (0, n_bond + 1),
        "e_meV": (0, n_bond + 1),
    }
    for name, allowed in sizes.items():
        if getattr(ev, name).size not in allowed:
            raise ValueError(
                f"accepted Evaluation.{name} has {getattr(ev, name).size} values, expected "
                f"{' or '.join(map(str, allowed))} for {n_bond} bond(s)"
            )
    if not np.all(np.isfinite(ev.t_meV[~np.isnan(targets)])):  # untargeted bonds may be NaN
        raise ValueError(
            f"accepted Evaluation.t_meV must be finite on the targeted bonds, got "
            f"{ev.t_meV.tolist()}"
        )


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def _check_tolerance(tol: float) -> None:
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance must be finite and > 0, got {tol!r}")


def _json_list(a: np.ndarray) -> list[float | None]:
    return [None if math.isnan(x) else x for x in np.asarray(a, dtype=float).tolist()]


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy values as plain JSON types and NaN as None (portable JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and math.isnan(obj):
        return None
    return obj
