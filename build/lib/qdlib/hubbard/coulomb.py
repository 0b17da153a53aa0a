"""On-site Coulomb integrals U of a gridded 2D orbital in a quantum well of finite width.

The carrier is ``Psi(r) = w(x, y) xi(z)`` with ``w`` sampled on a uniform lateral grid and the
lowest state of an infinite square well of width ``W``, ``xi(z) = sqrt(2/W) sin(pi z/W)``
(``W = 0``: strictly 2D). In effective atomic units of the material (lengths ``a_B*``,
energies ``Ry*``, Coulomb energy ``2/r``)

.. math::

    U = \\int d^3r\\, d^3r'\\; \\rho(x, y) \\xi^2(z)\\; \\frac{2}{|r - r'|}\\;
        \\rho(x', y') \\xi^2(z'), \\qquad \\rho = |w|^2 .

Two methods, which agree on resolved orbitals:

- :func:`coulomb_vegas`: the paper's 6D Monte Carlo integral (vegas), in centre-of-mass and
  polar relative coordinates, so the Jacobian ``s`` cancels the ``1/s`` singularity;
- :func:`coulomb_fourier`: deterministic, in Fourier space (a polar quadrature of the
  directly evaluated transform; no FFT),
  ``U = (1/pi) int_0^inf dq F(qW) int_0^{2pi} dphi |rho(q, phi)|^2`` (Ry*), with ``F`` the
  form factor of the well (:func:`z_form_factor`).

:func:`coulomb_gaussian_meV` is the closed form for a Gaussian orbital, the reference for both.

References
----------
Lepage, J. Comput. Phys. 439, 110386 (2021) (vegas).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import vegas
from numpy.typing import ArrayLike
from scipy import integrate, ndimage, special

from qdlib.material import Material

# Below this b the closed form of F loses digits to cancellation; the series is exact to O(b^3).
_F_SERIES_BELOW = 1e-4
# Density (relative to its maximum) below which grid points count as outside the orbital.
_SUPPORT_RTOL = 1e-12
# Spline order of the density interpolant used by vegas: cubic keeps the interpolation bias
# O(h^4) (bilinear would be ~(h/l)^2/12, 1e-3 already at h = l/4, above the MC error).
_SPLINE_ORDER = 3
# Zero cells added around the density so the cubic spline decays to 0 outside the grid.
_SPLINE_PAD = 4


@dataclass(frozen=True)
class CoulombResult:
    """Monte Carlo estimate of an on-site Coulomb integral.

    Attributes
    ----------
    mean_meV, sdev_meV
        Estimate of U and its standard deviation (meV).
    chi2_dof
        chi^2 per degree of freedom of the vegas iterations (about 1 when they agree).
    Q
        p-value of that chi^2 (tiny values flag unreliable error bars).
    n_eval
        Integrand evaluations used, adaptation included.
    """

    mean_meV: float
    sdev_meV: float
    chi2_dof: float
    Q: float
    n_eval: int


def z_form_factor(b: ArrayLike) -> np.ndarray:
    """Form factor of the well: ``F(b) = int int xi^2(z) xi^2(z') exp(-b |z - z'|/W) dz dz'``.

    .. math::

        F(b) = \\frac{3b + 8\\pi^2/b - 32\\pi^4 (1 - e^{-b}) / (b^2 (b^2 + 4\\pi^2))}
                     {b^2 + 4\\pi^2},

    with the series ``1 - b (1/3 - 5/(4 pi^2)) + (b^2/2)(1/6 - 1/pi^2)`` for ``b < 1e-4``.

    Parameters
    ----------
    b
        ``q W`` (dimensionless), >= 0, any shape.

    Returns
    -------
    numpy.ndarray
        ``F(b)``, same shape as ``b``; ``F(0) = 1`` (strict 2D), ``F ~ 3/b`` for large ``b``.
    """
    b = np.asarray(b, dtype=float)
    if np.any(b < 0) or not np.all(np.isfinite(b)):
        raise ValueError("z_form_factor needs finite b >= 0")
    pi2 = np.pi**2
    small = b < _F_SERIES_BELOW
    bb = np.where(small, 1.0, b)  # keeps the closed form finite where the series is used
    closed = (3 * bb + 8 * pi2 / bb + 32 * pi2**2 * np.expm1(-bb) / (bb**2 * (bb**2 + 4 * pi2))) / (
        bb**2 + 4 * pi2
    )
    series = 1 - b * (1 / 3 - 5 / (4 * pi2)) + 0.5 * b**2 * (1 / 6 - 1 / pi2)
    return np.where(small, series, closed)


def coulomb_gaussian_meV(l_nm: float, well_width_nm: float, material: Material) -> float:
    """On-site U of the Gaussian orbital ``w = exp(-r^2/(2 l^2)) / (sqrt(pi) l)`` (meV).

    .. math::

        U = \\frac{e^2}{4\\pi\\epsilon\\epsilon_0} \\int_0^\\infty e^{-q^2 l^2/2} F(qW)\\, dq,

    which is ``sqrt(pi/2) / l`` in the strict 2D limit ``W = 0``. The Coulomb unit
    ``e^2/(4 pi eps eps0 a_B*)`` is ``2 Ry*``.

    Parameters
    ----------
    l_nm
        Oscillator length ``l`` of the orbital (nm), > 0.
    well_width_nm
        Quantum-well width ``W`` (nm), >= 0.
    material
        Gives ``a_B*`` and ``Ry*``.
    """
    if not (np.isfinite(l_nm) and l_nm > 0):
        raise ValueError(f"l_nm must be finite and > 0, got {l_nm!r}")
    _check_width(well_width_nm)
    l = l_nm / material.bohr_radius_nm
    ratio = well_width_nm / l_nm
    if ratio == 0:
        u = np.sqrt(np.pi / 2)
    else:
        # q l = t; the integrand is a smooth Gaussian-weighted F, so adaptive quad is exact.
        u, _ = integrate.quad(
            lambda t: np.exp(-0.5 * t * t) * float(z_form_factor(t * ratio)),
            0,
            np.inf,
            epsabs=1e-14,
            epsrel=1e-12,
            limit=200,
        )
    return float(2 * u / l * material.rydberg_meV)


def coulomb_vegas(
    orbital: ArrayLike,
    h_nm: float,
    well_width_nm: float,
    material: Material,
    *,
    neval: int,
    nitn: int = 10,
    nitn_adapt: int = 10,
    seed: int | np.random.Generator = 0,
) -> CoulombResult:
    """On-site U of a gridded orbital by a 6D vegas integral (the paper's method).

    Coordinates: centre of mass ``R = (r + r')/2`` and relative ``s = r - r'`` in the plane,
    ``s = s (cos theta, sin theta)`` in polar form, and ``z, z'`` in the well:

    .. math::

        U = 2 \\int d^2R \\int_0^{s_{max}} ds \\int_0^{\\pi} d\\theta \\int_0^W dz
            \\int_0^W dz'\\; \\rho(R + s/2)\\, \\rho(R - s/2)\\, \\xi^2(z) \\xi^2(z')\\,
            \\frac{2 s}{\\sqrt{s^2 + (z - z')^2}}

    (Ry*, ``a_B*``). The factor ``s`` of ``d^2 s`` cancels the Coulomb singularity, so the
    integrand is bounded; the leading 2 folds ``theta`` onto ``[0, pi)`` using the symmetry
    ``s -> -s``. For ``W = 0`` the ``z`` integrals drop and the kernel is ``2``. The density
    between grid nodes is a cubic spline of ``|w|^2`` (zero outside the grid), so the bias
    from interpolation is O(h^4).

    Parameters
    ----------
    orbital
        ``w`` on a uniform grid, shape ``(ny, nx)``, real (nm^-1), normalised
        ``sum |w|^2 h^2 = 1``; it is renormalised exactly, a norm off by more than 1e-3 is
        an error.
    h_nm
        Grid spacing (nm), the same in x and y.
    well_width_nm
        Quantum-well width ``W`` (nm), >= 0.
    material
        Gives ``a_B*`` and ``Ry*``.
    neval
        Integrand evaluations per vegas iteration.
    nitn
        Iterations averaged into the result.
    nitn_adapt
        Preceding iterations that only train the vegas map (discarded). Measured on Gaussian
        orbitals: 10 of them halve the error of 5. With them, ``neval = 1e4``, ``nitn = 10``
        gives a relative sdev of about 4.5e-4 for ``W = 0`` and 8e-4 for ``W = l``, falling
        like ``1/sqrt(neval nitn)``.
    seed
        Seed or generator of the uniform numbers vegas draws; the same seed gives the same
        result.

    Returns
    -------
    CoulombResult
        Mean and standard deviation of U (meV) and the vegas consistency diagnostics.
    """
    if int(neval) < 1000:
        raise ValueError(f"neval must be >= 1000, got {neval!r}")
    if int(nitn) < 1 or int(nitn_adapt) < 0:
        raise ValueError(f"need nitn >= 1 and nitn_adapt >= 0, got {nitn!r}, {nitn_adapt!r}")
    rho, h = _density_au(orbital, h_nm, material)
    width = _check_width(well_width_nm) / material.bohr_radius_nm
    rho = _crop_to_support(rho)
    coeffs = ndimage.spline_filter(
        np.pad(rho, _SPLINE_PAD), order=_SPLINE_ORDER, mode="grid-constant"
    )
    ny, nx = rho.shape
    # Box of the padded density: node (i, j) of the cropped array sits at (j h, i h).
    lo = -_SPLINE_PAD * h
    box = np.array([[lo, (nx - 1 + _SPLINE_PAD) * h], [lo, (ny - 1 + _SPLINE_PAD) * h]])
    s_max = float(np.hypot(*(box[:, 1] - box[:, 0])))
    limits = [box[0], box[1], (0.0, s_max), (0.0, np.pi)]
    if width > 0:
        limits += [(0.0, width), (0.0, width)]

    def density(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        idx = np.stack([y / h + _SPLINE_PAD, x / h + _SPLINE_PAD])
        return ndimage.map_coordinates(
            coeffs, idx, order=_SPLINE_ORDER, prefilter=False, mode="grid-constant", cval=0.0
        )

    @vegas.lbatchintegrand
    def integrand(p: np.ndarray) -> np.ndarray:
        rx, ry, s, theta = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
        dx, dy = 0.5 * s * np.cos(theta), 0.5 * s * np.sin(theta)
        pair = density(rx + dx, ry + dy) * density(rx - dx, ry - dy)
        if width == 0:
            return 4.0 * pair
        z, zp = p[:, 4], p[:, 5]
        xi2 = (2 / width) ** 2 * (np.sin(np.pi * z / width) * np.sin(np.pi * zp / width)) ** 2
        return 4.0 * pair * xi2 * s / np.hypot(s, z - zp)

    rng = np.random.default_rng(seed)
    integ = vegas.Integrator(limits, ran_array_generator=rng.random)
    n_train = 0
    if nitn_adapt:
        n_train = integ(integrand, nitn=int(nitn_adapt), neval=int(neval)).sum_neval
    result = integ(integrand, nitn=int(nitn), neval=int(neval))
    ry = material.rydberg_meV
    dof = max(result.dof, 1)
    return CoulombResult(
        mean_meV=float(result.mean * ry),
        sdev_meV=float(result.sdev * ry),
        chi2_dof=float(result.chi2 / dof),
        Q=float(result.Q),
        n_eval=int(result.sum_neval + n_train),
    )


def coulomb_fourier(
    orbital: ArrayLike,
    h_nm: float,
    well_width_nm: float,
    material: Material,
    *,
    tol: float = 1e-14,
    kernel: Callable[[np.ndarray], np.ndarray] | None = None,
) -> float:
    """On-site U of a gridded orbital, deterministic, in Fourier space (meV).

    .. math::

        U = \\frac{1}{(2\\pi)^2} \\int d^2q\\, |\\rho(q)|^2\\, \\frac{2 \\cdot 2\\pi}{q} F(qW)
          = \\frac{2}{\\pi} \\int_0^{q_N} dq\\, F(qW) \\int_0^{\\pi} d\\phi\\,
            |\\rho(q, \\phi)|^2 \\quad (\\mathrm{Ry}^*),

    ``2 * 2 pi / q`` being the 2D transform of ``2/r`` and ``F`` (:func:`z_form_factor`) the
    well. In polar q-coordinates the ``1/q`` singularity cancels against the Jacobian, so
    nothing singular is left to treat. ``rho(q) = h^2 sum_j rho_j exp(-i q.r_j)`` is the
    transform of the samples evaluated directly at the quadrature nodes (one real matrix
    product per component), not by an FFT: no periodic images exist, so nothing needs zero
    padding. ``|rho|^2`` is even in ``q``, so ``phi`` runs over ``[0, pi)``.

    Quadrature: Gauss-Legendre panels in ``q`` of width ``4/R`` (``R``: radius of the
    orbital's support about its centroid, so ``|rho|^2``, the transform of a function of
    extent ``2R``, varies little within a panel), 12 nodes each, from 0 until a panel's
    integrand falls below ``tol`` (relative) or the Nyquist wavenumber ``q_N = pi/h``; in
    ``phi`` the trapezoidal rule (exponentially accurate for periodic integrands) with
    ``q R + 8`` nodes, which resolves the angular harmonics ``|m| <~ 2 q R``. The result is
    exact up to the aliasing of the sampled density, i.e. spectrally accurate in ``h``.

    Parameters
    ----------
    orbital
        ``w`` on a uniform grid, shape ``(ny, nx)``, real (nm^-1), normalised
        ``sum |w|^2 h^2 = 1`` (renormalised exactly; a norm off by more than 1e-3 is an
        error).
    h_nm
        Grid spacing (nm), the same in x and y.
    well_width_nm
        Quantum-well width ``W`` (nm), >= 0.
    material
        Gives ``a_B*`` and ``Ry*``.
    tol
        Relative size of the radial integrand at which the q integration stops.
    kernel
        The interaction at wavenumbers ``q`` (nm^-1) relative to the strictly 2D law
        ``2 * 2 pi / q``, in place of ``F(qW)`` (a layered medium:
        :mod:`qdlib.hubbard.screening`); it must fall off no slower than ``F``.
    """
    if not 0 < tol < 1e-3:
        raise ValueError(f"tol must be in (0, 1e-3), got {tol!r}")
    rho, h = _density_au(orbital, h_nm, material)
    width = _check_width(well_width_nm) / material.bohr_radius_nm
    rho = _crop_to_support(rho)
    ny, nx = rho.shape
    x = np.arange(nx) * h
    y = np.arange(ny) * h
    w = rho * h * h
    # Centring the coordinates keeps the phases small; |rho(q)|^2 does not depend on it.
    x -= np.sum(w.sum(axis=0) * x)
    y -= np.sum(w.sum(axis=1) * y)
    inside = rho > _SUPPORT_RTOL * rho.max()
    radius = float(np.sqrt(np.max(np.add.outer(y**2, x**2)[inside])))
    radius = max(radius, h)
    panel = 4.0 / radius
    q_nyquist = np.pi / h
    nodes, weights = special.roots_legendre(12)
    total = 0.0
    q_lo = 0.0
    while q_lo < q_nyquist:
        q_hi = min(q_lo + panel, q_nyquist)
        q = q_lo + 0.5 * (q_hi - q_lo) * (nodes + 1)
        n_phi = int(np.ceil(q_hi * radius)) + 8
        phi = np.arange(n_phi) * (np.pi / n_phi)
        qx = np.outer(q, np.cos(phi)).ravel()
        qy = np.outer(q, np.sin(phi)).ravel()
        # sum_{i,j} w_ij exp(-i (qx x_j + qy y_i)) as (E_y w) . E_x, row by row.
        cy, sy = np.cos(np.outer(qy, y)), np.sin(np.outer(qy, y))
        cx, sx = np.cos(np.outer(qx, x)), np.sin(np.outer(qx, x))
        cyw, syw = cy @ w, sy @ w
        re = np.sum(cyw * cx - syw * sx, axis=1)
        im = np.sum(cyw * sx + syw * cx, axis=1)
        angular = (re**2 + im**2).reshape(q.size, n_phi).sum(axis=1) * (np.pi / n_phi)
        form = z_form_factor(q * width) if kernel is None else kernel(q / material.bohr_radius_nm)
        radial = angular * form
        total += 0.5 * (q_hi - q_lo) * float(weights @ radial)
        if np.max(np.abs(radial)) < tol * np.pi:  # the integrand starts at pi (q = 0)
            break
        q_lo = q_hi
    return float(2 / np.pi * total * material.rydberg_meV)


def _check_width(well_width_nm: float) -> float:
    if not (np.isfinite(well_width_nm) and well_width_nm >= 0):
        raise ValueError(f"well_width_nm must be finite and >= 0, got {well_width_nm!r}")
    return float(well_width_nm)


def _density_au(orbital: ArrayLike, h_nm: float, material: Material) -> tuple[np.ndarray, float]:
    """``rho = |w|^2`` in ``a_B*^-2``, normalised to ``sum rho h^2 = 1``, and ``h`` in ``a_B*``."""
    w = np.asarray(orbital)
    if w.ndim != 2 or min(w.shape) < 3:
        raise ValueError(f"orbital must be a 2D array of at least 3 x 3, got shape {w.shape}")
    if np.iscomplexobj(w):
        raise ValueError("orbital must be real (a Wannier-like orbital of a real Hamiltonian)")
    if not np.all(np.isfinite(w)):
        raise ValueError("orbital contains NaN or inf")
    if not (np.isfinite(h_nm) and h_nm > 0):
        raise ValueError(f"h_nm must be finite and > 0, got {h_nm!r}")
    rho = w.astype(float) ** 2
    norm = float(rho.sum() * h_nm**2)
    if abs(norm - 1) > 1e-3:
        raise ValueError(f"orbital must be normalised (sum |w|^2 h^2 = 1), got {norm:.6g}")
    h = h_nm / material.bohr_radius_nm
    return rho / (rho.sum() * h * h), h


def _crop_to_support(rho: np.ndarray) -> np.ndarray:
    """Smallest sub-array holding every node where ``rho > 1e-12 max(rho)``."""
    rows = np.flatnonzero(np.any(rho > _SUPPORT_RTOL * rho.max(), axis=1))
    cols = np.flatnonzero(np.any(rho > _SUPPORT_RTOL * rho.max(), axis=0))
    return rho[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
