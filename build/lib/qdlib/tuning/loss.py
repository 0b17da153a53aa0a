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

Targets (:class:`Targets`). A Hubbard simulator needs the whole model on target: ``|t|`` on
every targeted bond within ``t_tolerance``, optionally ``U`` on every dot within
``U_tolerance`` and the on-site energies within ``detuning_tolerance_meV`` of each other
(``max_ij |e_i - e_j|``). A trial *meets the targets* when all of the given ones hold, and its
model is valid (:class:`Evaluation`). The study loss (``loss="hubbard"``, the default) is the
sum of the paper's per-target terms ``|log10((r + 1)/2)|`` for ``r = |t|/|t~|`` (the loss
bond) and, with a ``U`` target, the worst ``U_i/U~_i``, capped below :data:`PENALTY`
(:func:`capped`), so that every accepted loss lies strictly below every rejected one.
``loss="lattice"`` sums the ``t`` terms over every targeted bond instead of the loss bond's
alone, for an array whose bonds are all tuned at once
(:class:`qdlib.tuning.physics.LatticeObjective`); with one bond it is ``"hubbard"``.
``loss="paper"`` is the paper's uncapped single-``t`` loss (``config/paper.yaml``). The
detuning is not a loss term: :mod:`qdlib.tuning.physics` removes it inside each trial with the
virtual plunger gates, so only the target check reads it.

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from qdlib._util import freeze_vectors as _freeze_vectors

__all__ = [
    "DEFAULT_TOLERANCE",
    "LOSSES",
    "MODES",
    "PENALTY",
    "TARGET_MODELS",
    "Evaluation",
    "Evaluator",
    "Mode",
    "Targets",
    "U_rel_errors",
    "capped",
    "check_evaluation",
    "check_mode",
    "check_tolerance",
    "detuning_meV",
    "hits_target",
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

LOSSES: tuple[str, ...] = ("hubbard", "paper", "lattice")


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


def capped(f: ArrayLike) -> float | np.ndarray:
    """``PENALTY f / (f + PENALTY)``: ``f (1 - f/PENALTY + ...)`` near 0, strictly below
    :data:`PENALTY` for every finite ``f >= 0`` (monotone, so the order of accepted trials
    is kept). Rational rather than ``tanh``, which rounds to 1 already at ``f ~ 6``."""
    f = np.asarray(f, dtype=float)
    out = PENALTY * f / (f + PENALTY)
    return float(out) if out.ndim == 0 else out


def detuning_meV(e_meV: ArrayLike) -> float:
    """``max_ij |e_i - e_j|`` (meV); NaN for no on-site energies."""
    e = np.asarray(e_meV, dtype=float)
    return float(np.max(e) - np.min(e)) if e.size else math.nan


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
    has one bond; from :func:`qdlib.hubbard.model.hubbard_parameters` take ``t_meV =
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
    invalid_reason
        Why a point the SVM accepts has no valid ``N``-site model (missing wells, a dot's
        s-orbital outside the ``N`` lowest states, plungers that cannot equalise the on-site
        energies); empty when valid or when the SVM rejects it. Such a point is not
        ``accepted``.
    projection_weight
        ``(N,)`` weight of each dot's s-orbital in the ``N`` lowest states, where computed.
    voltages_V
        The tuned voltages actually evaluated when the physics moved them (the virtual-gate
        correction of the plungers); empty: those the sampler suggested.
    chain_voltages_V
        A chain step's whole chain as evaluated (its frozen plungers may move too); empty
        outside chains.
    certified
        ``t``, ``U``, ``J`` are the effective model's, from the many-body certificate
        (:mod:`qdlib.tuning.certified`), not the single-particle ones.
    """

    accepted: bool
    decision: float
    t_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    U_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    e_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    J_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    invalid_reason: str = ""
    projection_weight: np.ndarray = field(default_factory=lambda: np.empty(0))
    voltages_V: np.ndarray = field(default_factory=lambda: np.empty(0))
    chain_voltages_V: np.ndarray = field(default_factory=lambda: np.empty(0))
    certified: bool = False

    def __post_init__(self) -> None:
        if not math.isfinite(float(self.decision)):
            raise ValueError(f"decision must be finite, got {self.decision!r}")
        object.__setattr__(self, "accepted", bool(self.accepted))
        object.__setattr__(self, "decision", float(self.decision))
        if self.accepted and self.invalid_reason:
            raise ValueError("an accepted Evaluation has no invalid_reason")
        _freeze_vectors(
            self,
            ("t_meV", "U_meV", "e_meV", "J_meV", "projection_weight", "voltages_V",
             "chain_voltages_V"),
        )

    @property
    def invalid(self) -> bool:
        """Accepted by the SVM, refused by the physics."""
        return bool(self.invalid_reason)


TARGET_MODELS = ("card", "effective")
"""What a study's targets can be on (:attr:`Targets.model`)."""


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


@dataclass(frozen=True, eq=False)
class Targets:
    """The Hubbard model a study aims at, and when a trial counts as on target.

    Attributes
    ----------
    t_meV
        ``(n_bond,)`` target ``|t~|`` per bond (meV), NaN for an untargeted bond.
    bond
        The bond whose ``t`` enters the loss (its target is finite).
    t_tolerance
        Largest ``| |t|/|t~| - 1 |`` on every targeted bond, in ``(0, 1)``.
    U_meV
        Target ``U`` (one for every dot, or one per dot; meV), or ``None``.
    U_tolerance
        Largest ``|U_i/U~_i - 1|``; ``None`` with a ``U`` target: ``U`` only ranks the trials
        that meet the rest (the study then runs all its trials to choose among them).
    detuning_tolerance_meV
        Largest ``max_ij |e_i - e_j|`` (meV), or ``None`` for no detuning target.
    loss
        ``"hubbard"``, ``"lattice"`` (module docstring) or ``"paper"``.
    model
        Which model the targets are on: ``"card"``, the single-particle one (the paper's), or
        ``"effective"``, the one-band model fitted to the device's many-body levels
        (:mod:`qdlib.tuning.certified`): a trial is then judged on its certified values.
    """

    t_meV: np.ndarray
    bond: int = 0
    t_tolerance: float = DEFAULT_TOLERANCE
    U_meV: np.ndarray | None = None
    U_tolerance: float | None = None
    detuning_tolerance_meV: float | None = None
    loss: str = "hubbard"
    model: str = "card"

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_meV", parse_t_targets(self.t_meV, self.bond))
        if self.model not in TARGET_MODELS:
            raise ValueError(f"model must be one of {TARGET_MODELS}, got {self.model!r}")
        object.__setattr__(self, "U_meV", parse_U_targets(self.U_meV))
        check_tolerance(self.t_tolerance)
        if self.U_tolerance is not None:
            check_tolerance(self.U_tolerance)
            if self.U_meV is None:
                raise ValueError("U_tolerance needs a U target (U_target_meV)")
        det = self.detuning_tolerance_meV
        if det is not None and not (math.isfinite(det) and det > 0):
            raise ValueError(f"detuning_tolerance_meV must be finite and > 0, got {det!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.loss == "paper" and self.U_tolerance is not None:
            raise ValueError("the paper's loss has no U term: drop U_tolerance or use 'hubbard'")

    @property
    def stops(self) -> bool:
        """Whether meeting the targets ends a study (not when ``U`` only ranks)."""
        return self.U_meV is None or self.U_tolerance is not None

    def as_dict(self) -> dict:
        """JSON-able, for the study's stored settings."""
        return {
            "t_target_meV": [None if math.isnan(x) else x for x in self.t_meV.tolist()],
            "bond": int(self.bond),
            "t_tolerance": float(self.t_tolerance),
            "U_target_meV": None if self.U_meV is None else self.U_meV.tolist(),
            "U_tolerance": self.U_tolerance,
            "detuning_tolerance_meV": self.detuning_tolerance_meV,
            "loss": self.loss,
            "model": self.model,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Targets:
        t = [math.nan if x is None else x for x in d["t_target_meV"]]
        return cls(
            t_meV=np.array(t, dtype=float),
            bond=int(d["bond"]),
            t_tolerance=float(d["t_tolerance"]),
            U_meV=d.get("U_target_meV"),
            U_tolerance=d.get("U_tolerance"),
            detuning_tolerance_meV=d.get("detuning_tolerance_meV"),
            loss=d.get("loss", "hubbard"),
            model=d.get("model", "card"),
        )

    def loss_of(self, ev: Evaluation) -> float:
        """The study loss of an accepted evaluation."""
        if self.loss == "lattice":
            targeted = ~np.isnan(self.t_meV)
            f = float(np.sum(loss(ev.t_meV[targeted] / self.t_meV[targeted], 1.0)))
        else:
            f = float(loss(ev.t_meV[self.bond], self.t_meV[self.bond]))
        if self.loss == "paper":
            return f
        if self.U_meV is not None:
            f += float(np.max(loss(ev.U_meV / self.U_meV, 1.0)))
        return float(capped(f))

    def errors(
        self, t_meV: np.ndarray, U_meV: np.ndarray, e_meV: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per row of ``(n, n_bond)``, ``(n, n_dot)``, ``(n, n_dot)`` arrays: the ``t``
        errors ``(n, n_bond)``, the worst ``U`` error ``(n,)`` (NaN without a target) and the
        detuning ``(n,)`` (meV)."""
        t_rel = t_rel_errors(np.atleast_2d(t_meV), self.t_meV)
        U_rel = U_rel_errors(np.atleast_2d(U_meV), self.U_meV)
        e = np.atleast_2d(e_meV)
        det = np.full(len(e), np.nan)
        rows = np.any(np.isfinite(e), axis=1)  # chains pad the dots not modelled yet with NaN
        det[rows] = np.nanmax(e[rows], axis=1) - np.nanmin(e[rows], axis=1)
        return t_rel, U_rel, det

    def met(
        self, accepted: np.ndarray, t_rel: np.ndarray, U_rel: np.ndarray, det_meV: np.ndarray
    ) -> np.ndarray:
        """Rows that meet every given target (accepted, hence a valid model); ``U`` counts
        only with a ``U_tolerance``."""
        targeted = ~np.isnan(self.t_meV)
        with np.errstate(invalid="ignore"):
            ok = np.asarray(accepted, dtype=bool) & np.all(
                t_rel[:, targeted] <= self.t_tolerance, axis=1
            )
            if self.U_tolerance is not None:
                ok &= U_rel <= self.U_tolerance
            if self.detuning_tolerance_meV is not None:
                ok &= det_meV <= self.detuning_tolerance_meV
        return ok


def check_evaluation(ev: Evaluation, targets: np.ndarray, n_dots: int | None = None) -> None:
    """Sizes of an accepted evaluation: ``t`` on every bond, ``U`` and ``e`` on ``n_dots``
    dots (default ``n_bond + 1``, a chain's)."""
    n_bond = len(targets)
    n_dots = n_bond + 1 if n_dots is None else int(n_dots)
    sizes = {
        "t_meV": (n_bond,),
        "J_meV": (0, n_bond),
        "U_meV": (0, n_dots),
        "e_meV": (0, n_dots),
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
