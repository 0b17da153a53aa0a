"""On-site Coulomb integrals against the closed form for Gaussian orbitals."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import integrate

from qdlib.hubbard.coulomb import (
    coulomb_fourier,
    coulomb_gaussian_meV,
    coulomb_vegas,
    z_form_factor,
)
from qdlib.material import Material

MAT = Material()
AB = MAT.bohr_radius_nm
# e^2 / (4 pi eps eps0 a_B*) = 2 Ry*
COULOMB_UNIT_MEV = 2 * MAT.rydberg_meV


def gaussian_orbital(
    lx_nm: float, h_nm: float, *, ly_nm: float | None = None, half_width: float = 6.0
) -> np.ndarray:
    """``exp(-x^2/2lx^2 - y^2/2ly^2)`` on a grid whose nodes miss the centre, normalised."""
    ly_nm = lx_nm if ly_nm is None else ly_nm
    half = half_width * max(lx_nm, ly_nm)
    n = int(2 * half / h_nm) + 1
    # An off-node centre, so no accidental symmetry of the samples helps.
    x = (np.arange(n) - n // 2 + 0.31) * h_nm
    y = (np.arange(n) - n // 2 - 0.17) * h_nm
    X, Y = np.meshgrid(x, y)
    w = np.exp(-0.5 * (X / lx_nm) ** 2 - 0.5 * (Y / ly_nm) ** 2)
    return w / np.sqrt(np.sum(w**2) * h_nm**2)


@pytest.mark.parametrize(
    ("l", "W", "expected"),
    [
        (1.0, 0.0, 1.2533141373),
        (1.0, 0.5, 1.1592449170),
        (1.0, 1.0, 1.0805312935),
        (2.0, 1.0, 0.5796224585),
    ],
)
def test_gaussian_reference_values(l: float, W: float, expected: float) -> None:
    u = coulomb_gaussian_meV(l * AB, W * AB, MAT) / COULOMB_UNIT_MEV
    assert_allclose(u, expected, rtol=2e-10)


def test_strict_2d_limit() -> None:
    for l in (0.5, 1.0, 3.0):
        u0 = coulomb_gaussian_meV(l * AB, 0.0, MAT)
        assert_allclose(u0, np.sqrt(np.pi / 2) / l * COULOMB_UNIT_MEV, rtol=1e-14)
        # W -> 0 is continuous: U - U0 = O(W)
        assert_allclose(coulomb_gaussian_meV(l * AB, 1e-7 * AB, MAT), u0, rtol=1e-6)


def test_form_factor_matches_its_definition() -> None:
    def direct(b: float) -> float:
        def f(zp: float, z: float) -> float:
            return 4 * np.sin(np.pi * z) ** 2 * np.sin(np.pi * zp) ** 2 * np.exp(-b * (z - zp))

        # z' < z half of the square, twice: no kink of |z - z'| inside the domain
        return 2 * integrate.dblquad(f, 0, 1, 0, lambda z: z, epsabs=1e-14, epsrel=1e-13)[0]

    b = np.array([0.0, 5e-5, 2e-4, 0.3, 2.0, 7.0])
    assert_allclose(z_form_factor(b), [direct(x) for x in b], rtol=1e-9, atol=0)
    # The series and the closed form meet at the switch.
    assert_allclose(z_form_factor(1e-4 * (1 - 1e-12)), z_form_factor(1e-4), rtol=1e-11)


@pytest.mark.parametrize(("l", "W"), [(1.0, 0.0), (1.0, 0.5), (1.0, 1.0), (2.0, 1.0), (1.5, 3.0)])
def test_fourier_on_gridded_gaussian(l: float, W: float) -> None:
    exact = coulomb_gaussian_meV(l * AB, W * AB, MAT)
    # h = l/3 is a coarse grid; the Fourier method is still spectrally accurate.
    u = coulomb_fourier(gaussian_orbital(l * AB, l * AB / 3), l * AB / 3, W * AB, MAT)
    assert_allclose(u, exact, rtol=1e-8)


@pytest.mark.parametrize("W", [0.0, 1.0])
def test_fourier_on_anisotropic_gaussian(W: float) -> None:
    """Elliptic orbital: the angular quadrature must resolve |rho(q, phi)|^2."""
    lx, ly = 0.7, 2.1  # a_B*

    def radial(q: float, phi: float) -> float:
        a2 = (lx * np.cos(phi)) ** 2 + (ly * np.sin(phi)) ** 2
        return np.exp(-0.5 * q * q * a2) * float(z_form_factor(q * W))

    # U = (1/pi) int dphi int dq |rho|^2 F  in Ry*; four equal quadrants; exp(-q^2 lx^2/2)
    # is below 1e-20 at q = 15.
    u_ry = 4 * integrate.dblquad(radial, 0, np.pi / 2, 0, 15, epsabs=1e-12)[0] / np.pi
    h = 0.2 * AB
    u = coulomb_fourier(gaussian_orbital(lx * AB, h, ly_nm=ly * AB), h, W * AB, MAT)
    assert_allclose(u, u_ry * MAT.rydberg_meV, rtol=1e-8)


@pytest.mark.parametrize(("l", "W"), [(1.0, 0.0), (1.0, 1.0), (2.0, 0.5)])
def test_vegas_on_gridded_gaussian(l: float, W: float) -> None:
    exact = coulomb_gaussian_meV(l * AB, W * AB, MAT)
    h = l * AB / 5
    r = coulomb_vegas(gaussian_orbital(l * AB, h), h, W * AB, MAT, neval=10_000, seed=7)
    assert abs(r.mean_meV - exact) < 3 * r.sdev_meV
    # Honest error bar: percent-level budget, not a collapsed or inflated estimate.
    assert 1e-5 < r.sdev_meV / exact < 3e-3
    assert r.n_eval >= 20 * 10_000 * 0.9


def test_vegas_error_bar_is_honest_over_seeds() -> None:
    """The spread of independent runs matches the quoted sdev (chi^2 of 8 runs)."""
    l, W = 1.0, 1.0
    exact = coulomb_gaussian_meV(l * AB, W * AB, MAT)
    h = AB / 4
    w = gaussian_orbital(l * AB, h)
    z = []
    for seed in range(8):
        r = coulomb_vegas(w, h, W * AB, MAT, neval=3000, seed=seed)
        z.append((r.mean_meV - exact) / r.sdev_meV)
    chi2 = float(np.sum(np.square(z)))
    # 8 degrees of freedom: the 0.1 % and 99.9 % quantiles are 0.86 and 26.1.
    assert 0.86 < chi2 < 26.1, z


def test_vegas_same_seed_same_number() -> None:
    h = AB / 4
    w = gaussian_orbital(AB, h)
    a = coulomb_vegas(w, h, 0.5 * AB, MAT, neval=2000, nitn=3, nitn_adapt=2, seed=11)
    b = coulomb_vegas(w, h, 0.5 * AB, MAT, neval=2000, nitn=3, nitn_adapt=2, seed=11)
    c = coulomb_vegas(w, h, 0.5 * AB, MAT, neval=2000, nitn=3, nitn_adapt=2, seed=12)
    assert a == b
    assert a.mean_meV != c.mean_meV
    g = coulomb_vegas(
        w, h, 0.5 * AB, MAT, neval=2000, nitn=3, nitn_adapt=2, seed=np.random.default_rng(11)
    )
    assert g == a


def test_methods_agree_on_a_two_lobed_orbital() -> None:
    """A non-Gaussian orbital (a p-like state with a tail): vegas and Fourier agree."""
    h = 3.0
    x = np.arange(-150, 151, h)
    X, Y = np.meshgrid(x, x[20:80] + 10)
    w = (X / 20) * np.exp(-(X**2 + 2 * Y**2) / (2 * 25.0**2))
    w /= np.sqrt(np.sum(w**2) * h * h)
    u_fourier = coulomb_fourier(w, h, 10.0, MAT)
    r = coulomb_vegas(w, h, 10.0, MAT, neval=10_000, seed=3)
    assert abs(r.mean_meV - u_fourier) < 3 * r.sdev_meV
    assert r.sdev_meV < 1e-2 * u_fourier


def test_strict_2d_gridded() -> None:
    l = 1.3 * AB
    exact = np.sqrt(np.pi / 2) / (l / AB) * COULOMB_UNIT_MEV
    h = l / 4
    w = gaussian_orbital(l, h)
    assert_allclose(coulomb_fourier(w, h, 0.0, MAT), exact, rtol=1e-8)
    r = coulomb_vegas(w, h, 0.0, MAT, neval=5000, seed=0)
    assert abs(r.mean_meV - exact) < 3 * r.sdev_meV


def test_translation_and_scaling() -> None:
    """U depends on the density only up to translation; it scales as 1/length."""
    h = 4.0
    w = gaussian_orbital(20.0, h)
    shifted = np.roll(np.pad(w, 10), (3, -5), axis=(0, 1))
    u = coulomb_fourier(w, h, 8.0, MAT)
    assert_allclose(coulomb_fourier(shifted, h, 8.0, MAT), u, rtol=1e-12)
    w2 = gaussian_orbital(40.0, 2 * h)
    assert_allclose(2 * coulomb_fourier(w2, 2 * h, 16.0, MAT), u, rtol=1e-10)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"orbital": np.full((5, 5), np.nan)}, "NaN"),
        ({"orbital": np.ones((5, 5))}, "normalised"),
        ({"h_nm": -1.0}, "h_nm"),
        ({"well_width_nm": -2.0}, "well_width_nm"),
        ({"orbital": np.ones(5)}, "2D"),
    ],
)
def test_bad_input_is_rejected(kwargs: dict, match: str) -> None:
    h = 4.0
    args = {"orbital": gaussian_orbital(20.0, h), "h_nm": h, "well_width_nm": 5.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        coulomb_fourier(args["orbital"], args["h_nm"], args["well_width_nm"], MAT)
    with pytest.raises(ValueError, match=match):
        coulomb_vegas(args["orbital"], args["h_nm"], args["well_width_nm"], MAT, neval=1000, seed=0)
    with pytest.raises(ValueError, match="neval"):
        coulomb_vegas(gaussian_orbital(20.0, h), h, 5.0, MAT, neval=10, seed=0)
