"""The many-body solver against exact references (qdlib.hubbard.interaction, .manybody,
.lattice_model, .effective)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from pyscf.fci import cistring
from scipy import integrate, linalg

from qdlib.hubbard.coulomb import coulomb_fourier, coulomb_gaussian_meV
from qdlib.hubbard.effective import fit_effective, one_band_verdict
from qdlib.hubbard.interaction import coulomb_tensor, well_autocorrelation, z_averaged_kernel
from qdlib.hubbard.lattice_model import extended_hubbard, hubbard_model
from qdlib.hubbard.manybody import Levels, ci_levels, orbital_basis
from qdlib.material import Material

MAT = Material()
W_NM = 10.0
H2M = 2 * MAT.rydberg_meV * MAT.bohr_radius_nm**2  # hbar^2 / m* (meV nm^2)
K_C = 2 * MAT.rydberg_meV * MAT.bohr_radius_nm  # e^2 / (4 pi eps eps0) (meV nm)


def _window(x: np.ndarray, y: np.ndarray, V: np.ndarray) -> xr.DataArray:
    return xr.DataArray(V, coords={"y": y, "x": x}, dims=("y", "x"))


def _harmonic(hw_meV: float, x: np.ndarray, y: np.ndarray, x0: float = 0.0) -> np.ndarray:
    return 0.5 * hw_meV**2 / H2M * ((x[None, :] - x0) ** 2 + y[:, None] ** 2)


# -- the interaction ---------------------------------------------------------------------------


def test_well_autocorrelation_is_normalised_and_transforms_to_the_form_factor() -> None:
    from qdlib.hubbard.coulomb import z_form_factor

    norm, _ = integrate.quad(lambda d: 2 * well_autocorrelation(d, W_NM), 0, W_NM)
    assert norm == pytest.approx(1, abs=1e-12)
    for b in (0.1, 2.0, 30.0):
        laplace, _ = integrate.quad(
            lambda d, b=b: 2 * well_autocorrelation(d, W_NM) * np.exp(-b * d / W_NM), 0, W_NM,
            epsabs=1e-14,
        )
        assert laplace == pytest.approx(float(z_form_factor(b)), rel=1e-10)


@pytest.mark.parametrize("s_nm", [0.01, 0.7, 4.0, 25.0, 300.0])
def test_z_averaged_kernel_against_adaptive_quadrature(s_nm: float) -> None:
    ref, _ = integrate.quad(
        lambda d: 2 * K_C * well_autocorrelation(d, W_NM) / np.hypot(s_nm, d), 0, W_NM,
        points=[min(s_nm, W_NM)], epsabs=0, epsrel=1e-13, limit=500,
    )
    assert z_averaged_kernel(np.array([s_nm]), W_NM, MAT)[0] / s_nm == pytest.approx(
        ref, rel=1e-11)


@pytest.mark.parametrize("well_nm", [0.0, W_NM])
def test_onsite_integral_of_a_gaussian_is_the_closed_form(well_nm: float) -> None:
    l, h = 15.0, 2.5
    x = np.arange(-60, 61) * h
    w = np.exp(-(x[None, :] ** 2 + x[:, None] ** 2) / (2 * l * l))
    w /= np.sqrt((w**2).sum() * h * h)
    U = coulomb_tensor(w[None], h, well_nm, MAT)[0, 0]
    assert U == pytest.approx(coulomb_gaussian_meV(l, well_nm, MAT), rel=2e-5)


def test_onsite_integral_matches_the_fourier_quadrature_of_an_anisotropic_orbital() -> None:
    h = 4.0
    x = np.arange(-30, 31) * h
    X, Y = np.meshgrid(x, x[:45] - 20)
    w = (1 + 0.02 * X) * np.exp(-(X / 25) ** 2 - (Y / 14) ** 2 + 0.3 * np.sin(Y / 9))
    w /= np.sqrt((w**2).sum() * h * h)
    assert coulomb_tensor(w[None], h, W_NM, MAT)[0, 0] == pytest.approx(
        coulomb_fourier(w, h, W_NM, MAT), rel=1e-8)


# -- two carriers in one harmonic dot: centre of mass and relative motion ------------------------


def _relative_energy(hw: float, ell: int, delta: float, r_max: float) -> float:
    """Lowest level of ``-(hbar^2/m) (R'' + R'/r - ell^2 R/r^2) + (m w^2 r^2/4 + K(r)) R``
    (the relative motion, reduced mass m/2), by a flux-form second-order FD on the half
    nodes ``r_i = (i + 1/2) delta``."""
    r = (np.arange(int(r_max / delta)) + 0.5) * delta
    edges = np.arange(len(r) + 1) * delta
    V = 0.25 * hw**2 / H2M * r**2 + z_averaged_kernel(r, W_NM, MAT) / r + H2M * ell**2 / r**2
    diag = H2M * (edges[1:] + edges[:-1]) / delta + r * delta * V
    off = -H2M * edges[1:-1] / delta
    b = r * delta
    return float(linalg.eigh_tridiagonal(diag / b, off / np.sqrt(b[1:] * b[:-1]),
                                         select="i", select_range=(0, 0))[0][0])


def _exact_pair(hw: float) -> tuple[float, float]:
    """Singlet (``ell = 0``) and triplet (``ell = 1``) energies: ``hbar w`` (centre of mass)
    plus the relative level, Richardson-extrapolated over four grids to better than 1e-6."""
    r_max = 12 * np.sqrt(H2M / hw)
    out = []
    for ell in (0, 1):
        e = [_relative_energy(hw, ell, d, r_max) for d in (0.2, 0.1, 0.05, 0.025)]
        r1 = [(4 * e[i + 1] - e[i]) / 3 for i in range(3)]
        r2 = [(16 * r1[i + 1] - r1[i]) / 15 for i in range(2)]
        assert abs(r2[1] - r2[0]) < 1e-6 * abs(r2[1])  # the reference is converged
        out.append(hw + r2[1])
    return out[0], out[1]


@pytest.mark.parametrize("hw", [3.0, 6.0])
def test_two_carriers_in_a_harmonic_dot_against_the_exact_solution(hw: float) -> None:
    singlet, triplet = _exact_pair(hw)
    h = 3.0
    l = np.sqrt(H2M / hw)
    x = np.arange(-int(5 * l / h), int(5 * l / h) + 1) * h
    basis = orbital_basis(_window(x, x, _harmonic(hw, x, x)), 21, material=MAT,
                          well_width_nm=W_NM, fd_order=4)
    levels = ci_levels(np.diag(basis.energies_meV), basis.eri_meV, 2, 4)
    S = levels.energies_meV[levels.spin == 0][0]
    T = levels.energies_meV[levels.spin == 1][0]
    assert S == pytest.approx(singlet, rel=5e-3)
    assert T == pytest.approx(triplet, rel=5e-3)
    assert T - S == pytest.approx(triplet - singlet, rel=2e-2)
    assert levels.spin[0] == 0  # the ground state of two carriers is a singlet


def test_without_interaction_the_levels_are_sums_of_orbital_energies() -> None:
    x = np.arange(-25, 26) * 3.0
    basis = orbital_basis(_window(x, x, _harmonic(4.0, x, x)), 10, material=MAT,
                          well_width_nm=W_NM, fd_order=4)
    eps = basis.energies_meV
    levels = ci_levels(np.diag(eps), np.zeros_like(basis.eri_meV), 2, 3)
    assert levels.energies_meV[0] == pytest.approx(2 * eps[0], abs=1e-10)
    assert levels.spin[0] == 0
    # The first excitations: one carrier in a p orbital, singlet and triplet degenerate.
    assert levels.energies_meV[1:3] == pytest.approx([eps[0] + eps[1]] * 2, abs=1e-9)
    assert 2 * eps[0] == pytest.approx(2 * 4.0, rel=1e-4)  # the oscillator's hbar w


# -- two far-apart dots ---------------------------------------------------------------------------


def test_far_apart_dots_have_no_exchange_and_their_20_level_is_the_isolated_dots() -> None:
    hw, d, h = 6.0, 250.0, 3.0
    l = np.sqrt(H2M / hw)
    y = np.arange(-int(5 * l / h), int(5 * l / h) + 1) * h
    x = np.arange(-int((d / 2 + 5 * l) / h), int((d / 2 + 5 * l) / h) + 1) * h
    double = np.minimum(_harmonic(hw, x, y, -d / 2), _harmonic(hw, x, y, d / 2))
    basis = orbital_basis(_window(x, y, double), 20, material=MAT, well_width_nm=W_NM,
                          fd_order=4)
    levels = ci_levels(np.diag(basis.energies_meV), basis.eri_meV, 2, 4, n_band=2)
    single = orbital_basis(_window(y, y, _harmonic(hw, y, y)), 10, material=MAT,
                           well_width_nm=W_NM, fd_order=4)
    e1 = single.energies_meV[0]
    e2 = ci_levels(np.diag(single.energies_meV), single.eri_meV, 2, 1).energies_meV[0]
    E = levels.energies_meV
    assert sorted(levels.spin[:2]) == [0, 1]
    assert abs(E[1] - E[0]) < 1e-6  # J -> 0
    # The (1,1) level: two isolated carriers and their interaction V, a multipole series in
    # l/d (in-plane variance l^2/2 a carrier, z variance W^2 (1/12 - 1/(2 pi^2))).
    dz2 = 2 * W_NM**2 * (1 / 12 - 1 / (2 * np.pi**2))
    V = K_C / d * (1 + (l**2 - dz2) / (2 * d**2))
    assert E[0] - 2 * e1 == pytest.approx(V, rel=5e-4)
    assert abs(E[0] - 2 * e1 - K_C / d) > 1e-3 * V  # the multipole term is resolved
    # (2,0) and (0,2): degenerate singlets at the isolated dot's two-carrier energy.
    assert levels.spin[2] == levels.spin[3] == 0
    assert E[2:4] - E[0] == pytest.approx([e2 - 2 * e1 - V] * 2, rel=5e-4)
    assert E[2:4] == pytest.approx([e2, e2], abs=1e-5)


def test_a_symmetric_double_dot_has_levels_of_definite_parity() -> None:
    hw, d, h = 6.0, 70.0, 3.5
    x = np.arange(-30, 31) * h
    y = np.arange(-12, 13) * h
    double = np.minimum(_harmonic(hw, x, y, -d / 2), _harmonic(hw, x, y, d / 2))
    basis = orbital_basis(_window(x, y, double), 12, material=MAT, well_width_nm=W_NM,
                          fd_order=4)
    mirror = np.einsum("pyx,pyx->p", basis.orbitals, basis.orbitals[:, :, ::-1]) * h * h
    assert np.allclose(np.abs(mirror), 1, atol=1e-8)
    levels = ci_levels(np.diag(basis.energies_meV), basis.eri_meV, 2, 6, n_band=2)
    strings = cistring.make_strings(range(12), 1)
    parity_of = np.array([np.prod(np.sign(mirror)[[int(np.log2(s))]]) for s in strings])
    parity = np.einsum("kab,a,b->k", levels.vectors**2, parity_of, parity_of)
    assert np.allclose(np.abs(parity), 1, atol=1e-8)
    # Ground singlet: bonding squared, even; (1,1) triplet: bonding x antibonding, odd.
    assert levels.spin[0] == 0 and parity[0] == pytest.approx(1)
    assert levels.spin[1] == 1 and parity[1] == pytest.approx(-1)
    # (2,0) +- (0,2): one even and one odd singlet.
    assert sorted(np.round(parity[2:4])) == [-1, 1]


# -- lattice models, the fit and the verdict ------------------------------------------------------


@pytest.mark.parametrize(("t", "U"), [(-0.8, 9.0), (0.05, 9.4), (-2.0, 3.0)])
def test_two_site_hubbard_model_gives_the_closed_form_exchange(t: float, U: float) -> None:
    levels = hubbard_model([0.0, 0.0], [[0, t], [t, 0]], [U, U]).levels(2)
    J = levels.energies_meV[levels.spin == 1][0] - levels.energies_meV[0]
    assert J == pytest.approx((np.sqrt(U * U + 16 * t * t) - U) / 2, rel=1e-10)
    assert levels.spin[0] == 0


def test_the_fit_recovers_t_U_V_X_from_a_symmetric_models_own_levels() -> None:
    t = np.array([[0, -0.8], [-0.8, 0]])
    V = np.array([[0, 2.5], [2.5, 0]])
    X = np.array([[0, 0.05], [0.05, 0]])
    truth = extended_hubbard(t, [8.0, 8.0], V, X)
    start = extended_hubbard(0.9 * t, [8.8, 8.8], 0.8 * V, 0.7 * X)
    fit = fit_effective(truth.levels(2), start)
    assert fit.residual_meV < 1e-9
    assert fit.model.t_meV[0, 1] == pytest.approx(-0.8, rel=1e-8)
    assert fit.model.U_meV == pytest.approx([8.0, 8.0], rel=1e-8)
    assert fit.model.V_meV[0, 1] == pytest.approx(2.5, rel=1e-8)
    assert fit.model.X_meV[0, 1] == pytest.approx(0.05, rel=1e-6)


def test_the_fit_recovers_a_detuned_pairs_parameters() -> None:
    e = np.array([0.3, -0.1])
    t = np.array([[0, -0.8], [-0.8, 0]])
    U = np.array([8.0, 8.5])
    truth = extended_hubbard(np.diag(e) + t, U, [[0, 2.5], [2.5, 0]], [[0, 0.05], [0.05, 0]])
    start = extended_hubbard(np.diag(e) + 0.9 * t, 1.1 * U, [[0, 2.0], [2.0, 0]],
                             [[0, 0.04], [0.04, 0]])
    fit = fit_effective(truth.levels(2), start)
    assert fit.residual_meV < 1e-9
    assert fit.model.t_meV[0, 1] == pytest.approx(-0.8, rel=1e-8)
    assert fit.model.U_meV == pytest.approx(U, rel=1e-8)
    assert fit.model.V_meV[0, 1] == pytest.approx(2.5, rel=1e-8)


def test_a_hubbard_model_fed_to_the_fit_keeps_its_t_and_U() -> None:
    model = hubbard_model([0.0, 0.0], [[0, -0.3], [-0.3, 0]], [6.0, 6.0])
    start = hubbard_model([0.0, 0.0], [[0, -0.25], [-0.25, 0]], [7.0, 7.0])
    fit = fit_effective(model.levels(2), start)
    assert fit.model.t_meV[0, 1] == pytest.approx(-0.3, rel=1e-8)
    assert fit.model.U_meV == pytest.approx([6.0, 6.0], rel=1e-8)


def _levels(energies: list[float], spin: list[float], weight: list[float]) -> Levels:
    k = len(energies)
    return Levels(np.array(energies), np.array(spin, dtype=float), np.array(weight), 2,
                  np.zeros((k, 1, 1)))


def test_an_orbital_excitation_below_the_charge_gap_breaks_the_one_band_model() -> None:
    good = _levels([0, 0.2, 5.0, 5.3, 6.0], [0, 1, 0, 0, 1], [1, 1, 0.9, 0.9, 0.0])
    assert one_band_verdict(good, 2).holds
    bad = _levels([0, 0.2, 3.1, 5.0, 5.3], [0, 1, 1, 0, 0], [1, 1, 0.02, 0.9, 0.9])
    verdict = one_band_verdict(bad, 2)
    assert not verdict.holds
    assert verdict.breaking_level == 2
    assert "3.100 meV" in verdict.reason and "charge excitation" in verdict.reason


def test_the_spin_gap_of_two_carriers_is_signed() -> None:
    from qdlib.hubbard.manybody import charge_gap_meV, spin_gap_meV

    antiferro = _levels([0, 0.2, 5.0, 5.3], [0, 1, 0, 0], [1, 1, 1, 1])
    ferro = _levels([0, 0.2, 5.0, 5.3], [1, 0, 0, 0], [1, 1, 1, 1])
    assert spin_gap_meV(antiferro) == pytest.approx(0.2)
    assert spin_gap_meV(ferro) == pytest.approx(-0.2)
    assert charge_gap_meV(antiferro, 2) == pytest.approx(5.0)
    assert np.isnan(charge_gap_meV(antiferro, 4))


def test_the_fit_recovers_a_plaquettes_t_U_V_from_its_lowest_levels() -> None:
    ring = [(0, 1), (1, 3), (3, 2), (2, 0)]
    t, V = np.zeros((4, 4)), np.zeros((4, 4))
    for i, j in ring:
        t[i, j] = t[j, i] = -0.3
        V[i, j] = V[j, i] = 1.6
    truth = extended_hubbard(t, [7.0] * 4, V)
    device = truth.levels(4, 10)  # the six spin multiplets and the first charge levels
    fit = fit_effective(device, extended_hubbard(1.2 * t, [8.0] * 4, 0.9 * V))
    assert one_band_verdict(device, 4).holds
    assert fit.residual_meV < 1e-7
    # One t correction a bond: the C4-symmetric levels fix their mean to first order, their
    # differences only to second (an alternating change of the bonds moves no level to first
    # order), so those are recovered to the square root of the fit's precision.
    bonds = np.array([fit.model.t_meV[i, j] for i, j in ring])
    assert bonds.mean() == pytest.approx(-0.3, rel=1e-6)
    np.testing.assert_allclose(bonds, -0.3, rtol=1e-3)
    np.testing.assert_allclose(fit.model.U_meV, 7.0, rtol=1e-6)
    np.testing.assert_allclose(fit.model.V_meV, V, atol=1e-6)


def test_one_U_correction_cannot_follow_dots_that_lose_different_fractions_of_U() -> None:
    """The documented limit: a detuned pair whose U_0 and U_1 move by different factors
    leaves a residual (and the certificate's limit on it flags the pick)."""
    e = np.array([0.3, -0.1])
    t = np.array([[0, -0.8], [-0.8, 0]])
    V, X = [[0, 2.5], [2.5, 0]], [[0, 0.05], [0.05, 0]]
    truth = extended_hubbard(np.diag(e) + t, [8.0, 8.5], V, X)
    start = extended_hubbard(np.diag(e) + t, [9.0, 9.0], V, X)  # 12.5 % and 5.9 % above
    fit = fit_effective(truth.levels(2), start)
    assert fit.residual_meV > 0.01


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_spin_multiplets_fill_the_spin_space_of_n_spins(n: int) -> None:
    from qdlib.hubbard.manybody import spin_multiplets

    multiplets = spin_multiplets(n)
    # Every multiplet has 2S + 1 states: together the 2^N states of N spins 1/2.
    assert sum((2 * s + 1) * k for s, k in multiplets.items()) == 2**n
    assert all(k > 0 for k in multiplets.values())
