"""Many-body levels of a few carriers on a gated potential: full CI in the grid's orbitals.

The Hamiltonian of ``N`` carriers on the 2DEG plane is

.. math::

    H = \\sum_{pq\\sigma} h_{pq} c^\\dagger_{p\\sigma} c_{q\\sigma}
      + \\tfrac12 \\sum_{pqrs\\sigma\\tau} (pq|rs)\\,
        c^\\dagger_{p\\sigma} c^\\dagger_{r\\tau} c_{s\\tau} c_{q\\sigma},

in the ``M`` lowest single-particle states ``phi_p`` of the grid Hamiltonian
(:class:`qdlib.states.schrodinger.GridHamiltonian`: the stencil and spacing that give ``t``), so
``h = diag(eps_p)``, and ``(pq|rs)`` the Coulomb integrals of :mod:`qdlib.hubbard.interaction`
(the interaction of ``U``). :func:`ci_levels` diagonalises it in the ``S_z = N mod 2 / 2``
sector with pyscf's determinant FCI (``pyscf.fci.direct_spin1``), which holds one member of
every spin multiplet, and labels each level with its spin ``S`` from ``<S^2>``. The same
function diagonalises a lattice model (``M`` = the sites, ``h`` its ``e`` and ``t``, the
integrals its ``U``, ``V`` ...): one solver serves the device and the models it is compared
with.

One-band weight. For each level, the weight of its determinants built only from the ``n_band``
lowest orbitals (for ``N`` dots, the span of their ``N`` s-orbitals): near 1 for a state a
one-band Hubbard model holds (correlation takes the rest), near 0 for an orbital excitation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from pyscf import fci
from pyscf.fci import cistring

from qdlib._util import read_only as _frozen
from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.hubbard.interaction import coulomb_tensor
from qdlib.material import Material
from qdlib.states.schrodinger import solve_states

__all__ = ["CIError", "Levels", "OrbitalBasis", "ci_levels", "orbital_basis"]

# Determinant spaces up to this size are diagonalised exactly (dense), beyond by Davidson.
_DENSE_UP_TO = 1200
_CONV_TOL = 1e-11  # (meV)^2: Davidson's energy change tolerance in pyscf's units (here meV)


class CIError(RuntimeError):
    """The CI did not converge (a numerical failure, not a property of the device)."""


@dataclass(frozen=True, eq=False)
class OrbitalBasis:
    """The ``M`` lowest grid orbitals of a potential and their Coulomb integrals.

    Attributes
    ----------
    energies_meV
        ``(M,)`` single-particle levels ``eps_p`` (meV), ascending.
    orbitals
        ``(M, ny, nx)`` orthonormal orbitals (nm^-1) on the window's nodes.
    eri_meV
        ``(P, P)`` packed ``(pq|rs)`` (meV, :func:`qdlib.hubbard.interaction.coulomb_tensor`).
    h_nm
        Grid spacing (nm).
    """

    energies_meV: np.ndarray
    orbitals: np.ndarray
    eri_meV: np.ndarray
    h_nm: float

    @property
    def n_orbitals(self) -> int:
        """``M``."""
        return len(self.energies_meV)


def orbital_basis(
    potential: xr.DataArray,
    n_orbitals: int,
    *,
    material: Material,
    well_width_nm: float,
    fd_order: int,
) -> OrbitalBasis:
    """The ``n_orbitals`` lowest states of ``potential`` (meV, dims ``("y", "x")``, the
    Schrodinger window) and their Coulomb integrals in a well of width ``well_width_nm``."""
    if isinstance(n_orbitals, bool) or int(n_orbitals) != n_orbitals or n_orbitals < 1:
        raise ValueError(f"n_orbitals must be an integer >= 1, got {n_orbitals!r}")
    states = solve_states(potential, material=material, n_states=int(n_orbitals),
                          fd_order=fd_order)
    h = grid_spacing_nm(potential)
    eri = coulomb_tensor(states.states, h, well_width_nm, material)
    return OrbitalBasis(
        energies_meV=states.energies_meV,
        orbitals=states.states,
        eri_meV=_frozen(eri),
        h_nm=h,
    )


@dataclass(frozen=True, eq=False)
class Levels:
    """The lowest many-body levels of ``N`` carriers, one per spin multiplet.

    Attributes
    ----------
    energies_meV
        ``(K,)`` ascending total energies (meV).
    spin
        ``(K,)`` total spin ``S`` of each level (0, 1/2, 1, ...).
    one_band_weight
        ``(K,)`` weight in the determinants of the ``n_band`` lowest orbitals (module
        docstring).
    n_electrons
        ``N``.
    vectors
        ``(K, na, nb)`` CI vectors over pyscf's alpha and beta strings of the orbitals.
    """

    energies_meV: np.ndarray
    spin: np.ndarray
    one_band_weight: np.ndarray
    n_electrons: int
    vectors: np.ndarray


def _spin_sector(n_electrons: int) -> tuple[int, int]:
    n = int(n_electrons)
    return (n + 1) // 2, n // 2


def ci_levels(
    h1_meV: ArrayLike,
    eri_meV: ArrayLike,
    n_electrons: int,
    n_levels: int,
    *,
    n_band: int | None = None,
) -> Levels:
    """The ``n_levels`` lowest levels of ``N = n_electrons`` carriers (module docstring).

    Parameters
    ----------
    h1_meV
        ``(M, M)`` one-body matrix (meV), symmetric.
    eri_meV
        ``(pq|rs)`` (meV) in any of pyscf's formats: ``(M, M, M, M)``, or packed 4-fold.
    n_electrons
        ``N``, ``1 <= N <= 2M``.
    n_levels
        How many levels, at most the size of the determinant space.
    n_band
        Orbitals of the one-band weight (default all ``M``: weight 1).

    Raises
    ------
    CIError
        If Davidson does not converge every root.
    """
    h1 = np.asarray(h1_meV, dtype=float)
    m = h1.shape[0]
    if h1.shape != (m, m) or not np.allclose(h1, h1.T, atol=1e-12 * max(1, np.abs(h1).max())):
        raise ValueError(f"h1_meV must be a symmetric square matrix, got shape {h1.shape}")
    n = int(n_electrons)
    if not 1 <= n <= 2 * m:
        raise ValueError(f"n_electrons must be in [1, {2 * m}], got {n_electrons!r}")
    nelec = _spin_sector(n)
    size = cistring.num_strings(m, nelec[0]) * cistring.num_strings(m, nelec[1])
    k = int(n_levels)
    if not 1 <= k <= size:
        raise ValueError(f"n_levels must be in [1, {size}] for {n} carriers in {m} orbitals")
    solver = fci.direct_spin1.FCI()
    solver.verbose = 0
    solver.conv_tol = _CONV_TOL
    solver.max_cycle = 300
    solver.pspace_size = _DENSE_UP_TO if size <= _DENSE_UP_TO else 400
    energies, vectors = solver.kernel(h1, np.asarray(eri_meV, dtype=float), m, nelec, nroots=k)
    converged = np.atleast_1d(solver.converged)
    if not np.all(converged):
        raise CIError(f"FCI did not converge ({int(np.sum(~converged))} of {k} roots)")
    energies = np.atleast_1d(energies)
    vectors = np.array(vectors).reshape(k, cistring.num_strings(m, nelec[0]), -1)
    spin = np.array([_spin(c, m, nelec) for c in vectors])
    weight = _band_weight(vectors, m, nelec, m if n_band is None else int(n_band))
    order = np.argsort(energies, kind="stable")
    return Levels(
        energies_meV=_frozen(energies[order]),
        spin=_frozen(spin[order]),
        one_band_weight=_frozen(weight[order]),
        n_electrons=n,
        vectors=_frozen(vectors[order]),
    )


def _spin(vector: np.ndarray, m: int, nelec: tuple[int, int]) -> float:
    """``S`` of a CI vector, rounded to the nearest half-integer (it is exact up to the
    solver's tolerance: the Hamiltonian commutes with ``S^2``)."""
    ss, _ = fci.spin_op.spin_square0(vector, m, nelec)
    s = np.sqrt(max(float(ss), 0.0) + 0.25) - 0.5
    return round(2 * s) / 2


def _band_strings(m: int, n_alpha: int, n_band: int) -> np.ndarray:
    """Mask of pyscf's strings of ``n_alpha`` carriers in ``m`` orbitals that occupy only the
    ``n_band`` lowest."""
    strings = cistring.make_strings(range(m), n_alpha)
    return (strings >> n_band) == 0


def _band_weight(vectors: np.ndarray, m: int, nelec: tuple[int, int], n_band: int) -> np.ndarray:
    a = _band_strings(m, nelec[0], n_band)
    b = _band_strings(m, nelec[1], n_band)
    return np.einsum("kab->k", vectors[:, a][:, :, b] ** 2)
