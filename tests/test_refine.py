"""Newton refinement with the virtual gates, on synthetic physics with a known target surface."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import optuna
import pytest
import tuning_args
from optuna.trial import TrialState

from qdlib.tuning import engine
from qdlib.tuning.loss import Evaluation, Targets
from qdlib.tuning.refine import NewtonRefiner, Refinement, newton_point, residuals
from qdlib.tuning.space import SearchSpace

optuna.logging.set_verbosity(optuna.logging.WARNING)

T, U = 0.8, 9.0
SPACE = SearchSpace.box(("B0", "P0", "B1"), voltage_bounds_V=(-2.0, 2.0),
                        pitch_bounds_nm=(90.0, 130.0))
TARGETS = Targets(t_meV=T, t_tolerance=0.01, U_meV=U, U_tolerance=0.02,
                  detuning_tolerance_meV=0.05)


def log_linear(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
    """ln t and ln U affine in X: one Newton step from anywhere lands on the target surface.

    The "SVM" accepts B1 < 1.5; the on-site energies are equal (as after the plunger
    correction).
    """
    B0, P0, B1 = voltages_V
    decision = 1.5 - B1
    if decision <= 0:
        return Evaluation(False, decision)
    t = T * math.exp(2.0 * B1 - 0.5 * B0 - (pitch_nm - 110.0) / 20.0)
    u = U * math.exp(0.1 * (P0 - 0.5) - (pitch_nm - 110.0) / 200.0)
    return Evaluation(True, decision, t_meV=t, U_meV=[u, u * 1.001], e_meV=[0.0, 0.0],
                      J_meV=4 * t**2 / u)


def _rho(x: np.ndarray) -> np.ndarray:
    ev = log_linear(x[:-1], float(x[-1]))
    return residuals(TARGETS, ev.t_meV, ev.U_meV)


def test_residuals_are_log_errors_over_the_tolerance():
    rho = residuals(TARGETS, [-0.8 * 1.01], [9.0, 9.0 * 0.98])
    np.testing.assert_allclose(rho, [math.log(1.01) / 0.01, 0.0, math.log(0.98) / 0.02])
    # Without a U tolerance U is not a target: only t.
    t_only = Targets(t_meV=[math.nan, T], bond=1, U_meV=U)
    np.testing.assert_allclose(residuals(t_only, [5.0, T * 2], [1.0, 1.0]), [math.log(2) / 0.01])


def test_one_newton_step_solves_a_log_linear_model():
    x0 = np.array([0.3, 0.1, 0.2, 112.0])
    rho0 = _rho(x0)
    assert np.max(np.abs(rho0)) > 10  # far off target, in units of the tolerance
    x, n_probe = newton_point(log_linear, SPACE, TARGETS, x0, rho0,
                              settings=Refinement(trust=1.0))
    assert n_probe == 1 + 4
    # Forward differences of an exactly log-linear model are exact: the step lands on target.
    np.testing.assert_allclose(_rho(x), 0.0, atol=0.06)  # U1 sits 0.1 % above U0 (0.05 rho)
    # The minimum-norm step: no move along the target surface (its normal space only).
    jac = np.array([[-0.5, 0.0, 2.0, -1.0 / 20], [0.0, 0.1, 0.0, -1.0 / 200]]) * (
        SPACE.high - SPACE.low)
    dz = (x - x0) / (SPACE.high - SPACE.low)
    null = np.linalg.svd(jac)[2][2:]
    np.testing.assert_allclose(null @ dz, 0.0, atol=1e-6)


def test_a_target_within_its_tolerance_does_not_hold_back_the_others():
    """Where ``t`` and ``U`` follow one combination of the gates (an array's barriers once its
    plungers are equalised), pinning a ``U`` that is within its tolerance to its target would
    pull against ``t``; the step reaches ``t`` and lets ``U`` move within its tolerance."""

    def coupled(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        s = voltages_V[2] - 0.25 * voltages_V[0]  # the one combination both follow
        t, u = T * math.exp(2.0 * s), U * math.exp(-0.01 * (s + 0.2))
        return Evaluation(True, 1.0, t_meV=t, U_meV=[u, u], e_meV=[0.0, 0.0])

    x0 = np.array([0.0, 0.0, -0.1, 110.0])
    ev = coupled(x0[:-1], 110.0)
    rho0 = residuals(TARGETS, ev.t_meV, ev.U_meV)
    # t 18 % low (raise s), U 0.1 % low, within its 2 % (lower s): the two pull apart.
    assert rho0[0] < -15 and np.all((-0.1 < rho0[1:]) & (rho0[1:] < 0))
    x, _ = newton_point(coupled, SPACE, TARGETS, x0, rho0, settings=Refinement(trust=1.0))
    after = coupled(x[:-1], float(x[-1]))
    rho = residuals(TARGETS, after.t_meV, after.U_meV)
    assert abs(rho[0]) < 0.05 and np.all(np.abs(rho[1:]) <= 1.0), rho  # t on, U within
    # A U the step would push beyond its tolerance is held back inside it, at a cost in t.
    tight = replace(TARGETS, U_tolerance=0.0012)
    rho0 = residuals(tight, ev.t_meV, ev.U_meV)
    assert np.all(np.abs(rho0[1:]) < 1.0)
    x, _ = newton_point(coupled, SPACE, tight, x0, rho0, settings=Refinement(trust=1.0))
    after = residuals(tight, *(lambda e: (e.t_meV, e.U_meV))(coupled(x[:-1], float(x[-1]))))
    assert np.all(np.abs(after[1:]) < 1.0) and rho0[0] < after[0] < 0, after


def test_the_step_is_capped_damped_and_kept_in_the_box():
    x0 = np.array([1.9, 0.1, -1.9, 129.0])
    rho0 = _rho(x0)
    (x, _), (half, _) = (newton_point(log_linear, SPACE, TARGETS, x0, rho0, damping=d)
                         for d in (1.0, 0.5))
    span = SPACE.high - SPACE.low
    assert np.max(np.abs(x - x0) / span) == pytest.approx(0.1)  # the trust cap
    assert np.all((SPACE.low <= x) & (x <= SPACE.high))
    # Damped after the cap: a retry is half the capped step, not the cap again.
    np.testing.assert_allclose(half, x0 + (x - x0) / 2, rtol=1e-9)


def test_no_step_where_the_probe_holds_no_model():
    x0 = np.array([0.0, 0.0, 1.8, 110.0])  # rejected
    assert newton_point(log_linear, SPACE, TARGETS, x0, np.ones(3)) is None


def _run(refine: Refinement | None, n_trials: int = 40, storage=None, seed: int = 0):
    return tuning_args.study(
        log_linear, space=SPACE, n_trials=n_trials, t_target_meV=T, seed=seed,
        tolerance=0.01, U_target_meV=U, U_tolerance=0.02, detuning_tolerance_meV=0.05,
        mode="constraint", refine=refine, storage=storage, study_name="refine",
    )


def _first_hit(study: optuna.Study) -> int | None:
    hits = [t.number for t in study.get_trials(states=(TrialState.COMPLETE,))
            if engine.hits_target(t.user_attrs, TARGETS)]
    return hits[0] if hits else None


def test_a_study_with_newton_reaches_the_targets_long_before_the_sampler_alone():
    plain = _run(None)
    newton = _run(Refinement())
    hit, plain_hit = _first_hit(newton), _first_hit(plain)
    # 1 % on t and 2 % on U: a thin shell in a 4-d box, which the GP alone takes long to find.
    assert hit is not None and hit < 20 and (plain_hit is None or plain_hit > hit + 10)
    tagged = [t for t in newton.trials if "newton_from" in t.user_attrs]
    assert tagged and newton.trials[hit] in tagged
    for t in tagged:  # each starts from an earlier, valid trial, and says what it cost
        base = newton.trials[t.user_attrs["newton_from"]]
        assert base.number < t.number and base.user_attrs["accepted"]
        assert t.user_attrs["newton_probes"] >= 2
        assert 1 <= t.user_attrs["newton_try"] <= Refinement().max_tries


def test_refinement_is_part_of_the_stored_settings_and_resumes(tmp_path):
    db = tmp_path / "s.db"
    first = [t.params for t in _run(Refinement(), n_trials=1, storage=db).trials]
    resumed = _run(Refinement(), n_trials=40, storage=db)
    whole = _run(Refinement(), n_trials=40, storage=tmp_path / "whole.db")
    assert len(first) == 1 and resumed.trials[0].params == first[0]
    # The Newton trial after trial 0 depends on the stored trials only: the same on resume.
    assert resumed.trials[1].user_attrs["newton_from"] == 0
    assert resumed.trials[1].params == whole.trials[1].params
    assert _first_hit(resumed) is not None
    with pytest.raises(ValueError, match="refine"):
        _run(Refinement(basin=0.2), n_trials=40, storage=db)


def test_no_newton_trial_past_the_budget_or_after_a_hit():
    study = _run(Refinement(), n_trials=40)
    assert _first_hit(study) is not None and len(study.trials) < 40
    assert not study.get_trials(states=(TrialState.WAITING,))
    refiner = NewtonRefiner(log_linear, SPACE, TARGETS, n_trials=40)
    refiner(study, study.trials[-1])  # budget left, but on target: nothing to refine
    assert not study.get_trials(states=(TrialState.WAITING,))
    short = _run(Refinement(), n_trials=1)  # Newton would go next (test above): not past 1
    assert len(short.trials) == 1 and not short.get_trials(states=(TrialState.WAITING,))
    refiner(short, short.trials[-1])  # with budget left and no hit, it would
    assert len(short.get_trials(states=(TrialState.WAITING,))) == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"basin": 0.0}, "basin"), ({"max_tries": 0}, "max_tries"), ({"trust": 1.5}, "trust"),
     ({"step": 0.5}, "step"), ({"margin": 2.0}, "margin")],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Refinement(**kwargs)


def test_a_step_towards_the_svm_boundary_keeps_its_margin():
    """With the "SVM" accepting B1 < 0.3 the minimum-norm step (mostly B1, t's strongest
    gate) would cross it: the step keeps half the base's decision and reaches the target with
    B0 and the pitch instead."""

    def bounded(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        ev = log_linear(voltages_V, pitch_nm)
        decision = 0.3 - voltages_V[2]
        return replace(ev, decision=decision) if decision > 0 else Evaluation(False, decision)

    x0 = np.array([2.0, 0.5, 0.1, 130.0])  # decision 0.2, ln(t/t~) = -1.8
    rho0 = residuals(TARGETS, *(lambda ev: (ev.t_meV, ev.U_meV))(bounded(x0[:-1], x0[-1])))
    x, _ = newton_point(bounded, SPACE, TARGETS, x0, rho0, settings=Refinement(trust=1.0))
    ev = bounded(x[:-1], float(x[-1]))
    assert ev.accepted and ev.decision == pytest.approx(0.5 * 0.2, rel=1e-6)
    np.testing.assert_allclose(residuals(TARGETS, ev.t_meV, ev.U_meV), 0.0, atol=0.06)
    # Without the boundary the same step would have crossed it.
    free, _ = newton_point(log_linear, SPACE, TARGETS, x0, rho0, settings=Refinement(trust=1.0))
    assert free[2] > 0.3


def test_a_parameter_on_its_bound_stays_there_and_the_others_make_up_for_it():
    x0 = np.array([0.0, -0.5, -1.0, 90.0])  # U on target, t low: the plain step shortens a
    rho0 = _rho(x0)
    x, _ = newton_point(log_linear, SPACE, TARGETS, x0, rho0, settings=Refinement(trust=1.0))
    assert x[-1] == 90.0
    np.testing.assert_allclose(_rho(x), 0.0, atol=0.06)
    # Physics that only the pitch moves, with the pitch on its bound: no step at all (rather
    # than a repeat of the base).
    pitch_only = lambda v, a: log_linear(np.array([0.0, -0.5, -1.0]), a)  # noqa: E731
    assert newton_point(pitch_only, SPACE, TARGETS, x0, rho0) is None


def test_a_study_at_a_fixed_pitch_never_varies_it_and_newton_still_lands():
    """``low == high`` fixes the pitch: no Optuna parameter, every trial (Newton ones too) at
    it; the target surface of ``log_linear`` still crosses the voltage box there."""
    fixed = SearchSpace.box(("B0", "P0", "B1"), voltage_bounds_V=(-2.0, 2.0),
                            pitch_bounds_nm=(110.0, 110.0))
    assert fixed.fixed_pitch and fixed.names == ("B0", "P0", "B1")
    assert fixed.low.tolist() == [-2.0] * 3 and fixed.high.tolist() == [2.0] * 3
    np.testing.assert_array_equal(fixed.split([0.1, 0.2, 0.3])[0], [0.1, 0.2, 0.3])
    assert fixed.split([0.1, 0.2, 0.3])[1] == 110.0
    assert fixed.params({"B0": 0.0, "P0": 0.0, "B1": 0.0, "a": 110.0}) == dict.fromkeys(
        ("B0", "P0", "B1"), 0.0)
    with pytest.raises(ValueError, match=r"a = 100\.0 nm not in"):
        fixed.params({"B0": 0.0, "P0": 0.0, "B1": 0.0, "a": 100.0})
    with pytest.raises(ValueError, match="a point has keys"):
        SPACE.params({"B0": 0.0, "P0": 0.0, "B1": 0.0})  # a free pitch needs its value
    study = tuning_args.study(
        log_linear, space=fixed, n_trials=40, t_target_meV=T, seed=0, tolerance=0.01,
        U_target_meV=U, U_tolerance=0.02, detuning_tolerance_meV=0.05, mode="constraint",
        refine=Refinement(), initial_points=[{"B0": 0.0, "P0": 0.0, "B1": 0.0, "a": 110.0}],
    )
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert all("a" not in t.params and t.user_attrs["pitch_nm"] == 110.0 for t in trials)
    assert trials[0].params == {"B0": 0.0, "P0": 0.0, "B1": 0.0}  # the start point, as given
    hit = _first_hit(study)
    assert hit is not None and "newton_from" in study.trials[hit].user_attrs
