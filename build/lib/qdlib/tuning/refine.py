"""Newton refinement of a study's best trial with the layout's virtual gates.

The Gaussian process finds the basin of the targets quickly (a few tens of trials put ``t`` and
``U`` within tens of per cent) but then refines a 1 % tolerance slowly: the loss is a narrow dip
in the search box (six parameters, five once the plungers are equalised). Near a good trial the
model is smooth in the gate voltages, so a Newton step on the Jacobian (the virtual-gate matrix
of the search parameters) lands on target in one to three steps.

Residuals (:func:`residuals`). With ``r_b = |t_b|/t~_b`` on every targeted bond and, with a
``U`` tolerance, ``u_i = U_i/U~_i`` on every dot,

.. math::

    \\rho = \\bigl(\\ln r_b / \\tau_t,\\ \\ln u_i / \\tau_U\\bigr),

so ``|rho_k| <~ 1`` on target (``tau`` the tolerances). ``t`` is exponential in the barrier
voltages, so ``ln t`` is the nearly linear coordinate.

Step (:func:`newton_point`). In coordinates scaled to the search box, ``z = (x - low)/(high -
low)``, the Jacobian ``J = d rho / d z`` comes from forward differences of a *probe*: the same
physics as the trials (SVM, plunger equalisation) with a deterministic ``U`` quadrature, since
a vegas estimate's noise would swamp the differences. The step is the minimum-norm solution of
``J dz = -rho`` on the targets outside half their tolerance (``|rho_k| > 1/2``,
:data:`BAND`): there are more parameters than targets, the solution manifold is a surface, and
the smallest move onto it is the one to take (the SVD is truncated at :data:`RCOND`). A target
within that band is held there (``rho_k = +-1/2``) only where the step would carry it beyond,
as far as the missed targets allow. It
is damped by ``2^-k`` on the ``k``-th try from the same base, capped at ``trust`` of the box
per parameter, and clipped to the box; a parameter on its bound that the step pushes outward
stays there while the others solve without it. The targets often lie near the SVM's boundary (large
``t`` means low barriers, close to merged wells): when the first-order SVM decision ``d_0 + g
. dz`` of the step falls below :attr:`Refinement.margin` ``d_0``, the step is the smallest that
meets the targets with the decision held there.

Driving (:class:`NewtonRefiner`). An Optuna callback: after every trial it takes the best
valid trial with every target within a factor ``1 + basin`` and which has had fewer
than ``max_tries`` Newton tries, and, unless the study is on target, enqueues the Newton point
as the next trial (Optuna's ``enqueue_trial``), tagged ``newton_from`` (the base's number),
``newton_try`` and ``newton_probes`` (evaluations spent on the Jacobian). A Newton trial is a
trial like any other: it counts towards ``n_trials`` and trials-to-target, and the sampler sees
it. Everything is derived from the stored trials (a resumed study first enqueues what they
call for), so an interrupted study resumes the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from qdlib.tuning.loss import Evaluation, Evaluator, Targets, hits_target
from qdlib.tuning.space import SearchSpace

__all__ = [
    "DEFAULT_BASIN",
    "NewtonRefiner",
    "Refinement",
    "newton_point",
    "residuals",
]

STEP_RULE = "missed targets, the others held within half their tolerance"
"""What :func:`newton_point` solves for (stored with a study's settings)."""

BAND = 0.5
"""A target is solved for when ``|rho| > BAND`` (half its tolerance), and one within it is
held at ``+-BAND`` where the step would carry it beyond: margin for the nonlinearity and for
the vegas noise of ``U`` that the probe does not see."""

DEFAULT_BASIN = 1.0
"""A trial Newton starts from has every target within a factor ``1 + basin``."""

RCOND = 1e-2
"""Singular values of the Jacobian below this fraction of the largest are dropped: two
symmetric dots have nearly parallel ``U_0`` and ``U_1`` rows, and chasing their small
difference would need moves far outside any trust region."""


@dataclass(frozen=True)
class Refinement:
    """Settings of the Newton refinement (module docstring).

    Attributes
    ----------
    basin
        A base trial has ``t`` (every targeted bond) and ``U`` (with a tolerance) within a
        factor ``1 + basin`` of their targets, > 0.
    max_tries
        Newton trials from one base before the sampler alone goes on, >= 1.
    trust
        Largest step per parameter, as a fraction of its range, in ``(0, 1]``.
    step
        Forward-difference step, as a fraction of each parameter's range, in ``(0, 0.1]``.
    margin
        A step keeps the SVM decision (to first order) at least this fraction of the
        base's, in ``[0, 1]``.
    """

    basin: float = DEFAULT_BASIN
    max_tries: int = 3
    trust: float = 0.1
    step: float = 0.005
    margin: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.basin) and self.basin > 0):
            raise ValueError(f"basin must be finite and > 0, got {self.basin!r}")
        if not (isinstance(self.max_tries, int) and self.max_tries >= 1):
            raise ValueError(f"max_tries must be an integer >= 1, got {self.max_tries!r}")
        if not 0 < self.trust <= 1:
            raise ValueError(f"trust must be in (0, 1], got {self.trust!r}")
        if not 0 < self.step <= 0.1:
            raise ValueError(f"step must be in (0, 0.1], got {self.step!r}")
        if not 0 <= self.margin <= 1:
            raise ValueError(f"margin must be in [0, 1], got {self.margin!r}")

    def as_dict(self) -> dict[str, Any]:
        """The settings as stored with a study, with the rule the step follows (``solve``):
        a study stored under another rule is not resumed with this one."""
        return {"basin": self.basin, "max_tries": self.max_tries, "trust": self.trust,
                "step": self.step, "margin": self.margin, "solve": STEP_RULE}


def residuals(targets: Targets, t_meV: Sequence[float], U_meV: Sequence[float]) -> np.ndarray:
    """``rho`` of the module docstring: ``ln(|t_b|/t~_b)/tau_t`` on the targeted bonds, then
    ``ln(U_i/U~_i)/tau_U`` on every dot when ``U`` has a tolerance (dimensionless)."""
    t = np.abs(np.asarray(t_meV, dtype=float))
    targeted = ~np.isnan(targets.t_meV)
    with np.errstate(divide="ignore"):
        rho = np.log(t[targeted] / targets.t_meV[targeted]) / targets.t_tolerance
    if targets.U_tolerance is None:
        return rho
    U = np.asarray(U_meV, dtype=float)
    u = np.log(U / np.broadcast_to(targets.U_meV, U.shape)) / targets.U_tolerance
    return np.concatenate([rho, u])


def _accepted_residuals(targets: Targets, ev: Evaluation) -> np.ndarray | None:
    if not ev.accepted:
        return None
    rho = residuals(targets, ev.t_meV, ev.U_meV)
    return rho if np.all(np.isfinite(rho)) else None


def newton_point(
    probe: Evaluator,
    space: SearchSpace,
    targets: Targets,
    x0: np.ndarray,
    rho0: np.ndarray,
    *,
    damping: float = 1.0,
    settings: Refinement = Refinement(),
) -> tuple[np.ndarray, int] | None:
    """The Newton point from ``x0`` (in the order of :attr:`SearchSpace.names`: the gate
    voltages, then the pitch unless it is fixed) whose residuals are ``rho0``, and the probe
    evaluations spent; ``None`` when the probe
    holds no valid model at ``x0``, no parameter moves the residuals, or the step does not
    move (every useful parameter on its bound).

    A parameter whose forward and backward probes both leave the valid region keeps its
    value (its column of the Jacobian is zero).
    """
    low, high = space.low, space.high
    span = high - low
    x0 = np.clip(np.asarray(x0, dtype=float), low, high)
    n_probe = 1
    start = probe(*space.split(x0))
    base = _accepted_residuals(targets, start)
    if base is None:
        return None
    jac = np.zeros((base.size, x0.size))
    grad = np.zeros(x0.size)  # d decision / dz
    for i in range(x0.size):
        for sign in (1.0, -1.0):
            x = x0.copy()
            x[i] = np.clip(x0[i] + sign * settings.step * span[i], low[i], high[i])
            if x[i] == x0[i]:
                continue
            n_probe += 1
            ev = probe(*space.split(x))
            rho = _accepted_residuals(targets, ev)
            if rho is not None:
                dz_i = (x[i] - x0[i]) / span[i]
                jac[:, i] = (rho - base) / dz_i
                grad[i] = (ev.decision - start.decision) / dz_i
                break
    if not np.any(jac):
        return None
    rho0 = np.asarray(rho0, dtype=float)
    z0 = (x0 - low) / span
    margin = settings.margin * start.decision
    # Targets well within tolerance are inequalities, not equalities: solve for the others
    # and hold one back at half its tolerance only where the step would carry it beyond (as
    # least-squares rows: where they conflict with the missed targets, a compromise). Pinning
    # every residual to 0 would waste the freedom the tolerances leave, and where fewer
    # parameters act than there are targets (an array's U and t both follow its barriers once
    # the plungers are equalised) it would stop the step halfway to the missed targets.
    rows = np.abs(rho0) > BAND
    if not rows.any():
        rows[:] = True
    # A missed target is solved for; one within its tolerance but beyond the band only back to
    # the band's edge, so that it pulls no harder than it must against the missed ones.
    goal = np.where(np.abs(rho0) > 1.0, -rho0, BAND * np.sign(rho0) - rho0)
    goal[np.abs(rho0) <= BAND] = -rho0[np.abs(rho0) <= BAND]  # all within the band: to 0
    while True:
        free = np.ones(x0.size, dtype=bool)
        while True:
            a, g = jac[rows] * free, grad * free
            dz = _min_norm(a, goal[rows])
            if start.decision + g @ dz < margin:
                # The step would leave the SVM's accepted region: take the smallest step that
                # meets the targets with the decision kept at the margin (one active
                # constraint).
                dz = _min_norm(np.vstack([a, g]), np.append(goal[rows], margin - start.decision))
            # A parameter on its bound that the step pushes outward stays there, and the
            # others solve without it (an active set: clipping alone would lose what they
            # can do).
            pushed = free & (((z0 <= 0) & (dz < 0)) | ((z0 >= 1) & (dz > 0)))
            if not pushed.any():
                break
            free &= ~pushed
        predicted = rho0 + jac @ dz
        leaving = ~rows & (np.abs(predicted) > BAND)
        if not leaving.any():
            break
        rows |= leaving
        goal[leaving] = BAND * np.sign(predicted[leaving]) - rho0[leaving]
    largest = np.max(np.abs(dz))
    if largest == 0:
        return None
    dz *= min(1.0, settings.trust / largest) * damping  # damped after the cap: retries shrink
    x = np.clip(x0 + dz * span, low, high)
    return (x, n_probe) if np.any(x != x0) else None


def _min_norm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimum-norm least-squares ``a x = b``, rows scaled to unit norm first, so that
    :data:`RCOND` compares directions, not the rows' units."""
    norm = np.linalg.norm(a, axis=1)
    norm[norm == 0] = 1.0
    return np.linalg.lstsq(a / norm[:, None], b / norm, rcond=RCOND)[0]


@dataclass(frozen=True, eq=False)
class NewtonRefiner:
    """Optuna callback enqueuing Newton trials (module docstring).

    Attributes
    ----------
    probe
        Deterministic twin of the study's physics (same SVM and equalisation).
    space, targets
        The study's.
    n_trials
        The study's budget of COMPLETE trials: no trial is enqueued past it.
    settings
        :class:`Refinement`.
    """

    probe: Evaluator
    space: SearchSpace
    targets: Targets
    n_trials: int
    settings: Refinement = Refinement()
    _stuck: set[int] = field(default_factory=set, init=False, repr=False)
    """Bases from which no step moves (recomputed after a restart, at one Jacobian each)."""

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        self.enqueue_next(study)

    def enqueue_next(self, study: optuna.Study) -> None:
        """Enqueue the Newton trial the stored trials call for, if any."""
        trials = study.get_trials(deepcopy=False)
        # One Newton trial at a time; other workers' sampler trials may run meanwhile.
        if any(t.state == TrialState.WAITING or (
                t.state == TrialState.RUNNING and "newton_from" in t.user_attrs)
               for t in trials):
            return
        complete = [t for t in trials if t.state == TrialState.COMPLETE]
        if len(complete) >= self.n_trials:
            return
        base = self._base(complete, trials)
        if base is None:
            return
        tries = _tries(trials, base.number)
        x0 = np.array([base.params[name] for name in self.space.names], dtype=float)
        rho0 = residuals(self.targets, _floats(base.user_attrs["t_meV"]),
                         _floats(base.user_attrs["U_meV"]))
        found = newton_point(self.probe, self.space, self.targets, x0, rho0,
                             damping=0.5**tries, settings=self.settings)
        if found is None:
            self._stuck.add(base.number)
            return
        x, n_probe = found
        if any(_same_point(t, self.space.names, x) for t in trials):
            self._stuck.add(base.number)  # a step back to a point already tried
            return
        study.enqueue_trial(
            dict(zip(self.space.names, x.tolist(), strict=True)),
            user_attrs={"newton_from": base.number, "newton_try": tries + 1,
                        "newton_probes": n_probe},
            skip_if_exists=True,  # another worker may have enqueued the same step
        )

    def _base(
        self, complete: Sequence[FrozenTrial], trials: Sequence[FrozenTrial]
    ) -> FrozenTrial | None:
        """The complete, valid trial with the smallest worst log error, within the basin and
        with tries left; ``None`` when there is none or a trial already meets the targets."""
        limit = math.log1p(self.settings.basin)
        best, best_score = None, math.inf
        for t in complete:
            attrs = t.user_attrs
            if not attrs.get("accepted"):
                continue
            if hits_target(attrs, self.targets):
                return None
            rho = residuals(self.targets, _floats(attrs["t_meV"]), _floats(attrs["U_meV"]))
            if not (rho.size and np.all(np.isfinite(rho))):
                continue
            score = float(np.max(np.abs(rho * _tolerances(self.targets, rho.size))))
            if score <= limit and score < best_score and t.number not in self._stuck and (
                _tries(trials, t.number) < self.settings.max_tries
            ):
                best, best_score = t, score
        return best


def _same_point(trial: FrozenTrial, names: Sequence[str], x: np.ndarray) -> bool:
    if set(trial.params) != set(names):
        return False
    return bool(np.allclose([trial.params[n] for n in names], x, rtol=1e-9, atol=1e-12))


def _tries(trials: Sequence[FrozenTrial], base: int) -> int:
    # A PRUNED Newton trial was never evaluated (a repeat two workers enqueued, or the study
    # full): not a try.
    return sum(t.user_attrs.get("newton_from") == base and t.state != TrialState.PRUNED
               for t in trials)


def _tolerances(targets: Targets, n: int) -> np.ndarray:
    """Per residual, its tolerance (``rho * tau`` is the log error)."""
    n_t = int(np.sum(~np.isnan(targets.t_meV)))
    tau = np.full(n, targets.t_tolerance)
    if targets.U_tolerance is not None:
        tau[n_t:] = targets.U_tolerance
    return tau


def _floats(values: Sequence[Any]) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)
