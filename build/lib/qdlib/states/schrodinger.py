"""Single-particle states of a carrier on the 2DEG plane.

The problem, in the effective atomic units of :class:`qdlib.material.Material`
(lengths in ``a_B*``, energies in ``Ry*``), is

.. math::  \\left[-\\nabla^2 + V(x, y) / \\mathrm{Ry}^*\\right] \\psi = E \\psi

on the nodes of a uniform grid (spacing ``h`` equal in ``x`` and ``y``), with a central
finite-difference Laplacian and ``psi = 0`` on the nodes just outside the window (Dirichlet).
The window is the whole potential given; :func:`crop_window` cuts one around the dots.

Two stencils (``fd_order``), per axis

.. math::

    -\\partial_x^2 \\psi_i \\approx \\frac{-\\psi_{i-1} + 2\\psi_i - \\psi_{i+1}}{h^2}
    \\quad (O(h^2)), \\qquad
    \\frac{\\psi_{i-2} - 16\\psi_{i-1} + 30\\psi_i - 16\\psi_{i+1} + \\psi_{i+2}}{12 h^2}
    \\quad (O(h^4)).

Both are symmetric and positive definite with the Dirichlet truncation (the fourth-order
symbol ``(15 - 16 cos kh + cos 2kh) / 6h^2 = (1 - cos kh)(7 - cos kh) / 3h^2 >= 0``), so
every property below holds for both; the fourth-order one doubles the bandwidth. Its rows
next to the window edge take ``psi = 0`` two nodes out, not an odd reflection, so the O(h^4)
order assumes states negligible at the edge (the windows reach 120 nm beyond the dots).

The lowest states come from shift-invert Lanczos (ARPACK through
:func:`scipy.sparse.linalg.eigsh`) with the shift ``sigma = min V``. Because ``-nabla^2``
with Dirichlet edges is positive definite, ``H - sigma`` is positive definite for any
``sigma <= min V``, so the shifted operator has a banded Cholesky factor (bandwidth the
shorter side of the window, twice that for ``fd_order=4``) and every eigenvalue lies above
``sigma``: the eigenvalues nearest the shift are the lowest ones.

Speed: one factorisation and ~60 banded solves per call, ~12 ms for 6 states on a
69 x 49 window with one BLAS thread. The banded LAPACK and ARPACK kernels are too small to
gain from threads and lose badly to OpenBLAS threading overhead (2-5x slower measured on
2 cores), so run many samples in parallel processes with ``OMP_NUM_THREADS=1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import xarray as xr
from scipy.sparse.linalg import LinearOperator, eigsh

from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.material import Material

__all__ = [
    "EIGSH_TOL",
    "GridHamiltonian",
    "SchrodingerResult",
    "crop_window",
    "solve_states",
]

EIGSH_TOL = 1e-12
"""Default ARPACK tolerance: relative accuracy of the Ritz values of ``(H - sigma)^-1``.

ARPACK stops when the Ritz estimate ``||(H - sigma)^-1 x - theta x|| <= tol |theta|`` with
``theta = 1 / (E - sigma)``. For a symmetric operator that bounds the relative error of
``theta``, hence of ``E - sigma``, by ``tol``: with ``E - sigma`` of tens of meV the levels
are good to ~1e-11 meV, and the returned Rayleigh quotients are better still. Tunnel
splittings down to 1e-6 meV are resolved with orders of magnitude to spare (measured: a
9e-7 meV splitting agrees with a dense solve to 1e-10 meV; residuals ~1e-12 meV on a
69 x 49 window), at ~2 more Lanczos steps than ``tol = 1e-10``.
"""

FD_ORDERS = (2, 4)
"""Accuracy orders of the Laplacian stencils (module docstring)."""
# Second-difference weights at offsets 0, 1, 2 of each order (in units of 1/h^2).
_STENCILS = {2: (2.0, -1.0), 4: (30.0 / 12, -16.0 / 12, 1.0 / 12)}

_DEFAULT_MATERIAL = Material()  # frozen, so one shared default instance is safe


@dataclass(frozen=True, eq=False)
class SchrodingerResult:
    """Lowest single-particle states on a window of the 2DEG plane.

    Attributes
    ----------
    energies_meV
        ``(n,)`` eigenvalues in meV, ascending.
    states
        ``(n, ny, nx)`` real eigenfunctions in nm^-1, orthonormal on the grid:
        ``sum(states[i] * states[j]) * h**2 = delta_ij`` with ``h`` in nm. The sign of each
        state is fixed by making its largest-magnitude node value positive.
    x_nm, y_nm
        ``(nx,)`` and ``(ny,)`` node coordinates in nm.
    residual_meV
        ``(n,)`` residual norms ``||H psi - E psi||`` (``psi`` of unit 2-norm over nodes) in
        meV. For a symmetric ``H`` an exact eigenvalue lies within this of each ``E``.
    """

    energies_meV: np.ndarray
    states: np.ndarray
    x_nm: np.ndarray
    y_nm: np.ndarray
    residual_meV: np.ndarray

    @property
    def spacing_nm(self) -> float:
        """Grid spacing ``h`` in nm."""
        return float(self.x_nm[1] - self.x_nm[0])


class GridHamiltonian:
    """``H = -nabla^2 + V / Ry*`` on a fixed window, reusable for many potentials.

    The kinetic operator (the ``fd_order`` Laplacian, Dirichlet ``psi = 0`` outside the
    window) is built once, as CSR and in LAPACK upper banded storage; a new potential only
    changes the diagonal.

    Parameters
    ----------
    shape
        ``(ny, nx)``: nodes along ``y`` and ``x``, each >= 2.
    spacing_nm
        Node spacing ``h`` in nm (the same along ``x`` and ``y``), > 0.
    material
        Sets the units ``a_B*`` and ``Ry*``.
    fd_order
        2 (5-point) or 4 (9-point cross) Laplacian, see the module docstring.

    Notes
    -----
    Nodes are flattened row-major (``index = iy * nx + ix``), matching ``V.ravel()`` for a
    ``(ny, nx)`` array. The banded factorisation flattens along the shorter side instead, so
    its bandwidth is ``fd_order / 2 * min(nx, ny)``.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        spacing_nm: float,
        *,
        material: Material = _DEFAULT_MATERIAL,
        fd_order: int = 2,
    ) -> None:
        ny, nx = (int(n) for n in shape)
        if ny < 2 or nx < 2:
            raise ValueError(f"shape needs >= 2 nodes along each axis, got {tuple(shape)!r}")
        if not spacing_nm > 0:
            raise ValueError(f"spacing_nm must be > 0, got {spacing_nm!r}")
        if fd_order not in FD_ORDERS:
            raise ValueError(f"fd_order must be one of {FD_ORDERS}, got {fd_order!r}")
        self.shape = (ny, nx)
        self.fd_order = int(fd_order)
        self.spacing_nm = float(spacing_nm)
        self.material = material
        inv_h2 = (material.bohr_radius_nm / self.spacing_nm) ** 2  # 1/h^2 in a_B*^-2

        self.kinetic = _laplacian_csr(ny, nx, inv_h2, self.fd_order)
        self._diag_index = _diagonal_positions(self.kinetic)

        # Band along the longer axis, so the bandwidth is the shorter side.
        self._transpose = nx > ny
        n_fast = min(nx, ny)
        self._band = _upper_band(
            _laplacian_csr(max(nx, ny), n_fast, inv_h2, self.fd_order),
            self.fd_order // 2 * n_fast,
        )

        # A fixed, generic Lanczos start vector: reproducible, and (unlike a constant
        # vector) not orthogonal to states that are odd under a symmetry of the potential.
        self._v0 = np.random.default_rng(0).standard_normal(nx * ny)

    @property
    def size(self) -> int:
        """Number of unknowns ``nx * ny``."""
        return self.shape[0] * self.shape[1]

    def matrix(self, V_meV: np.ndarray) -> sp.csr_array:
        """``H`` in units of ``Ry*`` as CSR for the ``(ny, nx)`` potential ``V_meV`` (meV)."""
        return self._matrix(self._reduced_potential(V_meV))

    def _matrix(self, v: np.ndarray) -> sp.csr_array:
        data = self.kinetic.data.copy()
        data[self._diag_index] += v
        return sp.csr_array(
            (data, self.kinetic.indices, self.kinetic.indptr), shape=self.kinetic.shape
        )

    def lowest(
        self, V_meV: np.ndarray, n_states: int, *, tol: float = EIGSH_TOL
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lowest ``n_states`` eigenpairs of ``H`` for the potential ``V_meV``.

        Parameters
        ----------
        V_meV
            ``(ny, nx)`` potential energy in meV, finite.
        n_states
            How many states, ``1 <= n_states < nx * ny``.
        tol
            ARPACK tolerance (see :data:`EIGSH_TOL`), >= 0; 0 means machine precision.

        Returns
        -------
        energies_meV
            ``(n_states,)`` ascending, meV; Rayleigh quotients of the returned vectors.
        vectors
            ``(n_states, ny, nx)``, unit 2-norm over nodes (dimensionless).
        residual_meV
            ``(n_states,)`` ``||H v - E v||`` in meV.
        """
        if not 1 <= n_states < self.size:
            raise ValueError(f"n_states must be in [1, {self.size - 1}], got {n_states!r}")
        if not tol >= 0:
            raise ValueError(f"tol must be >= 0, got {tol!r}")
        v = self._reduced_potential(V_meV)
        H = self._matrix(v)
        sigma = float(v.min())
        op = self._shift_inverse(v, sigma)
        _, vecs = eigsh(H, k=n_states, sigma=sigma, which="LM", OPinv=op, v0=self._v0, tol=tol)

        Hv = H @ vecs
        energies = np.einsum("ij,ij->j", vecs, Hv)
        residual = np.linalg.norm(Hv - vecs * energies, axis=0)
        order = np.argsort(energies)
        vecs = vecs[:, order]
        peak = np.argmax(np.abs(vecs), axis=0)
        vecs = vecs * np.sign(vecs[peak, np.arange(n_states)])

        ry = self.material.rydberg_meV
        return energies[order] * ry, vecs.T.reshape(n_states, *self.shape), residual[order] * ry

    def _reduced_potential(self, V_meV: np.ndarray) -> np.ndarray:
        V = np.asarray(V_meV, dtype=float)
        if V.shape != self.shape:
            raise ValueError(f"potential shape {V.shape} does not match the grid {self.shape}")
        if not np.all(np.isfinite(V)):
            raise ValueError("potential contains NaN or inf")
        return V.ravel() / self.material.rydberg_meV

    def _shift_inverse(self, v: np.ndarray, sigma: float) -> LinearOperator:
        """``(H - sigma)^-1`` by a banded Cholesky factor, on row-major flattened vectors."""
        ny, nx = self.shape
        ab = self._band.copy()
        v_band = v.reshape(ny, nx).T.ravel() if self._transpose else v
        ab[-1] += v_band - sigma
        factor = sla.cholesky_banded(ab, lower=False, check_finite=False)

        def solve(b: np.ndarray) -> np.ndarray:
            b = np.ravel(b)
            if not self._transpose:
                return sla.cho_solve_banded((factor, False), b, check_finite=False)
            x = sla.cho_solve_banded(
                (factor, False), b.reshape(ny, nx).T.ravel(), check_finite=False
            )
            return x.reshape(nx, ny).T.ravel()

        return LinearOperator((self.size, self.size), matvec=solve, dtype=float)


def _laplacian_1d(n: int, inv_h2: float, fd_order: int) -> sp.csr_array:
    weights = _STENCILS[fd_order]
    diagonals = [
        np.full(n - abs(k), weights[abs(k)] * inv_h2) for k in range(1 - len(weights), len(weights))
    ]
    return sp.diags_array(
        diagonals, offsets=list(range(1 - len(weights), len(weights))), format="csr"
    )


def _laplacian_csr(ny: int, nx: int, inv_h2: float, fd_order: int) -> sp.csr_array:
    """``-nabla^2`` (Dirichlet) for row-major ``(ny, nx)`` nodes, sorted indices."""
    T = sp.kron(sp.eye_array(ny), _laplacian_1d(nx, inv_h2, fd_order)) + sp.kron(
        _laplacian_1d(ny, inv_h2, fd_order), sp.eye_array(nx)
    )
    T = sp.csr_array(T)
    T.sum_duplicates()
    T.sort_indices()
    return T


def _diagonal_positions(A: sp.csr_array) -> np.ndarray:
    """Positions in ``A.data`` of the diagonal entries (all present), in row order."""
    rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    pos = np.flatnonzero(A.indices == rows)
    if pos.size != A.shape[0]:
        raise ValueError("matrix has structurally missing diagonal entries")
    return pos


def _upper_band(A: sp.csr_array, bandwidth: int) -> np.ndarray:
    """Symmetric ``A`` in LAPACK upper banded storage ``ab[b + i - j, j] = A[i, j]``."""
    coo = A.tocoo()
    upper = coo.row <= coo.col
    ab = np.zeros((bandwidth + 1, A.shape[0]))
    ab[bandwidth + coo.row[upper] - coo.col[upper], coo.col[upper]] = coo.data[upper]
    return ab


@lru_cache(maxsize=16)
def _cached_hamiltonian(
    shape: tuple[int, int], spacing_nm: float, material: Material, fd_order: int
) -> GridHamiltonian:
    return GridHamiltonian(shape, spacing_nm, material=material, fd_order=fd_order)


def solve_states(
    potential: xr.DataArray,
    *,
    material: Material = _DEFAULT_MATERIAL,
    n_states: int = 6,
    tol: float = EIGSH_TOL,
    fd_order: int = 2,
) -> SchrodingerResult:
    """Lowest ``n_states`` single-particle states of ``-nabla^2 + V / Ry*`` on the window.

    Parameters
    ----------
    potential
        Carrier potential energy ``V`` in meV, dims ``("y", "x")`` (either order; it is
        transposed), 1D coordinates ``y``, ``x`` in nm, uniform with the same spacing ``h``.
        The window is the whole array: ``psi = 0`` on the nodes just outside it.
    material
        Effective mass and permittivity fixing ``a_B*`` and ``Ry*``.
    n_states
        Number of states, ``1 <= n_states < nx * ny``.
    tol
        ARPACK tolerance, see :data:`EIGSH_TOL`.
    fd_order
        Laplacian stencil, 2 or 4 (module docstring).

    Returns
    -------
    SchrodingerResult
        Energies in meV and states in nm^-1 with ``sum |psi|^2 h^2 = 1``.

    Raises
    ------
    ValueError
        For a malformed potential (see :func:`grid_spacing_nm`) or ``n_states``.
    scipy.sparse.linalg.ArpackNoConvergence
        If Lanczos does not converge to ``tol``.

    Notes
    -----
    5-point finite differences lower the levels by ``O(h^2)``: for a 2D oscillator
    ``hbar w (h / l)^2 / 32 [(2 nx^2 + 2 nx + 1) + (2 ny^2 + 2 ny + 1)]`` for level ``(nx, ny)``,
    ``l`` the oscillator length; ``fd_order=4`` makes the error ``O(h^4)``. The kinetic operator for
    a window shape, spacing and material is cached, so repeated calls on one window only
    refactorise.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> x = np.arange(-100.0, 100.1, 4.0)
    >>> V = xr.DataArray(0.01 * (x[:, None] ** 2 + x[None, :] ** 2), dims=("y", "x"),
    ...                  coords={"y": x, "x": x})
    >>> res = solve_states(V, n_states=3)
    >>> res.states.shape
    (3, 51, 51)
    """
    h = grid_spacing_nm(potential)
    V = potential.transpose("y", "x")
    ham = _cached_hamiltonian(V.shape, h, material, int(fd_order))
    energies, vectors, residual = ham.lowest(V.values, n_states, tol=tol)
    return SchrodingerResult(
        energies_meV=_frozen(energies),
        states=_frozen(vectors / h),
        x_nm=_frozen(np.asarray(V.coords["x"].values, dtype=float)),
        y_nm=_frozen(np.asarray(V.coords["y"].values, dtype=float)),
        residual_meV=_frozen(residual),
    )


def crop_window(
    potential: xr.DataArray,
    centres_nm: Sequence[Sequence[float]] | np.ndarray,
    margin_nm: float | tuple[float, float],
) -> xr.DataArray:
    """Crop ``potential`` to the box around the dot centres grown by ``margin_nm``.

    Parameters
    ----------
    potential
        ``("y", "x")`` field with coordinates in nm.
    centres_nm
        ``(N, 2)`` dot centres as ``(x, y)`` in nm.
    margin_nm
        Margin beyond the outermost centres, one value or ``(along x, along y)``, >= 0.

    Returns
    -------
    xarray.DataArray
        The nodes with ``min x_c - m_x <= x <= max x_c + m_x`` and likewise in ``y``
        (a node on the box edge is kept). A box reaching past the array is clipped to it.
    """
    c = np.asarray(centres_nm, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1:
        raise ValueError(f"centres_nm must have shape (N, 2), got {c.shape}")
    m = np.broadcast_to(np.asarray(margin_nm, dtype=float), (2,))
    if not np.all(m >= 0):
        raise ValueError(f"margin_nm must be >= 0, got {margin_nm!r}")
    h = grid_spacing_nm(potential)
    slack = 1e-6 * h  # keep nodes that sit on the box edge up to rounding
    keep = {}
    for k, dim in enumerate(("x", "y")):
        coord = potential.coords[dim].values
        lo, hi = c[:, k].min() - m[k] - slack, c[:, k].max() + m[k] + slack
        keep[dim] = (coord >= lo) & (coord <= hi)
        if keep[dim].sum() < 2:
            raise ValueError(f"crop box keeps fewer than 2 nodes along {dim!r}")
    return potential.isel(x=keep["x"], y=keep["y"])


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a
