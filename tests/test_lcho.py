"""LCHO basis, oscillator fit and Wannier-like e, t against the quartic double well.

Reference: Burkard, Loss & DiVincenzo, PRB 59, 2070 (1999),
``V = (m w0^2 / 2) [(x^2 - a^2)^2 / (4 a^2) + y^2]``, ``d = a / l0``. The oscillator length
is l0 = 20 nm (hbar w0 = 3.17 meV for the default material) and the grid h = l0/10 unless
stated: the 5-point error of t is then ~0.15 %.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose
from scipy import special

from qdlib.hubbard.model import hubbard_parameters
from qdlib.material import Material
from qdlib.states.lcho import (
    Oscillator,
    WellError,
    dot_hamiltonian,
    fit_oscillators,
    hermite_functions,
    lcho_basis,
    paper_loewdin_elements,
    solve_lcho,
)
from qdlib.states.schrodinger import solve_states
from qdlib.states.sites import HubbardSettings

MAT = Material()
L0 = 20.0  # nm
HW0 = 2 * MAT.rydberg_meV * (MAT.bohr_radius_nm / L0) ** 2  # hbar w0 (meV) with l0 = L0
T_EXACT = {1.0: -0.3186939, 1.5: -0.1772752, 2.0: -0.08647311, 2.5: -0.03047095, 3.0: -0.00677299}


def quartic_double_well(
    d: float, h: float = L0 / 10, *, tilt_meV: float = 0.0, margin: float = 5.0
) -> tuple[xr.DataArray, float]:
    """The BLD potential (meV) on a window ``margin`` l0 beyond the dots, and ``a`` (nm).

    ``tilt_meV`` adds ``tilt * x / a``: the right dot is raised by ~tilt, the left lowered.
    """
    a = d * L0
    nx = round(2 * (a + margin * L0) / h) + 1
    ny = round(2 * margin * L0 / h) + 1
    x = (np.arange(nx) - (nx - 1) / 2) * h
    y = (np.arange(ny) - (ny - 1) / 2) * h
    X, Y = np.meshgrid(x, y)
    V = 0.5 * HW0 * ((X**2 - a**2) ** 2 / (4 * a**2 * L0**2) + (Y / L0) ** 2) + tilt_meV * X / a
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV"}), a


def w0_oscillators(a: float) -> list[Oscillator]:
    """The Hund-Mulliken orbitals: the w0 oscillator centred at (+-a, 0)."""
    return [Oscillator(-a, 0.0, HW0, HW0), Oscillator(a, 0.0, HW0, HW0)]


def hund_mulliken_t(d: float) -> float:
    return -(3 / 16) * (1 + d * d) / np.sinh(d * d)


# ------------------------------------------------------------------------------ basis / fit


def test_hermite_functions_are_the_normalised_oscillator_states() -> None:
    xi = np.linspace(-12, 12, 4001)
    psi = hermite_functions(8, xi)
    gram = psi @ psi.T * (xi[1] - xi[0])
    assert_allclose(gram, np.eye(9), atol=1e-12)
    for n in (0, 3, 8):
        norm = 1 / np.sqrt(2.0**n * special.factorial(n) * np.sqrt(np.pi))
        expected = norm * special.eval_hermite(n, xi) * np.exp(-0.5 * xi**2)
        assert_allclose(psi[n], expected, rtol=1e-10, atol=1e-14)


def test_basis_is_orthonormal_per_dot_and_shell_counted() -> None:
    h = 1.0
    x = np.arange(-150, 150.5, h)
    osc = Oscillator(5.0, -3.0, 2.0, 4.5, angle_rad=0.4)
    basis, labels = lcho_basis([osc], x, x, n_shell=4, material=MAT)
    assert basis.shape == (15, x.size, x.size)
    assert sorted(map(tuple, labels[:, 1:])) == sorted(
        (n, k - n) for k in range(5) for n in range(k + 1)
    )
    flat = basis.reshape(15, -1)
    assert_allclose(flat @ flat.T * h * h, np.eye(15), atol=1e-10)


def test_fit_recovers_a_rotated_anisotropic_oscillator() -> None:
    """Exact for a quadratic (and a cubic) well, off-grid centre, tilted axes."""
    h = 2.5
    x = np.arange(-100, 100.1, h)
    y = np.arange(-80, 80.1, h)
    X, Y = np.meshgrid(x, y)
    x0, y0, angle, wu, wv = 3.3, -1.7, 0.3, 4.0, 2.5
    u = np.cos(angle) * (X - x0) + np.sin(angle) * (Y - y0)
    v = -np.sin(angle) * (X - x0) + np.cos(angle) * (Y - y0)
    lu = np.sqrt(2 * MAT.rydberg_meV / wu) * MAT.bohr_radius_nm
    lv = np.sqrt(2 * MAT.rydberg_meV / wv) * MAT.bohr_radius_nm
    quadratic = -7.0 + 0.5 * wu * (u / lu) ** 2 + 0.5 * wv * (v / lv) ** 2
    # A cubic term with zero gradient and zero Hessian at the minimum, only in u.
    for V in (quadratic, quadratic + 0.5 * wu * u**3 / (lu**2 * 60.0)):
        pot = xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x})
        (osc,) = fit_oscillators(pot, [(0.0, 0.0)], material=MAT)
        assert_allclose([osc.x_nm, osc.y_nm], [x0, y0], atol=1e-9)
        assert_allclose([osc.hbar_wu_meV, osc.hbar_wv_meV], [wu, wv], rtol=1e-9)
        assert_allclose(osc.angle_rad, angle, atol=1e-9)
        assert_allclose(osc.V0_meV, -7.0, atol=1e-9)
        assert_allclose(osc.lengths_nm(MAT), (lu, lv), rtol=1e-12)


def test_fit_of_the_quartic_double_well() -> None:
    V, a = quartic_double_well(2.0)
    fit = fit_oscillators(V, [(-a - 9, 4.0), (a + 7, -3.0)], material=MAT)
    assert_allclose([o.x_nm for o in fit], [-a, a], atol=1e-6)
    assert_allclose([o.y_nm for o in fit], [0, 0], atol=1e-9)
    # Curvature at the bottom is that of w0; the quartic term biases the fit by ~0.1 %.
    assert_allclose([o.hbar_wu_meV for o in fit], [HW0, HW0], rtol=2e-3)
    assert_allclose([o.hbar_wv_meV for o in fit], [HW0, HW0], rtol=1e-9)


def test_fit_rejects_bad_potentials() -> None:
    V, a = quartic_double_well(1.5)
    X, Y = np.meshgrid(V.x.values, V.y.values)
    with pytest.raises(ValueError, match="NaN"):
        fit_oscillators(V.where(V.x < 0), [(-a, 0), (a, 0)], material=MAT)
    with pytest.raises(WellError, match="no local minimum"):
        fit_oscillators(V, [(-a, 0), (a + 90, 0)], material=MAT)
    single = V.copy(data=0.5 * HW0 * (X**2 + Y**2) / L0**2)
    with pytest.raises(WellError, match="wells merged"):
        fit_oscillators(single, [(-10, 0), (10, 0)], material=MAT)
    x1 = float(V.x[1])
    with pytest.raises(WellError, match="window edge"):
        fit_oscillators(V.copy(data=(X - x1) ** 2 + Y**2), [(x1, 0)], material=MAT)
    with pytest.raises(ValueError, match="no local minimum"):
        fit_oscillators(V.copy(data=X**2 - Y**2), [(0, 0)], material=MAT)


# ------------------------------------------------------------------------ BLD reference t


@pytest.mark.parametrize("d", sorted(T_EXACT))
def test_grid_t_matches_bld(d: float) -> None:
    V, a = quartic_double_well(d)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    hub = dot_hamiltonian(V, fit, material=MAT, source="grid")
    # 5-point error at h = l0/10 is -0.15 %; 0.5 % still fails on any real bug.
    assert_allclose(hub.h_meV[0, 1] / HW0, T_EXACT[d], rtol=5e-3)
    assert_allclose(hub.h_meV[0, 0], hub.h_meV[1, 1], rtol=1e-10)


@pytest.mark.parametrize(
    ("d", "shells"), [(1.0, (4, 5, 6)), (1.5, (4, 5, 6)), (2.0, (4, 5, 6)), (2.5, (5, 6))]
)
def test_lcho_t_matches_bld(d: float, shells: tuple[int, ...]) -> None:
    """1 % from n_shell 4 on; at d = 2.5 shell 4 is still 2 % off (heavier barrier tails)."""
    V, a = quartic_double_well(d)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    for k in shells:
        hub = dot_hamiltonian(V, fit, material=MAT, source="lcho", n_shell=k)
        assert_allclose(hub.h_meV[0, 1] / HW0, T_EXACT[d], rtol=1e-2, err_msg=f"n_shell={k}")


@pytest.mark.parametrize("d", [1.0, 1.5, 2.0, 2.5, 3.0])
def test_single_orbital_is_hund_mulliken(d: float) -> None:
    """n_shell = 0 with the w0 orbitals at +-a is HM; the 5-point error is O(h^2).

    Richardson extrapolation of h = l0/5 and l0/10 removes the O(h^2) term and leaves the
    closed form to 1e-4 (the raw values are off by up to 2.4 %).
    """
    t = []
    for h in (L0 / 5, L0 / 10):
        V, a = quartic_double_well(d, h)
        hub = dot_hamiltonian(V, w0_oscillators(a), material=MAT, source="lcho", n_shell=0)
        t.append(hub.h_meV[0, 1] / HW0)
        # One orbital per dot: the span is the basis, so the paper's S^-1/2 H S^-1/2 agrees.
        sol = solve_lcho(V, w0_oscillators(a), material=MAT, n_shell=0)
        assert_allclose(paper_loewdin_elements(sol), hub.h_meV, rtol=1e-10)
    assert_allclose((4 * t[1] - t[0]) / 3, hund_mulliken_t(d), rtol=1e-4)


def test_paper_element_does_not_converge() -> None:
    """The diagnostic (0,0)-(0,0) element of S^-1/2 H S^-1/2 runs away with the basis."""
    V, a = quartic_double_well(2.0)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    t_paper = [
        paper_loewdin_elements(solve_lcho(V, fit, material=MAT, n_shell=k))[0, 1] / HW0
        for k in (4, 5, 6)
    ]
    assert all(abs(t / T_EXACT[2.0] - 1) > 0.5 for t in t_paper), t_paper


# ------------------------------------------------------------------ convergence, detuning


def test_levels_and_e_converge_variationally_to_the_grid() -> None:
    """LCHO is Rayleigh-Ritz on the grid operator: upper bounds, monotone in n_shell."""
    V, a = quartic_double_well(1.5)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    ref = dot_hamiltonian(V, fit, material=MAT, source="grid")
    grid_levels = solve_states(V, material=MAT, n_states=2).energies_meV
    levels, e = [], []
    for k in range(7):
        sol = solve_lcho(V, fit, material=MAT, n_shell=k, n_states=2)
        levels.append(sol.energies_meV)
        e.append(dot_hamiltonian(V, fit, material=MAT, n_shell=k).e_meV)
    levels, e = np.array(levels), np.array(e)
    assert np.all(levels >= grid_levels - 1e-9)
    assert np.all(np.diff(levels, axis=0) <= 1e-9)
    assert np.all(np.diff(e[:, 0]) <= 1e-9)  # symmetric well: e = (E0 + E1)/2
    err = np.abs(e[:, 0] - ref.e_meV[0])
    assert err[0] > 0.05 * HW0 and err[-1] < 2e-4 * HW0
    assert_allclose(levels[-1], grid_levels, atol=2e-4 * HW0)


@pytest.mark.parametrize("source", ["grid", "lcho"])
def test_detuned_double_well(source: str) -> None:
    V, a = quartic_double_well(1.5, tilt_meV=0.1 * HW0)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    hub = dot_hamiltonian(V, fit, material=MAT, source=source, n_shell=6)
    e_left, e_right = hub.e_meV
    assert e_right - e_left > 0.1 * HW0  # the tilt lowers the left dot
    assert_allclose(hub.h_meV, hub.h_meV.T, atol=0)
    assert_allclose(np.linalg.eigvalsh(hub.h_meV), hub.energies_meV, rtol=0, atol=1e-12)
    if source == "grid":
        levels = solve_states(V, material=MAT, n_states=2).energies_meV
        assert_allclose(hub.energies_meV, levels, rtol=0, atol=1e-12)
    else:
        ref = dot_hamiltonian(V, fit, material=MAT, source="grid")
        assert_allclose(hub.e_meV, ref.e_meV, atol=3e-4 * HW0)
        assert_allclose(hub.t_meV, ref.t_meV, rtol=5e-3)


@pytest.mark.parametrize("method", ["grid", "lcho"])
def test_detuning_near_the_orbital_spacing_is_flagged_invalid(method: str) -> None:
    """BLD well at d = 3: at zero detuning the two-site model holds and t is the reference;
    detuned by ~0.9 hbar w0, the right dot's s-orbital has left the two lowest states (the
    left dot's p-orbital took its place) and the construction's t, 19x the real one, is an
    artefact: refused, with the weights."""
    settings = HubbardSettings(method=method, n_shell=6, coulomb="fourier")
    V, a = quartic_double_well(3.0)
    hub = hubbard_parameters(V, centres_nm=[(-a, 0), (a, 0)], material=MAT, settings=settings)
    # the grid's 5-point error; LCHO's heavier barrier tails at d = 3 (as in the tests above)
    rtol = {"grid": 5e-3, "lcho": 2e-2}[method]
    assert_allclose(hub.t_meV[0, 1] / HW0, T_EXACT[3.0], rtol=rtol)
    assert np.all(hub.projection_weight > 0.95)
    V, a = quartic_double_well(3.0, tilt_meV=0.6 * HW0)
    with pytest.raises(WellError, match="min_projection_weight") as info:
        hubbard_parameters(V, centres_nm=[(-a, 0), (a, 0)], material=MAT, settings=settings)
    assert info.value.projection_weight[1] < 0.1 < 0.9 < info.value.projection_weight[0]
    unchecked = HubbardSettings(method=method, n_shell=6, coulomb="fourier",
                                min_projection_weight=0.0)
    artefact = hubbard_parameters(V, centres_nm=[(-a, 0), (a, 0)], material=MAT,
                                  settings=unchecked)
    assert abs(artefact.t_meV[0, 1] / HW0) > 10 * abs(T_EXACT[3.0])


@pytest.mark.parametrize("source", ["grid", "lcho"])
def test_wannier_orbitals(source: str) -> None:
    """Orthonormal on the grid, localised, mirror images of each other, and h = <w|H|w>."""
    V, a = quartic_double_well(1.5)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    hub = dot_hamiltonian(V, fit, material=MAT, source=source, n_shell=5)
    h = float(V.x[1] - V.x[0])
    w = hub.orbitals.reshape(2, -1)
    assert_allclose(w @ w.T * h * h, np.eye(2), atol=1e-10)
    left = (hub.x_nm < 0)[None, :] * np.ones_like(hub.orbitals[0])
    assert np.sum(hub.orbitals[0] ** 2 * left) * h * h > 0.9
    assert_allclose(hub.orbitals[1], hub.orbitals[0][:, ::-1], atol=1e-6)
    assert np.all(hub.projection_weight > 0.9)


def test_near_singular_overlap_is_handled() -> None:
    """Close dots and high shells: S has eigenvalues ~1e-16, the levels stay right."""
    V, a = quartic_double_well(1.0)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    sol = solve_lcho(V, fit, material=MAT, n_shell=8, n_states=2)
    assert sol.n_dropped > 0
    ref = solve_states(V, material=MAT, n_states=2).energies_meV
    assert np.all(sol.energies_meV >= ref - 1e-9)
    assert_allclose(sol.energies_meV, ref, atol=3e-4 * HW0)
    with pytest.raises(ValueError, match="singular"):
        paper_loewdin_elements(sol)


def test_bad_arguments() -> None:
    V, a = quartic_double_well(1.5, h=L0 / 5)
    fit = fit_oscillators(V, [(-a, 0), (a, 0)], material=MAT)
    with pytest.raises(ValueError, match="source"):
        dot_hamiltonian(V, fit, material=MAT, source="exact")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_shell"):
        dot_hamiltonian(V, fit, material=MAT, n_shell=-1)
    with pytest.raises(ValueError, match="frequencies"):
        Oscillator(0.0, 0.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="linearly dependent"):
        dot_hamiltonian(V, [fit[0], fit[0]], material=MAT, n_shell=2)
