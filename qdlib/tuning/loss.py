"""What one trial of a study scores: the loss, the penalty and the physics' verdict.

The physics enters a study as one callable, ``evaluate(voltages_V, pitch_nm) -> Evaluation``
(:data:`Evaluator`): it classifies the point (the SVM of the paper's section II, plus any later
physical check) and, for an accepted point, computes the Hubbard parameters.

Loss (:func:`loss`). ``f = |log10((|t/t~| + 1)/2)|`` for an accepted ``X``: 0 at the target,
slowly varying where ``|t| << |t~|``. For a rejected ``X`` the paper prints ``C = log10(1/2) =
-0.301``; under minimisation that makes every rejected point look better than a perfect hit
(``f >= 0``). We use :data:`PENALTY` ``= +log10(2)``, the value ``f`` takes for ``t -> 0`` (and
at ``|t| = 3 |t~|``), shaped by the SVM decision value (:func:`penalty`; ``docs/design.md``,
"Bayesian optimisation"). Only the magnitude of ``t`` counts: its sign is a basis convention
(``t < 0`` for the bonding-below-antibonding order).

Modes.

``"penalty"``
    The paper's: a rejected ``X`` scores the penalty; the sampler sees nothing else.
``"constraint"``
    The SVM decision value ``d`` is also passed to Optuna as the constraint ``c = -d``
    (:meth:`optuna.trial.Trial.set_constraint`; Optuna counts ``c <= 0`` as feasible, so
    ``d > 0`` accepted maps onto feasible up to the measure-zero boundary). ``GPSampler`` then
    fits a second GP to ``c`` and weights expected improvement by the probability of
    feasibility; TPE splits off infeasible trials. Rejected trials still need a finite
    objective value: a NaN would make Optuna mark the trial FAIL and drop its constraint, and
    ``GPSampler`` fits its objective GP to every COMPLETE trial, feasible or not. They score
    the penalty as in the penalty mode, so the two modes differ only by the constraint model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from qdlib._util import freeze_vectors as _freeze_vectors

__all__ = [
    "DEFAULT_TOLERANCE",
    "MODES",
    "PENALTY",
    "Evaluation",
    "Evaluator",
    "Mode",
    "U_rel_errors",
    "check_evaluation",
    "check_mode",
    "check_tolerance",
    "loss",
    "parse_U_targets",
    "parse_t_targets",
    "penalty",
    "relative_error",
    "t_rel_errors",
    "target_magnitude",
]

Mode = Literal["penalty", "constraint"]


PENALTY = math.log10(2.0)
"""Loss of a rejected ``X``: ``+log10(2)``, not the paper's ``log10(1/2)`` (module docstring)."""


DEFAULT_TOLERANCE = 0.01
"""Relative tolerance on ``|t|`` that counts as reaching the target."""


MODES: tuple[str, ...] = ("penalty", "constraint")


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
    target = target_magnitude(t_target_meV)
    r = np.abs(np.asarray(t_meV, dtype=float)) / target
    f = np.abs(np.log10((r + 1.0) / 2.0))
    return float(f) if f.ndim == 0 else f


def relative_error(t_meV: ArrayLike, t_target_meV: float) -> float | np.ndarray:
    """``| |t|/|t~| - 1 |``, the quantity the tolerance applies to."""
    target = target_magnitude(t_target_meV)
    err = np.abs(np.abs(np.asarray(t_meV, dtype=float)) / target - 1.0)
    return float(err) if err.ndim == 0 else err


def penalty(decision: float, slope: float) -> float:
    """Loss of a rejected ``X``: ``PENALTY (1 + s ln(1 + max(-decision, 0)))``.

    Still above :data:`PENALTY` (the loss at ``t -> 0``), but rising away from the SVM
    boundary, so the surrogate sees which way feasibility lies instead of a flat plateau;
    ``slope = 0`` is the paper's constant. The logarithm, not a saturating function: an RBF SVM
    with large ``C`` has decision values of hundreds across the box, and a penalty that
    saturates a few units from the boundary leaves the far box flat again.
    """
    return PENALTY * (1.0 + slope * math.log1p(max(-decision, 0.0)))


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


def target_magnitude(t_target_meV: float) -> float:
    t = float(t_target_meV)
    if not (math.isfinite(t) and t != 0):
        raise ValueError(f"t_target_meV must be finite and non-zero, got {t_target_meV!r}")
    return abs(t)


def parse_t_targets(t_target_meV: float | ArrayLike, bond: int) -> np.ndarray:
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


def parse_U_targets(U_target_meV: float | ArrayLike | None) -> np.ndarray | None:
    if U_target_meV is None:
        return None
    U = np.atleast_1d(np.array(U_target_meV, dtype=float))
    if U.ndim != 1 or not np.all(np.isfinite(U) & (U > 0)):
        raise ValueError(f"U_target_meV must be positive and finite, got {U_target_meV!r}")
    return U


def U_rel_errors(U_meV: np.ndarray, U_targets: np.ndarray | None) -> np.ndarray:
    """Largest ``|U_i/U~_i - 1|`` over the dots, per row (NaN without a target)."""
    if U_targets is None:
        return np.full(len(U_meV), np.nan)
    if U_targets.size not in (1, U_meV.shape[1]):
        raise ValueError(f"U_target_meV has {U_targets.size} values for {U_meV.shape[1]} dots")
    with np.errstate(invalid="ignore"):
        return np.max(np.abs(U_meV / U_targets - 1.0), axis=1)


def t_rel_errors(t_meV: np.ndarray, targets: np.ndarray) -> np.ndarray:
    return np.abs(np.abs(t_meV) / targets - 1.0)


def check_evaluation(ev: Evaluation, targets: np.ndarray) -> None:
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


def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def check_tolerance(tol: float) -> None:
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance must be finite and > 0, got {tol!r}")
