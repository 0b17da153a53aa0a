"""2D single-particle solver against oscillator spectra, the 5-point h^2 shift and dense solves."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.constants as sc
import scipy.linalg as sla
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.material import Material
from qdlib.states.schrodinger import GridHamiltonian, crop_window, solve_states

MAT = Material()


def field(V: np.ndarray, x: np.ndarray, y: np.ndarray) -> xr.DataArray:
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV"})


def axis(half_nm: float, h_nm: float) -> np.ndarray:
    n = round(2 * half_nm / h_nm) + 1
    return (np.arange(n) - (n - 1) / 2) * h_nm


def hbar_omega_meV(l_nm: float, material: Material = MAT) -> float:
    """``hbar w = W Ry*`` with ``l = sqrt(2 / W) a_B*``."""
    return 2 * (material.bohr_radius_nm / l_nm) ** 2 * material.rydberg_meV


def oscillator(lx_nm: float, ly_nm: float, h_nm: float, half_widths: float = 6.0):
    """``V = hbar wx / 2 (x / lx)^2 + hbar wy / 2 (y / ly)^2`` on a box of ``half_widths l``."""
    x, y = axis(half_widths * lx_nm, h_nm), axis(half_widths * ly_nm, h_nm)
    wx, wy = hbar_omega_meV(lx_nm), hbar_omega_meV(ly_nm)
    V = 0.5 * wx * (x[None, :] / lx_nm) ** 2 + 0.5 * wy * (y[:, None] / ly_nm) ** 2
    return field(V, x, y), wx, wy


def stencil_shift(n: np.ndarray, hbar_w: float, h_over_l: float) -> np.ndarray:
    """5-point lowering of a 1D oscillator level ``n``: ``hbar w (h/l)^2 / 32 (2n^2+2n+1)``."""
    return hbar_w * h_over_l**2 / 32 * (2 * n**2 + 2 * n + 1)


def exact_1d_levels(V_1d_meV: np.ndarray, h_nm: float, k: int) -> np.ndarray:
    """Lowest ``k`` levels of the 1D 3-point problem: the discrete 2D problem is separable."""
    inv_h2 = (MAT.bohr_radius_nm / h_nm) ** 2
    d = 2 * inv_h2 + V_1d_meV / MAT.rydberg_meV
    e = np.full(len(V_1d_meV) - 1, -inv_h2)
    return sla.eigh_tridiagonal(d, e, select="i", select_range=(0, k - 1))[0] * MAT.rydberg_meV


# h / l = 0.2 and a box of +-6 l. The next order of the stencil error is (h/l)^2 times the
# h^2 shift times ~(n^2 + 1)/10: measured in 1D it is 0.25% (n = 0) to 1.2% (n = 4) of the
# shift, well inside the 5% checked. The box walls move level n by ~exp(-36) (6^2)^n hbar w,
# < 1e-9 hbar w for n <= 4, against a 5% window of >= 1.2e-4 hbar w.
L_NM, H_NM = 20.0, 4.0
SHELLS = 5  # n = nx + ny <= 4: 15 states


@pytest.fixture(scope="module")
def isotropic():
    V, w, _ = oscillator(L_NM, L_NM, H_NM)
    return V, w, solve_states(V, n_states=SHELLS * (SHELLS + 1) // 2)


def test_isotropic_oscillator_levels_and_degeneracies(isotropic):
    _, w, res = isotropic
    expected = np.concatenate([np.full(n + 1, n + 1.0) for n in range(SHELLS)])
    assert_array_equal(np.rint(res.energies_meV / w), expected)
    # The stencil lowers shell n by at most 1.05% of hbar w (n + 1) at h / l = 0.2.
    assert_allclose(res.energies_meV, w * expected, rtol=0.011)
    assert np.all(res.energies_meV < w * expected)


def test_stencil_shift_matches_h2_prediction(isotropic):
    _, w, res = isotropic
    nx, ny = np.array([(i, n - i) for n in range(SHELLS) for i in range(n + 1)]).T
    predicted_shift = stencil_shift(nx, w, H_NM / L_NM) + stencil_shift(ny, w, H_NM / L_NM)
    predicted = w * (nx + ny + 1) - predicted_shift
    order = np.argsort(predicted)
    measured_shift = w * (nx + ny + 1)[order] - res.energies_meV
    assert_allclose(measured_shift, predicted_shift[order], rtol=0.05)
    # The h^4 term is positive relative to the prediction here and grows with n: a sign that
    # the comparison resolves the next order, not just the leading one.
    assert np.all(measured_shift > predicted_shift[order])


def test_isotropic_levels_equal_separable_discrete_spectrum(isotropic):
    """Shift-invert Lanczos finds every (exactly degenerate) discrete level to ~1e-10 meV."""
    V, w, res = isotropic
    x = V.x.values
    e1 = exact_1d_levels(0.5 * w * (x / L_NM) ** 2, H_NM, SHELLS)
    exact = np.sort(np.add.outer(e1, e1).ravel())[: len(res.energies_meV)]
    assert_allclose(res.energies_meV, exact, rtol=0, atol=1e-9)
    assert res.residual_meV.max() < 1e-9


def test_anisotropic_oscillator():
    lx, ly, h = 20.0, 12.0, 3.0  # rectangular window, 81 x 49 nodes
    V, wx, wy = oscillator(lx, ly, h)
    assert V.shape == (49, 81)
    res = solve_states(V, n_states=8)

    n = np.arange(8)
    cont = (wx * (n[:, None] + 0.5) + wy * (n[None, :] + 0.5)).ravel()
    shift = np.add.outer(stencil_shift(n, wx, h / lx), stencil_shift(n, wy, h / ly)).ravel()
    order = np.argsort(cont - shift)[:8]
    assert_allclose(cont[order] - res.energies_meV, shift[order], rtol=0.05)

    # The states lie along the right axes: <x^2> = lx^2 / 2 and <y^2> = ly^2 / 2 for (0, 0).
    X, Y = np.meshgrid(res.x_nm, res.y_nm)
    rho = res.states[0] ** 2 * h**2
    assert_allclose([np.sum(rho * X**2), np.sum(rho * Y**2)], [lx**2 / 2, ly**2 / 2], rtol=0.01)
    # The first excited state is (1, 0): odd in x, even in y.
    assert_allclose(res.states[1], -res.states[1][:, ::-1], atol=1e-9)
    assert_allclose(res.states[1], res.states[1][::-1, :], atol=1e-9)


def test_states_are_orthonormal_in_nm(isotropic):
    _, _, res = isotropic
    h = res.spacing_nm
    flat = res.states.reshape(len(res.states), -1)
    assert_allclose(flat @ flat.T * h**2, np.eye(len(flat)), atol=1e-10)
    assert res.states.shape == (15, len(res.y_nm), len(res.x_nm))
    with pytest.raises(ValueError):
        res.states[0, 0, 0] = 1.0  # results are read-only


@pytest.mark.parametrize(
    "material", [MAT, Material(effective_mass=0.19, eps_r=11.7)], ids=["GaAs-like", "Si-like"]
)
def test_material_units_against_si(material):
    """An oscillator built in SI units: ground level hbar w, <r^2> = l^2 = hbar / (m w)."""
    hbar_w_meV = 4.0
    m = material.effective_mass * sc.m_e
    omega = hbar_w_meV * 1e-3 * sc.e / sc.hbar
    l_nm = np.sqrt(sc.hbar / (m * omega)) * 1e9
    W = hbar_w_meV / material.rydberg_meV
    assert_allclose(l_nm, np.sqrt(2 / W) * material.bohr_radius_nm, rtol=1e-8)

    h = 0.1 * l_nm
    x = axis(6 * l_nm, h)
    r2_m2 = (x[None, :] ** 2 + x[:, None] ** 2) * 1e-18
    V = field(0.5 * m * omega**2 * r2_m2 / (1e-3 * sc.e), x, x)
    res = solve_states(V, material=material, n_states=1)
    assert_allclose(res.energies_meV[0], hbar_w_meV * (1 - 2 * 0.1**2 / 32), rtol=1e-4)
    X, Y = np.meshgrid(res.x_nm, res.y_nm)
    assert_allclose(np.sum(res.states[0] ** 2 * (X**2 + Y**2)) * h**2, l_nm**2, rtol=0.01)


def gaussian_double_well(a_nm: float, h_nm: float, *, half_x: float, half_y: float):
    x, y = axis(half_x, h_nm), axis(half_y, h_nm)
    X, Y = np.meshgrid(x, y)
    V = -100 * sum(np.exp(-((X - s * a_nm / 2) ** 2 + Y**2) / (2 * 15.0**2)) for s in (-1, 1))
    return field(V, x, y)


@pytest.mark.parametrize("fd_order", [2, 4])
def test_tiny_tunnel_splitting_matches_dense_solve(fd_order):
    """A splitting of ~1e-6 meV is resolved: the default tolerance is tight enough, and the
    banded factor of either stencil is the CSR operator's."""
    V = gaussian_double_well(80.0, 5.0, half_x=100.0, half_y=40.0)
    H = GridHamiltonian(V.shape, 5.0, fd_order=fd_order).matrix(V.values).toarray()
    dense = sla.eigh(H, eigvals_only=True, subset_by_index=(0, 5)) * MAT.rydberg_meV
    res = solve_states(V, n_states=6, fd_order=fd_order)
    assert 1e-7 < dense[1] - dense[0] < 1e-5
    assert_allclose(res.energies_meV, dense, rtol=0, atol=1e-10)
    assert_allclose(np.diff(res.energies_meV)[0], dense[1] - dense[0], rtol=1e-3)


@pytest.mark.parametrize("fd_order", [2, 4])
def test_transposed_window_gives_transposed_states(fd_order):
    """Both orientations of the banded factorisation agree (no symmetry, unique signs)."""
    x, y = axis(60.0, 4.0), axis(40.0, 4.0)
    X, Y = np.meshgrid(x, y)
    V = 0.02 * ((X - 7.0) ** 2 + 2.3 * (Y + 3.0) ** 2) + 0.05 * X * Y + 0.1 * X
    res = solve_states(field(V, x, y), n_states=4, fd_order=fd_order)
    res_t = solve_states(field(V.T, y, x), n_states=4, fd_order=fd_order)
    assert_allclose(res_t.energies_meV, res.energies_meV, rtol=0, atol=1e-9)
    assert_allclose(res_t.states, res.states.transpose(0, 2, 1), atol=1e-8)


def test_fourth_order_stencil_error_falls_as_h4():
    """The 9-point cross converges at O(h^4): halving h cuts each oscillator level's error
    ~16x (the next term, O(h^6), moves the ratio by ~(h/l)^2), and at h / l = 0.2 the error
    is 40-80x below the 5-point one for these four levels."""
    errors = {}
    for h in (4.0, 2.0):
        V, w, _ = oscillator(L_NM, L_NM, h)
        exact = w * np.array([1.0, 2.0, 2.0, 3.0])
        errors[h] = {
            o: solve_states(V, n_states=4, fd_order=o).energies_meV - exact for o in (2, 4)
        }
    ratio = errors[4.0][4] / errors[2.0][4]
    assert np.all((ratio > 14) & (ratio < 18)), ratio
    assert np.all(np.abs(errors[4.0][4]) < np.abs(errors[4.0][2]) / 30)
    with pytest.raises(ValueError, match="fd_order"):
        GridHamiltonian((4, 4), 1.0, fd_order=3)


@settings(max_examples=15, deadline=None)
@given(
    coeffs=st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6),
    offset=st.floats(-500.0, 500.0),
)
def test_levels_lie_above_min_V_and_shift_with_V(coeffs, offset):
    """Every level exceeds min V (the label shortcut's premise); V + c shifts levels by c."""
    x, y = axis(40.0, 5.0), axis(30.0, 5.0)
    X, Y = np.meshgrid(x / 40, y / 30)
    c = coeffs
    V = c[0] * X + c[1] * Y + c[2] * X**2 + c[3] * Y**2 + c[4] * X * Y + c[5] * np.sin(3 * X)
    res = solve_states(field(V, x, y), n_states=3)
    assert res.energies_meV[0] > V.min()
    res_c = solve_states(field(V + offset, x, y), n_states=3)
    assert_allclose(res_c.energies_meV, res.energies_meV + offset, rtol=0, atol=1e-8)


def good_field() -> xr.DataArray:
    x, y = axis(20.0, 5.0), axis(10.0, 5.0)
    return field(np.zeros((len(y), len(x))), x, y)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda V: V.values, "DataArray"),
        (lambda V: V.rename({"x": "z"}), "dims"),
        (lambda V: V.assign_attrs(units="eV"), "units"),
        (lambda V: V.assign_coords(x=V.x.assign_attrs(units="um")), "units"),
        (lambda V: V.where(V.x < 10), "NaN"),
        (lambda V: V.assign_coords(x=V.x.values**3), "not uniform"),
        (lambda V: V.assign_coords(x=V.x.values[::-1]), "increasing"),
        (lambda V: V.assign_coords(x=2 * V.x.values), "spacings differ"),
        (lambda V: V.isel(y=[0]), ">= 2 nodes"),
        (lambda V: V.drop_vars("x"), "no coordinate 'x'"),
    ],
)
def test_bad_potential_raises(mutate, match):
    with pytest.raises(ValueError, match=match):
        solve_states(mutate(good_field()))


def test_bad_arguments_raise():
    V = good_field()
    with pytest.raises(ValueError, match="n_states"):
        solve_states(V, n_states=V.size)
    with pytest.raises(ValueError, match="n_states"):
        solve_states(V, n_states=0)
    with pytest.raises(ValueError, match="tol"):
        solve_states(V, tol=-1.0)
    with pytest.raises(ValueError, match="spacing_nm"):
        GridHamiltonian((4, 4), 0.0)
    with pytest.raises(ValueError, match="does not match"):
        GridHamiltonian((4, 4), 1.0).matrix(np.zeros((4, 5)))


def test_dims_order_is_normalised():
    V = good_field() + good_field().x
    assert_allclose(
        solve_states(V.transpose("x", "y"), n_states=2).energies_meV,
        solve_states(V, n_states=2).energies_meV,
        rtol=0,
        atol=1e-12,
    )


def test_crop_window():
    x, y = axis(200.0, 5.0), axis(150.0, 5.0)
    V = field(np.zeros((len(y), len(x))), x, y)
    W = crop_window(V, [(-52.5, 0.0), (52.5, 0.0)], (117.5, 120.0))
    assert_allclose(W.x.values[[0, -1]], [-170.0, 170.0])
    assert_allclose(W.y.values[[0, -1]], [-120.0, 120.0])
    assert W.shape == (49, 69)
    assert grid_spacing_nm(W) == 5.0
    # A box past the plane is clipped to it.
    assert crop_window(V, [(0.0, 0.0)], 500.0).shape == V.shape
    with pytest.raises(ValueError, match="centres_nm"):
        crop_window(V, [0.0, 0.0], 10.0)
    with pytest.raises(ValueError, match="margin_nm"):
        crop_window(V, [(0.0, 0.0)], -1.0)
    with pytest.raises(ValueError, match="fewer than 2 nodes"):
        crop_window(V, [(1000.0, 0.0)], 10.0)
