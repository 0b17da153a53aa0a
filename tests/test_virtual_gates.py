"""Virtual gates: the plunger correction to equal on-site energies, and what a trial does
with it (synthetic unit potentials of tests/test_hubbard.py)."""

from __future__ import annotations

import numpy as np
import pytest
from test_tuning_physics import PITCH, Filter, chain_dots

from qdlib.hubbard.levels import OnSite
from qdlib.hubbard.virtual_gates import EqualiseError, equalise_plungers, newton_step
from qdlib.states.lcho import WellError
from qdlib.tuning.physics import TwoDotObjective


def test_newton_step_solves_a_linear_model_in_one_step():
    rng = np.random.default_rng(0)
    for n in (2, 3, 4):
        A = -200.0 * np.eye(n) + rng.uniform(-30, 0, (n, n))  # own plunger dominates
        e = rng.uniform(-5, 5, n)
        delta = newton_step(e, A)
        assert np.ptp(e + A @ delta) == pytest.approx(0.0, abs=1e-10)
        assert delta.sum() == pytest.approx(0.0, abs=1e-14)


def test_equalise_converges_on_a_nonlinear_model_and_refuses_the_box():
    A = np.array([[-200.0, -20.0], [-20.0, -200.0]])

    offset = np.array([0.0, 30.0])  # dot 1 sits 30 meV higher at equal plungers

    def levels(v, source):
        e = offset + A @ v + 3.0 * v**2  # weakly nonlinear
        return OnSite(e_meV=e, arms_meV_per_V=A + np.diag(6.0 * v), projection_weight=np.ones(2),
                      source="wannier")

    eq = equalise_plungers(levels, [0.1, 0.15], [0, 1], bounds_V=(-2, 2), tol_meV=1e-6)
    assert eq.detuning_meV <= 1e-6 and 1 <= eq.steps <= 4
    assert eq.voltages_V.sum() == pytest.approx(0.25, abs=1e-12)  # the mean plunger is kept
    assert eq.voltages_V[1] - eq.voltages_V[0] == pytest.approx(30.0 / 180.0, rel=0.05)
    offset[1] = 300.0  # now equal levels need P1 - P0 ~ 1.7 V: above 2 V at this mean level
    with pytest.raises(EqualiseError, match="outside the box"):
        equalise_plungers(levels, [1.4, 1.5], [0, 1], bounds_V=(-2, 2), tol_meV=1e-6)


def test_equal_levels_without_a_valid_model_say_so_at_once():
    """Equal oscillator levels where the Wannier model is invalid (a dot's s-orbital weight
    below the floor): no plunger step can help, and the error must name the weight, not a
    detuning the plungers failed to close."""
    calls = []

    def levels(v, source):
        calls.append(source)
        if source == "wannier":
            raise WellError("dot(s) [0] keep only [0.85] of their s-orbital",
                            projection_weight=np.array([0.85, 0.99]))
        return OnSite(e_meV=np.zeros(2), arms_meV_per_V=-200.0 * np.eye(2),
                      projection_weight=np.array([0.85, 0.99]), source="oscillator")

    with pytest.raises(EqualiseError, match=r"model does not hold there: dot\(s\) \[0\]") as err:
        equalise_plungers(levels, [0.1, 0.1], [0, 1], bounds_V=(-2, 2), tol_meV=1e-3)
    np.testing.assert_array_equal(err.value.projection_weight, [0.85, 0.99])
    assert calls == ["wannier", "oscillator"]  # one look, not ten plunger steps


def test_equalised_symmetric_double_dot_has_equal_plungers():
    """Mirror symmetry (B0 = B2): equal levels need P0 = P1, from any start."""
    dots = chain_dots(2)
    start = np.array([-0.05, 0.09, 0.0, 0.12, -0.05])
    eq = dots.equalised(start, PITCH, tol_meV=1e-4)
    assert eq.detuning_meV <= 1e-4
    assert eq.voltages_V[1] == pytest.approx(eq.voltages_V[3], abs=1e-5)
    assert eq.voltages_V[1] + eq.voltages_V[3] == pytest.approx(0.21, abs=1e-12)
    np.testing.assert_array_equal(eq.voltages_V[[0, 2, 4]], start[[0, 2, 4]])
    # Hubbard parameters at the corrected point: equal on-site energies, a valid model.
    hp = dots.hubbard_at(eq.voltages_V, PITCH)
    assert np.ptp(hp.e_meV) <= 1e-4 and np.all(hp.projection_weight > 0.9)


def test_objective_reports_the_corrected_point_and_the_invalid_ones():
    dots = chain_dots(2)
    objective = TwoDotObjective(dots=dots, svm=Filter(0.5), equalise_tol_meV=1e-3)
    ev = objective(np.array([-0.05, 0.09, 0.0, 0.12, -0.05]), PITCH)
    assert ev.accepted and abs(ev.e_meV[0] - ev.e_meV[1]) <= 1e-3
    assert ev.voltages_V[1] == pytest.approx(ev.voltages_V[3], abs=1e-4)
    plain = TwoDotObjective(dots=dots, svm=Filter(0.5))(
        np.array([-0.05, 0.09, 0.0, 0.12, -0.05]), PITCH
    )
    # without the correction the detuned dots are no two-site model
    assert not plain.accepted and "min_projection_weight" in plain.invalid_reason
    flat = objective(np.zeros(5), PITCH)  # no wells: invalid, with the reason
    assert not flat.accepted and flat.invalid and "well" in flat.invalid_reason
    with pytest.raises(ValueError, match="equalise_tol_meV"):
        TwoDotObjective(dots=dots, svm=Filter(0.5), equalise_tol_meV=0.0)


def test_chain_correction_moves_every_plunger_of_the_model():
    """Three dots: the middle plunger sits higher; equal levels move all three plungers (the
    frozen ones too), keep their sum, and respect the mirror symmetry P0 = P2."""
    from qdlib.tuning.physics import ChainPhysics

    physics = ChainPhysics(dots=chain_dots(3), svm=Filter(1.0), equalise_tol_meV=1e-3)
    V = np.array([-0.05, 0.10, 0.0, 0.13, 0.0, 0.10, -0.05])
    ce = physics.evaluate(V, np.array([PITCH, PITCH]), 3)
    assert ce.accepted and np.ptp(ce.e_meV) <= 1e-3
    P = ce.voltages_V[[1, 3, 5]]
    assert P.sum() == pytest.approx(0.33, abs=1e-12)
    assert P[0] == pytest.approx(P[2], abs=1e-5) and P[1] < 0.13
    np.testing.assert_array_equal(ce.voltages_V[[0, 2, 4, 6]], V[[0, 2, 4, 6]])


def test_virtual_gate_matrix_predicts_the_full_pipeline():
    """J . dV against the full pipeline moved by dV along random directions (e first order,
    t and U central differences): agreement to O(dV^2)."""
    from dataclasses import replace

    from qdlib.hubbard.certificate import ManyBodySettings
    from qdlib.tuning.card import parameter_names, simulator_card, virtual_gate_matrix
    from qdlib.tuning.loss import Targets

    dots = chain_dots(2)
    dots = replace(dots, hubbard=replace(dots.hubbard, coulomb="fourier"))
    v = dots.equalised(np.array([-0.05, 0.09, 0.0, 0.12, -0.05]), PITCH, 1e-4).voltages_V
    J = virtual_gate_matrix(dots, v, PITCH)
    assert J.shape == (5, 5) and parameter_names(2) == ["e0", "e1", "t01", "U0", "U1"]

    def params(w):
        hp = dots.hubbard_at(w, PITCH)
        return np.concatenate([hp.e_meV, np.diag(hp.t_meV, 1), hp.U_meV])

    base = params(v)
    rng = np.random.default_rng(1)
    step = 2e-4  # V: t is quadratic in the detuning here, so the linear range is small
    for _ in range(3):
        d = rng.normal(size=5)
        d *= step / np.linalg.norm(d)
        moved = params(v + d) - base
        predicted = J @ d
        # e: first-order lever arms, the orbitals' rotation neglected (measured 0.2 % at zero
        # detuning, where it is largest); t and U: central differences.
        np.testing.assert_allclose(predicted[:2], moved[:2], rtol=1e-2)
        np.testing.assert_allclose(predicted[2:], moved[2:], rtol=0.05)
    # A pick on the edge of the box: one-sided differences there, the same matrix to O(step)
    # (t is quadratic in the detuning here: 9 % off at 1 mV one-sided, 2 % at 0.2 mV).
    edge = replace(dots, bounds_V=(-2.0, float(v.max())))  # the plungers on the upper bound
    np.testing.assert_allclose(virtual_gate_matrix(edge, v, PITCH, step_V=2e-4), J, rtol=0.05,
                               atol=1e-3)
    # Each plunger lowers its own dot's level most.
    assert J[0, 1] < J[0, 3] < 0 and J[1, 3] < J[1, 1] < 0
    card, ds = simulator_card(dots, v, PITCH, targets=Targets(t_meV=1.0),
                              manybody=ManyBodySettings(n_orbitals=10))
    assert card["virtual_gates"]["gates"] == list(dots.tuned)
    # The many-body certificate: two carriers, singlet ground state, the (1,1) triplet next;
    # the card's J is the device's to the correlation the card leaves out (tens of %), the
    # effective model's charge gap the device's to the fit's residual.
    mb = card["many_body"]
    assert card["many_body_note"] == "" and mb["n_electrons"] == 2 and mb["one_band_holds"]
    assert len(mb["levels_meV"]) == 8 and mb["spin"][:2] == [0, 1]
    assert mb["J_meV"] == pytest.approx(card["J_meV"][0], rel=0.3)
    assert mb["effective"]["charge_gap_meV"] == pytest.approx(
        mb["charge_gap_meV"], abs=3 * mb["effective"]["residual_meV"] + 1e-9)
    assert mb["card"]["charge_gap_meV"] > mb["charge_gap_meV"]  # correlation lowers (2,0)
    assert ds["mb_levels"].attrs["units"] == "meV" and int(ds["mb_one_band_holds"]) == 1
    assert len(card["levels_meV"]) == 6 and card["detuning_meV"] <= 1e-4
    # the grid's two lowest levels are the model's (LCHO) ones to the basis error
    np.testing.assert_allclose(card["levels_meV"][:2], sorted(
        np.linalg.eigvalsh(np.diag(card["e_meV"]) + np.array(
            [[0, card["t_meV"][0]], [card["t_meV"][0], 0]]))), rtol=0, atol=0.01)  # LCHO basis
    assert ds["pick_potential"].dims == ("y", "x") and ds["virtual_gates"].attrs["units"]


def test_virtual_gate_matrix_at_the_edge_of_the_valid_region(monkeypatch):
    """A pick whose neighbour on one side has no valid model (a weight just below the
    threshold) gets the one-sided difference on the other; with neither, NaN, not a crash."""
    from dataclasses import replace

    from qdlib.states.lcho import WellError
    from qdlib.tuning.card import virtual_gate_matrix
    from qdlib.tuning.physics import DotArray

    dots = chain_dots(2)
    dots = replace(dots, hubbard=replace(dots.hubbard, coulomb="fourier"))
    v = dots.equalised(np.array([-0.05, 0.09, 0.0, 0.12, -0.05]), PITCH, 1e-4).voltages_V
    step = 2e-4
    full = virtual_gate_matrix(dots, v, PITCH, step_V=step)
    exact = DotArray.hubbard_at

    def edged(self, w, pitch_nm, n_dots=None):
        if w[0] > v[0] or w[2] != v[2]:  # B0 raised, or B1 moved either way: no model
            raise WellError("no model here (test)")
        return exact(self, w, pitch_nm, n_dots)

    monkeypatch.setattr(DotArray, "hubbard_at", edged)
    J = virtual_gate_matrix(dots, v, PITCH, step_V=step)
    assert np.all(np.isnan(J[2:, 2])) and np.all(np.isfinite(np.delete(J, 2, axis=1)))
    np.testing.assert_allclose(J[2:, 0], full[2:, 0], rtol=0.05, atol=1e-3)  # one-sided
    np.testing.assert_array_equal(J[2:, [1, 3, 4]], full[2:, [1, 3, 4]])  # central, as before
    np.testing.assert_array_equal(J[:2], full[:2])  # lever arms need no neighbours
