"""Virtual gates: the plunger correction to equal on-site energies, and what a trial does
with it (synthetic unit potentials of tests/test_hubbard.py)."""

from __future__ import annotations

import numpy as np
import pytest
from test_tuning_physics import PITCH, Filter, chain_dots

from qdlib.hubbard import OnSite
from qdlib.tuning.physics import TwoDotObjective
from qdlib.virtual_gates import EqualiseError, equalise_plungers, newton_step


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
