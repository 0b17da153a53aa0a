"""The physics of one BO trial (qdlib.tuning.physics) on synthetic unit potentials."""

from __future__ import annotations

import numpy as np
import pytest
from test_hubbard import unit_chain

from qdlib.hubbard.model import hubbard_parameters
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tuning.physics import ChainPhysics, DotArray, TwoDotObjective

PITCH = 70.0
FAST = HubbardSettings(coulomb="fourier", margin_nm=80.0)
FOURIER_ONLY = HubbardSettings(coulomb="fourier")
CHAIN = ("B0", "P0", "B1", "P1", "B2", "P2", "B3")


class Filter:
    """Stand-in SVM with a fixed decision value, counting its calls."""

    def __init__(self, decision: float, gates=("B0", "P0", "B1", "P1", "B2")):
        self.decision, self.gates_, self.calls = decision, tuple(gates), 0

    def decision_function(self, X, gates=None):
        self.calls += 1
        return np.full(len(X), self.decision)


def chain_dots(n_dots: int) -> DotArray:
    centres = np.c_[(np.arange(n_dots) - (n_dots - 1) / 2) * PITCH, np.zeros(n_dots)]
    unit = unit_chain(PITCH, n_dots)
    gates = [str(g) for g in unit["gate"].values]
    return DotArray(unit=unit, tuned=tuple(gates), fixed_V={}, centres_nm=centres,
                    bounds_V=(-2.0, 2.0), hubbard=FAST)


def test_chain_so_far_ignores_the_dots_still_without_a_well():
    dots = chain_dots(3)
    physics = ChainPhysics(dots=dots, svm=Filter(1.0))
    # B2 = P2 = B3 = 0 V, the chain's start values: no well under P2
    V = np.array([-0.05, 0.1, 0.0, 0.1, 0.0, 0.0, 0.0])
    whole = physics.evaluate(V, np.array([PITCH, PITCH]), 3)
    assert not whole.accepted
    first_two = physics.evaluate(V, np.array([PITCH, PITCH]), 2)
    assert first_two.accepted and first_two.t_meV.shape == (1,) and first_two.U_meV.shape == (2,)
    # the same numbers as a direct two-dot solve in the potential of all seven gates
    w = potential_at_pitch(dots.unit, dict(zip(CHAIN, V, strict=True)),
                           centres_nm=dots.centres_nm[:2], material=Material(),
                           pitch_nm=[PITCH], margin_nm=FAST.margin_nm)
    ref = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=Material(),
                             settings=FOURIER_ONLY)
    np.testing.assert_allclose(first_two.t_meV, ref.t_meV[0, 1], rtol=1e-12)
    V[4:] = [0.0, 0.1, -0.05]  # a plunger on dot 2: now the whole chain holds three wells
    three = physics.evaluate(V, np.array([PITCH, PITCH]), 3)
    assert three.accepted and three.t_meV.shape == (2,)
    assert three.t_meV[0] == pytest.approx(three.t_meV[1], rel=1e-6)  # mirror symmetry


class Lopsided:
    """A fitted-looking SVM that is not mirror-symmetric: decision = w . window."""

    gates_ = ("B0", "P0", "B1", "P1", "B2")
    weights = np.array([0.5, 0.0, 0.1, 0.0, -0.5])

    def decision_function(self, X, gates=None):
        return np.asarray(X) @ self.weights


def test_chain_classifier_judges_a_window_and_its_mirror_image_alike():
    """The chain starts each step from the mirror image of an accepted bond: a window and its
    mirror image must get one verdict, the mean of the SVM's on both."""
    physics = ChainPhysics(dots=chain_dots(3), svm=Lopsided())
    w = np.array([0.9, 1.5, 1.3, 1.4, 1.3])
    expected = 0.5 * (w @ Lopsided.weights + w[::-1] @ Lopsided.weights)
    assert physics.classify(w, PITCH) == pytest.approx(expected, rel=1e-14)
    assert physics.classify(w[::-1], PITCH) == pytest.approx(expected, rel=1e-14)
    np.testing.assert_allclose(physics.decisions(np.stack([w, w[::-1], 2 * w])),
                               [expected, expected, 2 * expected], rtol=1e-14)
    assert np.sign(w @ Lopsided.weights) != np.sign(w[::-1] @ Lopsided.weights)


def test_two_dot_objective_checks_before_it_computes():
    dots = chain_dots(2)
    with pytest.raises(ValueError, match="trained on gates"):
        TwoDotObjective(dots=dots, svm=Filter(1.0, gates=("P0", "B0", "B1", "P1", "B2")))
    rejecting = Filter(-0.5)
    objective = TwoDotObjective(dots=dots, svm=rejecting)
    with pytest.raises(ValueError, match="outside the box"):
        objective(np.array([-0.05, 2.5, 0.0, 0.1, -0.05]), PITCH)
    assert rejecting.calls == 0  # the bounds come first
    ev = objective(np.array([-0.05, 0.1, 0.0, 0.1, -0.05]), PITCH)
    assert not ev.accepted and ev.decision == -0.5 and ev.t_meV.size == 0
    accepted = TwoDotObjective(dots=dots, svm=Filter(0.5))(
        np.array([-0.05, 0.1, 0.0, 0.1, -0.05]), PITCH
    )
    assert accepted.accepted and accepted.t_meV.shape == (1,) and accepted.t_meV[0] < 0
    # an SVM false positive without two wells scores as rejected, not as a meaningless t
    flat = TwoDotObjective(dots=dots, svm=Filter(0.5))(np.zeros(5), PITCH)
    assert not flat.accepted and flat.decision == 0.5


def test_dot_array_names_bad_gates():
    unit = unit_chain(PITCH, 2)
    with pytest.raises(KeyError, match="no gate named"):
        DotArray(unit=unit, tuned=("B0", "P0", "B1", "P1", "B9"), fixed_V={},
                 centres_nm=np.zeros((2, 2)), bounds_V=(-2.0, 2.0))
    with pytest.raises(ValueError, match="neither tuned nor fixed"):
        DotArray(unit=unit, tuned=("B0", "P0", "B1", "P1"), fixed_V={},
                 centres_nm=np.zeros((2, 2)), bounds_V=(-2.0, 2.0))
