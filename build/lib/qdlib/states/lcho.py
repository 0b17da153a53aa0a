"""Hopping t and on-site energies e of a dot array: LCHO basis and Wannier-like orbitals.

Units and operator. In the effective atomic units of :class:`qdlib.material.Material` (lengths
``a_B*``, energies ``Ry*``) the carrier Hamiltonian on the 2DEG plane is ``H = -nabla^2 + V/Ry*``.
Every matrix element here is taken with the *grid* operator of :mod:`qdlib.states.schrodinger` (the
``fd_order`` Laplacian, ``psi = 0`` outside the window) and the grid inner product ``<f|g> = h^2 sum
f g``. LCHO is then a Rayleigh-Ritz approximation of the very operator whose eigenvectors the
``grid`` source uses: LCHO levels are upper bounds of the grid levels that decrease monotonically
with the basis size and converge to them, and both sources share one continuum limit (the O(h^2) or
O(h^4) FD error). Analytic kinetic elements of the Hermite functions would be exact in the continuum
but pair a continuum kinetic energy with a grid-quadrature potential, so ``lcho`` would converge to
a limit O(h^2) (O(h^4)) away from ``grid``.

Steps (paper section III; ``docs/design.md`` section 7):

1. :func:`fit_oscillators`: a 2D harmonic oscillator (centre, two frequencies, principal
   axes) fitted to the bottom of each well.
2. :func:`lcho_basis`: oscillator eigenfunctions ``phi_nm^j`` with ``n + m <= k`` on every
   dot ``j``, sampled on the grid.
3. :func:`lcho_matrices`, :func:`solve_lcho`: ``H`` and ``S`` on the grid and the
   generalised eigenproblem ``H A = E S A`` by canonical orthogonalisation.
4. :func:`dot_hamiltonian`: the Wannier-like construction. Project each dot's ``(0, 0)``
   orbital on the span of the ``N`` lowest eigenvectors (``N`` = number of dots), Loewdin-
   orthonormalise the ``N`` projections into ``w_i``, and take ``h = W^T H W``:
   ``e_i = h_ii``, ``t_ij = h_ij``. ``eig(h)`` equals the ``N`` lowest levels exactly. The
   eigenvectors come from LCHO (``source="lcho"``, the paper's basis) or from the full grid
   Hamiltonian (``source="grid"``, the reference).

:func:`qdlib.hubbard.model.hubbard_parameters` is the public entry point: it fits the wells, calls
:func:`dot_hamiltonian` and adds ``U`` and ``J``.

The paper's own prescription, the ``(0,0)-(0,0)`` elements of ``S^-1/2 H S^-1/2``, does not
converge with the basis for ``k > 0``; it is kept as the diagnostic
:func:`paper_loewdin_elements` only.

References
----------
Puerto Gimenez et al., PRB 75, 075336 (2007) (LCHO);
Burkard, Loss & DiVincenzo, PRB 59, 2070 (1999) (quartic double dot, Hund-Mulliken).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
import scipy.linalg as sla
import xarray as xr
from numpy.typing import ArrayLike

from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.material import Material
from qdlib.states.schrodinger import GridHamiltonian, solve_states

__all__ = [
    "DotHamiltonian",
    "LCHOSolution",
    "Oscillator",
    "WellError",
    "checked_centres",
    "dot_hamiltonian",
    "fit_oscillators",
    "hermite_functions",
    "lcho_basis",
    "lcho_matrices",
    "paper_loewdin_elements",
    "solve_lcho",
]

Source = Literal["lcho", "grid"]

# A projection Gram matrix this ill-conditioned means a dot's (0,0) orbital is (nearly)
# absent from the span of the N lowest states: its Wannier orbital would be noise.
_GRAM_COND_MAX = 1e10
# Monomials dx^i dy^j of the local cubic model of the well bottom.
_CUBIC_POWERS = tuple((i, j) for i in range(4) for j in range(4 - i))


class WellError(ValueError):
    """The potential holds no ``N``-site model of these dots.

    Raised for a missing or merged well, a well at the window edge, or dots whose ground
    orbitals are not (all) among the ``N`` lowest states. A property of the potential, not a
    numerical failure: callers score it as an invalid point (tables record NaN, studies the
    penalty); numerical errors (``LinAlgError``, non-convergence) are never turned into it.

    Attributes
    ----------
    projection_weight
        ``(N,)`` weight of each dot's ``(0, 0)`` orbital in the span of the ``N`` lowest
        states when it was computed, else ``None``.
    """

    def __init__(self, message: str, *, projection_weight: ArrayLike | None = None) -> None:
        super().__init__(message)
        self.projection_weight = (
            None if projection_weight is None else np.asarray(projection_weight, dtype=float)
        )


@dataclass(frozen=True)
class Oscillator:
    """2D harmonic oscillator fitted to the bottom of one well.

    ``V ~ V0 + (1/2) m* (w_u^2 u^2 + w_v^2 v^2)`` with principal coordinates
    ``u = cos(a) (x - x0) + sin(a) (y - y0)``, ``v = -sin(a) (x - x0) + cos(a) (y - y0)``.

    Attributes
    ----------
    x_nm, y_nm
        Centre ``(x0, y0)`` (nm).
    hbar_wu_meV, hbar_wv_meV
        ``hbar w_u``, ``hbar w_v`` (meV), > 0.
    angle_rad
        ``a``: angle of the ``u`` axis from the ``x`` axis, in ``(-pi/4, pi/4]`` for a fit.
    V0_meV
        Well bottom ``V0`` (meV); diagnostic only, the basis does not use it.
    """

    x_nm: float
    y_nm: float
    hbar_wu_meV: float
    hbar_wv_meV: float
    angle_rad: float = 0.0
    V0_meV: float = 0.0

    def __post_init__(self) -> None:
        values = (self.x_nm, self.y_nm, self.hbar_wu_meV, self.hbar_wv_meV, self.angle_rad)
        if not np.all(np.isfinite(values)):
            raise ValueError(f"oscillator parameters must be finite, got {self!r}")
        if not (self.hbar_wu_meV > 0 and self.hbar_wv_meV > 0):
            raise ValueError(f"oscillator frequencies must be > 0, got {self!r}")

    def lengths_nm(self, material: Material) -> tuple[float, float]:
        """Oscillator lengths ``l = sqrt(hbar / (m* w)) = sqrt(2 Ry* / (hbar w)) a_B*`` (nm)."""
        ry, ab = material.rydberg_meV, material.bohr_radius_nm
        return (
            float(np.sqrt(2 * ry / self.hbar_wu_meV) * ab),
            float(np.sqrt(2 * ry / self.hbar_wv_meV) * ab),
        )


@dataclass(frozen=True, eq=False)
class LCHOSolution:
    """Solution of the LCHO generalised eigenproblem ``H A = E S A``.

    Attributes
    ----------
    energies_meV
        ``(n_states,)`` lowest eigenvalues (meV), ascending.
    coefficients
        ``(n_basis, n_states)`` eigenvectors ``A``, ``A^T S A = 1``.
    H_meV, S
        ``(n_basis, n_basis)`` Hamiltonian (meV) and overlap (dimensionless) on the grid.
    basis
        ``(n_basis, ny, nx)`` basis functions on the grid (nm^-1).
    labels
        ``(n_basis, 3)`` integers ``(dot, n, m)`` of each basis function.
    n_dropped
        Near-linearly-dependent combinations dropped by canonical orthogonalisation.
    """

    energies_meV: np.ndarray
    coefficients: np.ndarray
    H_meV: np.ndarray
    S: np.ndarray
    basis: np.ndarray
    labels: np.ndarray
    n_dropped: int

    def ground_index(self, dot: int) -> int:
        """Basis index of the ``(0, 0)`` orbital of ``dot``."""
        hit = np.flatnonzero(
            (self.labels[:, 0] == dot) & (self.labels[:, 1] == 0) & (self.labels[:, 2] == 0)
        )
        if hit.size != 1:
            raise ValueError(f"no (0, 0) orbital for dot {dot!r}")
        return int(hit[0])


@dataclass(frozen=True, eq=False)
class DotHamiltonian:
    """Single-particle Hubbard parameters from Wannier-like orbitals.

    Attributes
    ----------
    h_meV
        ``(N, N)`` ``h = W^T H W`` (meV), symmetric: ``e_i = h_ii``, ``t_ij = h_ij``.
    energies_meV
        ``(N,)`` the ``N`` lowest levels of the source; ``eigvalsh(h_meV)`` equals them.
    orbitals
        ``(N, ny, nx)`` Wannier-like orbitals ``w_i`` on the grid (nm^-1), orthonormal with
        ``h^2 sum w_i w_j = delta_ij``, each with positive overlap with its dot's ``(0, 0)``
        orbital. Input to :mod:`qdlib.hubbard.coulomb` for ``U_i``.
    projection_weight
        ``(N,)`` ``<phi_i|P|phi_i>``: weight of dot ``i``'s ``(0, 0)`` orbital inside the span
        ``P`` of the ``N`` lowest states (1 = fully inside; small values flag a dot whose
        ground orbital is not among the ``N`` lowest states, e.g. strong detuning).
    x_nm, y_nm
        Grid coordinates (nm).
    source
        ``"lcho"`` or ``"grid"``.
    """

    h_meV: np.ndarray
    energies_meV: np.ndarray
    orbitals: np.ndarray
    projection_weight: np.ndarray
    x_nm: np.ndarray
    y_nm: np.ndarray
    source: str

    @property
    def e_meV(self) -> np.ndarray:
        """``(N,)`` on-site energies ``e_i = h_ii`` (meV)."""
        return np.diag(self.h_meV).copy()

    @property
    def t_meV(self) -> np.ndarray:
        """``(N, N)`` hoppings ``t_ij = h_ij`` for ``i != j`` (meV), zero diagonal."""
        return self.h_meV - np.diag(np.diag(self.h_meV))


def fit_oscillators(
    potential: xr.DataArray,
    centres_nm: Sequence[Sequence[float]] | np.ndarray,
    *,
    material: Material,
    search_radius_nm: float = 50.0,
    fit_half_width: int = 2,
) -> tuple[Oscillator, ...]:
    """Fit a 2D harmonic oscillator to the bottom of the well near each centre.

    The well of a dot is the local minimum of ``V`` reached by steepest descent over the 8
    neighbours from the node nearest the guess, i.e. the basin the guess lies in; it must
    be an interior node within ``search_radius_nm`` of the guess. (Unlike "the lowest
    minimum within a radius", the basin keeps two close, equally deep dots apart.)

    On the ``(2 p + 1)^2`` nodes around the minimum (``p = fit_half_width``) the cubic
    ``V ~ sum_{i+j<=3} c_ij dx^i dy^j`` is fitted by least squares; Newton's method finds its
    minimum (the sub-grid centre), and its Hessian ``K`` there (meV nm^-2) gives the
    principal axes and ``hbar w = sqrt(hbar^2 k / m*) = sqrt(2 Ry* a_B*^2 k)`` for each
    eigenvalue ``k`` of ``K``.

    Why this fit: least squares over a few cells averages out solver noise that a 3-point
    second difference would amplify, yet stays at the well bottom, which is what the
    oscillator basis and the Hund-Mulliken limit refer to. The cubic terms matter: a plain
    paraboloid absorbs the odd anharmonicity of an asymmetric well (``d^3V != 0``) into its
    linear terms and moves the centre by ``<d^4>/<d^2> d^3V / (2 d^2V)`` (0.3 % of ``a`` in
    the quartic double well at ``h = l/10``), and its Hessian is that of the node, not of the
    minimum. What remains is the quartic bias of ``w``, ``O((p h / L)^2)`` with ``L`` the
    anharmonic length (0.1 % for the quartic double well at ``p h = 0.2 l``).

    Parameters
    ----------
    potential
        Potential energy ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
    centres_nm
        ``(N, 2)`` guesses ``(x, y)`` of the dot centres (nm).
    material
        Gives ``m*`` through ``Ry*`` and ``a_B*``.
    search_radius_nm
        How far from a guess its minimum may lie (nm).
    fit_half_width
        ``p`` (nodes), >= 2 (the cubic has 10 coefficients).

    Returns
    -------
    tuple of Oscillator
        One per centre, in the given order.

    Raises
    ------
    WellError
        No local minimum within ``search_radius_nm`` of a centre; a minimum closer than ``p``
        nodes to the window edge; a fitted model without a minimum inside the fit window; two
        centres sharing one minimum (wells merged).
    ValueError
        NaN in ``V``, or a bad argument.
    """
    centres = checked_centres(centres_nm)
    if not search_radius_nm > 0:
        raise ValueError(f"search_radius_nm must be > 0, got {search_radius_nm!r}")
    p = int(fit_half_width)
    if p < 2 or p != fit_half_width:
        raise ValueError(f"fit_half_width must be an integer >= 2, got {fit_half_width!r}")
    h = grid_spacing_nm(potential)
    V = potential.transpose("y", "x").values.astype(float)
    x = np.asarray(potential.coords["x"].values, dtype=float)
    y = np.asarray(potential.coords["y"].values, dtype=float)
    if min(V.shape) < 2 * p + 3:
        raise ValueError(f"potential of shape {V.shape} too small for fit_half_width={p}")

    # Design matrix of the local cubic model on the (2p+1)^2 stencil, in units of h.
    d = np.arange(-p, p + 1, dtype=float)
    DY, DX = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
    design = np.column_stack([DX**i * DY**j for i, j in _CUBIC_POWERS])

    nodes: list[tuple[int, int]] = []
    oscillators = []
    for cx, cy in centres:
        iy, ix = _descend(V, int(np.argmin(np.abs(y - cy))), int(np.argmin(np.abs(x - cx))))
        on_edge = iy in (0, V.shape[0] - 1) or ix in (0, V.shape[1] - 1)
        if on_edge or np.hypot(x[ix] - cx, y[iy] - cy) > search_radius_nm:
            raise WellError(
                f"no local minimum of the potential within {search_radius_nm} nm of the centre "
                f"({cx}, {cy}) nm: the descent from it ends at ({x[ix]}, {y[iy]}) nm"
                + (", on the window edge" if on_edge else "")
            )
        if (iy, ix) in nodes:
            raise WellError(
                f"wells merged: centres {centres[nodes.index((iy, ix))].tolist()} and "
                f"[{cx}, {cy}] nm share the minimum at ({x[ix]}, {y[iy]}) nm"
            )
        if not (p <= iy < V.shape[0] - p and p <= ix < V.shape[1] - p):
            raise WellError(
                f"minimum near ({cx}, {cy}) nm at ({x[ix]}, {y[iy]}) nm is within "
                f"{p} nodes of the window edge"
            )
        nodes.append((int(iy), int(ix)))
        patch = V[iy - p : iy + p + 1, ix - p : ix + p + 1].ravel()
        coef = np.linalg.lstsq(design, patch, rcond=None)[0]
        shift, V0, K = _cubic_minimum(coef, p)
        k, axes = np.linalg.eigh(K)  # meV per h^2
        if shift is None or not k[0] > 0:
            raise WellError(
                f"the well near ({cx}, {cy}) nm is not a minimum: no stationary point of the "
                f"fitted model with positive curvature inside the fit window"
            )
        # u is the principal axis closer to x, so (hbar_wu, hbar_wv) ~ (along x, along y).
        if abs(axes[0, 0]) < abs(axes[0, 1]):
            k, axes = k[::-1], axes[:, ::-1]
        u = axes[:, 0] * np.sign(axes[0, 0])
        hbar_w = np.sqrt(2 * material.rydberg_meV * material.bohr_radius_nm**2 * k) / h
        oscillators.append(
            Oscillator(
                x_nm=float(x[ix] + shift[0] * h),
                y_nm=float(y[iy] + shift[1] * h),
                hbar_wu_meV=float(hbar_w[0]),
                hbar_wv_meV=float(hbar_w[1]),
                angle_rad=float(np.arctan2(u[1], u[0])),
                V0_meV=V0,
            )
        )
    return tuple(oscillators)


def hermite_functions(n_max: int, xi: ArrayLike) -> np.ndarray:
    """Normalised Hermite functions ``psi_n(xi) = H_n(xi) e^{-xi^2/2} / sqrt(2^n n! sqrt(pi))``.

    By the stable recurrence ``psi_{n+1} = sqrt(2/(n+1)) xi psi_n - sqrt(n/(n+1)) psi_{n-1}``.

    Parameters
    ----------
    n_max
        Highest order, >= 0.
    xi
        Dimensionless coordinate ``u / l``, any shape.

    Returns
    -------
    numpy.ndarray
        ``(n_max + 1, *xi.shape)``; ``int psi_n psi_m dxi = delta_nm``.
    """
    if n_max < 0:
        raise ValueError(f"n_max must be >= 0, got {n_max!r}")
    xi = np.asarray(xi, dtype=float)
    out = np.empty((n_max + 1, *xi.shape))
    out[0] = np.pi**-0.25 * np.exp(-0.5 * xi**2)
    if n_max >= 1:
        out[1] = np.sqrt(2.0) * xi * out[0]
    for n in range(1, n_max):
        out[n + 1] = np.sqrt(2 / (n + 1)) * xi * out[n] - np.sqrt(n / (n + 1)) * out[n - 1]
    return out


def lcho_basis(
    oscillators: Sequence[Oscillator],
    x_nm: ArrayLike,
    y_nm: ArrayLike,
    *,
    n_shell: int,
    material: Material,
) -> tuple[np.ndarray, np.ndarray]:
    """Oscillator eigenfunctions of every dot up to shell ``n_shell``, sampled on the grid.

    ``phi_nm^j(x, y) = psi_n(u / l_u) psi_m(v / l_v) / sqrt(l_u l_v)`` with ``(u, v)`` the
    principal coordinates of oscillator ``j`` and ``n + m <= n_shell``, i.e.
    ``(k + 1)(k + 2)/2`` functions a dot for ``k = n_shell``.

    Parameters
    ----------
    oscillators
        One per dot.
    x_nm, y_nm
        ``(nx,)`` and ``(ny,)`` grid coordinates (nm).
    n_shell
        Highest shell ``k`` >= 0.
    material
        Converts frequencies to lengths.

    Returns
    -------
    basis
        ``(n_basis, ny, nx)`` in nm^-1 (continuum-normalised; on the grid the norm is 1 up
        to truncation by the window).
    labels
        ``(n_basis, 3)`` integers ``(dot, n, m)``; dot by dot, shell by shell.
    """
    if n_shell < 0 or int(n_shell) != n_shell:
        raise ValueError(f"n_shell must be an integer >= 0, got {n_shell!r}")
    if len(oscillators) < 1:
        raise ValueError("need at least one oscillator")
    X, Y = np.meshgrid(np.asarray(x_nm, dtype=float), np.asarray(y_nm, dtype=float))
    functions, labels = [], []
    for j, osc in enumerate(oscillators):
        lu, lv = osc.lengths_nm(material)
        cos, sin = np.cos(osc.angle_rad), np.sin(osc.angle_rad)
        u = cos * (X - osc.x_nm) + sin * (Y - osc.y_nm)
        v = -sin * (X - osc.x_nm) + cos * (Y - osc.y_nm)
        hu = hermite_functions(n_shell, u / lu)
        hv = hermite_functions(n_shell, v / lv)
        for k in range(n_shell + 1):
            for n in range(k + 1):
                functions.append(hu[n] * hv[k - n] / np.sqrt(lu * lv))
                labels.append((j, n, k - n))
    return np.asarray(functions), np.asarray(labels, dtype=int)


def lcho_matrices(
    potential: xr.DataArray, basis: np.ndarray, *, material: Material, fd_order: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """``H_ab = h^2 sum phi_a (H_grid phi_b)`` (meV) and ``S_ab = h^2 sum phi_a phi_b``.

    ``H_grid = -nabla^2 + V/Ry*`` is the ``fd_order`` operator of
    :class:`qdlib.states.schrodinger.GridHamiltonian` (Dirichlet outside the window), the one the
    ``grid`` source diagonalises.

    Parameters
    ----------
    potential
        ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
    basis
        ``(n_basis, ny, nx)`` functions on that grid (nm^-1).
    material
        Units.
    fd_order
        Laplacian stencil, 2 or 4.

    Returns
    -------
    H_meV, S
        ``(n_basis, n_basis)`` symmetric matrices.
    """
    h = grid_spacing_nm(potential)
    V = potential.transpose("y", "x").values
    if basis.ndim != 3 or basis.shape[1:] != V.shape:
        raise ValueError(f"basis of shape {basis.shape} does not match the grid {V.shape}")
    flat = basis.reshape(basis.shape[0], -1)
    ham = _grid_hamiltonian(V.shape, h, material, int(fd_order)).matrix(V)
    H = (flat @ (ham @ flat.T)) * (h * h * material.rydberg_meV)
    S = (flat @ flat.T) * (h * h)
    # Symmetric up to rounding; make it exact so eigh sees the matrix it is promised.
    return 0.5 * (H + H.T), 0.5 * (S + S.T)


def solve_lcho(
    potential: xr.DataArray,
    oscillators: Sequence[Oscillator],
    *,
    material: Material,
    n_shell: int,
    n_states: int | None = None,
    s_rtol: float = 1e-8,
    fd_order: int = 2,
) -> LCHOSolution:
    """LCHO levels: the generalised eigenproblem ``H A = E S A`` in the oscillator basis.

    Canonical orthogonalisation guards against a near-singular ``S`` (close dots, high
    shells): with ``S = U s U^T``, the eigenvectors with ``s > s_rtol max(s)`` give
    ``X = U s^-1/2``, and ``X^T H X`` is diagonalised in that well-conditioned subspace.
    Directions dropped are (numerically) spanned by the others, while keeping them would
    amplify rounding in ``H`` by ``1/s``.

    Parameters
    ----------
    potential
        ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
    oscillators
        One per dot (from :func:`fit_oscillators`, or given).
    material
        Units.
    n_shell
        Highest oscillator shell ``k`` of the basis.
    n_states
        How many of the lowest states to keep; all by default.
    s_rtol
        Relative threshold on the eigenvalues of ``S``.
    fd_order
        Laplacian stencil of the grid operator, 2 or 4.

    Returns
    -------
    LCHOSolution
    """
    if not 0 < s_rtol < 1:
        raise ValueError(f"s_rtol must be in (0, 1), got {s_rtol!r}")
    x = np.asarray(potential.coords["x"].values, dtype=float)
    y = np.asarray(potential.coords["y"].values, dtype=float)
    basis, labels = lcho_basis(oscillators, x, y, n_shell=n_shell, material=material)
    H, S = lcho_matrices(potential, basis, material=material, fd_order=fd_order)
    s, U = np.linalg.eigh(S)
    keep = s > s_rtol * s[-1]
    n_keep = int(keep.sum())
    n_states = n_keep if n_states is None else int(n_states)
    if not 1 <= n_states <= n_keep:
        raise ValueError(f"n_states must be in [1, {n_keep}], got {n_states!r}")
    Xc = U[:, keep] / np.sqrt(s[keep])
    E, Yc = sla.eigh(Xc.T @ H @ Xc, subset_by_index=(0, n_states - 1))
    return LCHOSolution(
        energies_meV=E,
        coefficients=Xc @ Yc,
        H_meV=H,
        S=S,
        basis=basis,
        labels=labels,
        n_dropped=int(s.size - n_keep),
    )


def dot_hamiltonian(
    potential: xr.DataArray,
    oscillators: Sequence[Oscillator],
    *,
    material: Material,
    source: Source = "lcho",
    n_shell: int = 4,
    s_rtol: float = 1e-8,
    fd_order: int = 2,
) -> DotHamiltonian:
    """``e_i`` and ``t_ij`` from Wannier-like orbitals of the ``N`` lowest states.

    With ``psi_k`` the ``N`` lowest eigenstates (``N = len(oscillators)``), ``E_k`` their
    levels and ``phi_i`` the ``(0, 0)`` oscillator orbital of dot ``i``:

    .. math::

        B_{ki} = \\langle \\psi_k | \\phi_i \\rangle, \\quad
        C = B (B^T B)^{-1/2}, \\quad w_i = \\sum_k \\psi_k C_{ki}, \\quad
        h = C^T \\mathrm{diag}(E) C,

    i.e. the projections ``P phi_i`` Loewdin-orthonormalised (the orthonormal set closest to
    them), and ``h`` the Hamiltonian in that basis of the span: ``e_i = h_ii``,
    ``t_ij = h_ij``. ``C`` is orthogonal, so ``eig(h) = {E_k}`` exactly.

    Parameters
    ----------
    potential
        ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
    oscillators
        One per dot, in site order.
    material
        Units.
    source
        ``"lcho"``: ``psi_k`` from :func:`solve_lcho` with shells up to ``n_shell``;
        ``"grid"``: from the full grid Hamiltonian (:func:`qdlib.states.schrodinger.solve_states`),
        the reference.
    n_shell
        LCHO basis size (``"lcho"``); the ``phi_i`` are always the ``(0, 0)`` orbitals.
    s_rtol
        Canonical-orthogonalisation threshold (``"lcho"``).
    fd_order
        Laplacian stencil of the grid operator (both sources), 2 or 4.

    Returns
    -------
    DotHamiltonian

    Raises
    ------
    WellError
        Projections so nearly dependent that a dot's ground orbital is missing from the span
        of the ``N`` lowest states.
    ValueError
        An unknown source.
    """
    n = len(oscillators)
    x = np.asarray(potential.coords["x"].values, dtype=float)
    y = np.asarray(potential.coords["y"].values, dtype=float)
    h = grid_spacing_nm(potential)
    if source == "lcho":
        sol = solve_lcho(
            potential,
            oscillators,
            material=material,
            n_shell=n_shell,
            n_states=n,
            s_rtol=s_rtol,
            fd_order=fd_order,
        )
        ground = [sol.ground_index(j) for j in range(n)]
        B = sol.coefficients.T @ sol.S[:, ground]
        states = np.tensordot(sol.coefficients.T, sol.basis, axes=1)
        energies = sol.energies_meV
    elif source == "grid":
        res = solve_states(potential, material=material, n_states=n, fd_order=fd_order)
        states = np.asarray(res.states)
        energies = np.asarray(res.energies_meV)
        phi, _ = lcho_basis(oscillators, x, y, n_shell=0, material=material)
        B = states.reshape(n, -1) @ phi.reshape(n, -1).T * (h * h)
    else:
        raise ValueError(f"source must be 'lcho' or 'grid', got {source!r}")
    C = _loewdin(B)
    hm = C.T @ (energies[:, None] * C)
    return DotHamiltonian(
        h_meV=0.5 * (hm + hm.T),
        energies_meV=np.asarray(energies, dtype=float),
        orbitals=np.tensordot(C.T, states, axes=1),
        projection_weight=np.einsum("ki,ki->i", B, B),
        x_nm=x,
        y_nm=y,
        source=source,
    )


def paper_loewdin_elements(solution: LCHOSolution) -> np.ndarray:
    """Diagnostic only: ``(S^-1/2 H S^-1/2)`` between the dots' ``(0, 0)`` orbitals (meV).

    The paper's prescription for ``e`` and ``t``. For ``n_shell = 0`` it coincides with
    :func:`dot_hamiltonian` (Hund-Mulliken); for ``n_shell > 0`` the symmetric
    orthogonalisation mixes each ``(0, 0)`` orbital with the growing set of excited orbitals
    and the element does not converge with the basis (it grows and changes sign). Needs a
    non-singular ``S``.

    Returns
    -------
    numpy.ndarray
        ``(N, N)``: diagonal ``e_i``, off-diagonal ``t_ij`` in the paper's sense.
    """
    s, U = np.linalg.eigh(solution.S)
    if not s[0] > 1e-12 * s[-1]:
        raise ValueError(f"S is singular to working precision (eigenvalues down to {s[0]:.3g})")
    root = (U / np.sqrt(s)) @ U.T
    Ht = root @ solution.H_meV @ root
    n = int(solution.labels[:, 0].max()) + 1
    ground = [solution.ground_index(j) for j in range(n)]
    return Ht[np.ix_(ground, ground)]


@lru_cache(maxsize=8)
def _grid_hamiltonian(
    shape: tuple[int, int], h: float, material: Material, fd_order: int
) -> GridHamiltonian:
    # Building the kinetic operator costs more than the whole LCHO algebra; a study reuses
    # one window, so build it once per (window, spacing, material, stencil).
    return GridHamiltonian(shape, h, material=material, fd_order=fd_order)


def _descend(V: np.ndarray, iy: int, ix: int) -> tuple[int, int]:
    """Steepest descent over the 8 neighbours from node ``(iy, ix)`` to a local minimum."""
    while True:
        y0, x0 = max(iy - 1, 0), max(ix - 1, 0)
        block = V[y0 : iy + 2, x0 : ix + 2]
        by, bx = np.unravel_index(int(np.argmin(block)), block.shape)
        if not block[by, bx] < V[iy, ix]:
            return iy, ix
        iy, ix = y0 + int(by), x0 + int(bx)


def _cubic_minimum(coef: np.ndarray, p: int) -> tuple[np.ndarray | None, float, np.ndarray]:
    """Stationary point of ``f = sum coef_ij dx^i dy^j`` near 0 by Newton's method.

    Returns the point (units of h; None if Newton leaves the ``p``-window, meets a singular
    Hessian or does not converge), ``f`` there, and the Hessian there (units of h^-2).
    """
    terms = tuple(zip(_CUBIC_POWERS, coef, strict=True))

    def derivative(point: np.ndarray, ax: int, ay: int) -> float:
        """``d^(ax+ay) f / dx^ax dy^ay`` at ``point``."""
        return float(
            sum(
                c
                * math.perm(i, ax)
                * math.perm(j, ay)
                * point[0] ** (i - ax)
                * point[1] ** (j - ay)
                for (i, j), c in terms
                if i >= ax and j >= ay
            )
        )

    def hessian(point: np.ndarray) -> np.ndarray:
        hxy = derivative(point, 1, 1)
        return np.array([[derivative(point, 2, 0), hxy], [hxy, derivative(point, 0, 2)]])

    point = np.zeros(2)
    for _ in range(20):
        H = hessian(point)
        if not abs(np.linalg.det(H)) > 0:
            break
        step = np.linalg.solve(H, [derivative(point, 1, 0), derivative(point, 0, 1)])
        point = point - step
        if np.max(np.abs(point)) > p:
            break
        if np.max(np.abs(step)) < 1e-12:
            return point, derivative(point, 0, 0), hessian(point)
    return None, np.nan, hessian(point)


def _loewdin(B: np.ndarray) -> np.ndarray:
    """``B (B^T B)^-1/2``: the orthonormal columns closest to ``B`` (least squares)."""
    g, V = np.linalg.eigh(B.T @ B)
    if not g[0] > g[-1] / _GRAM_COND_MAX:
        raise WellError(
            "the dots' (0, 0) orbitals are linearly dependent within the span of the N lowest "
            f"states (Gram eigenvalues {g.tolist()}): a dot's ground state is missing from it",
            projection_weight=np.einsum("ki,ki->i", B, B),
        )
    return B @ ((V / np.sqrt(g)) @ V.T)


def checked_centres(centres_nm: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """``centres_nm`` as an ``(N, 2)`` float array of finite ``(x, y)`` (nm), ``N >= 1``, or a
    ``ValueError``."""
    c = np.asarray(centres_nm, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1:
        raise ValueError(f"centres_nm must have shape (N, 2), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"centres_nm must be finite, got {c.tolist()}")
    return c
