"""Two-site Hubbard exchange against closed forms and an independent Fock-space solve."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from qdlib.hubbard.exchange import exchange_meV, pair_exchange_meV


def fock_exchange(e0: float, e1: float, t: float, U0: float, U1: float) -> float:
    """Lowest triplet minus lowest singlet of the two-electron sector of the full 16-state
    Fock space (Jordan-Wigner fermions, modes 0up 0dn 1up 1dn): no singlet basis assumed."""
    n_modes = 4
    ident, z = np.eye(2), np.diag([1.0, -1.0])
    lower = np.array([[0.0, 1.0], [0.0, 0.0]])  # |1> -> |0>

    def c(k: int) -> np.ndarray:
        ops = [z] * k + [lower] + [ident] * (n_modes - k - 1)
        out = ops[0]
        for op in ops[1:]:
            out = np.kron(out, op)
        return out

    cs = [c(k) for k in range(n_modes)]
    n = [a.T @ a for a in cs]
    H = e0 * (n[0] + n[1]) + e1 * (n[2] + n[3]) + U0 * n[0] @ n[1] + U1 * n[2] @ n[3]
    for s in (0, 1):
        hop = cs[s].T @ cs[2 + s]
        H += t * (hop + hop.T)
    number = sum(n)
    Sz = 0.5 * (n[0] - n[1] + n[2] - n[3])
    sp = cs[0].T @ cs[1] + cs[2].T @ cs[3]
    S2 = sp @ sp.T + Sz @ Sz - Sz
    two = np.flatnonzero(np.isclose(np.diag(number), 2))
    s2, W = np.linalg.eigh(S2[np.ix_(two, two)])  # H commutes with S^2: solve each S apart

    def lowest(s_s1: float) -> float:
        P = W[:, np.isclose(s2, s_s1)]
        return float(np.linalg.eigvalsh(P.T @ H[np.ix_(two, two)] @ P)[0])

    return lowest(2.0) - lowest(0.0)


def test_zero_detuning_closed_form():
    t, U = np.array([0.01, 0.1, 0.8, 3.0]), 8.0
    # (sqrt(U^2 + 16 t^2) - U) / 2, written without the cancellation at small t
    closed = 8 * t**2 / (np.sqrt(U**2 + 16 * t**2) + U)
    assert_allclose(exchange_meV(0.0, 0.0, t, U, U), closed, rtol=1e-11)
    # |t| << U: the superexchange 4 t^2 / U
    assert_allclose(exchange_meV(0.0, 0.0, 1e-3, U, U), 4e-6 / U, rtol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    eps=st.floats(-6.0, 6.0),
    t=st.floats(-1.5, 1.5),
    U0=st.floats(7.0, 14.0),
    U1=st.floats(7.0, 14.0),
)
def test_detuned_gap_matches_the_fock_space(eps, t, U0, U1):
    assert exchange_meV(eps, 0.0, t, U0, U1) == pytest.approx(
        fock_exchange(eps, 0.0, t, U0, U1), abs=1e-10
    )


def test_detuning_raises_exchange_towards_the_charge_transition():
    # (2,0) at U0 + eps above (1,1): J grows as eps -> -U0, by second order 2t^2/(U0+eps) + ...
    t, U = 0.1, 10.0
    eps = np.array([0.0, -4.0, -7.9])
    J = exchange_meV(eps, 0.0, t, U, U)
    assert np.all(np.diff(J) > 0)
    assert_allclose(J, 2 * t**2 / (U + eps) + 2 * t**2 / (U - eps), rtol=5e-3)
    assert J[2] / J[0] > 2.0  # the 2.2x at eps = -7.9 meV with U ~ 10 and 7.8


def test_sign_of_t_and_site_swap_do_not_matter():
    args = (0.3, -0.2, 0.4, 9.0, 11.0)
    J = exchange_meV(*args)
    assert exchange_meV(0.3, -0.2, -0.4, 9.0, 11.0) == pytest.approx(J, abs=1e-14)
    assert exchange_meV(-0.2, 0.3, 0.4, 11.0, 9.0) == pytest.approx(J, abs=1e-14)
    assert exchange_meV(0.0, 0.0, 0.0, 9.0, 11.0) == 0.0


def test_pair_exchange_of_a_chain():
    e = np.array([0.0, 0.5, -0.3])
    U = np.array([9.0, 10.0, 11.0])
    t = np.zeros((3, 3))
    t[0, 1] = t[1, 0] = -0.2
    t[1, 2] = t[2, 1] = -0.4
    J = pair_exchange_meV(e, t, U)
    for i, j in itertools.combinations(range(3), 2):
        assert J[i, j] == J[j, i] == pytest.approx(exchange_meV(e[i], e[j], t[i, j], U[i], U[j]))
    assert J[0, 2] == 0.0 and np.all(np.diag(J) == 0)


def test_non_finite_input_is_an_error():
    with pytest.raises(ValueError, match="finite"):
        exchange_meV(0.0, 0.0, np.nan, 10.0, 10.0)
