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
sector in pyscf's determinant space (``pyscf.fci.direct_spin1``), which holds one member of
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
from functools import lru_cache
from math import comb

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from pyscf import fci
from pyscf.fci import cistring, direct_spin1
from scipy import linalg
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

from qdlib._util import read_only as _frozen
from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.hubbard.interaction import coulomb_tensor
from qdlib.material import Material
from qdlib.states.schrodinger import solve_states

__all__ = [
    "CIError",
    "Levels",
    "OrbitalBasis",
    "charge_gap_meV",
    "ci_levels",
    "determinant_count",
    "orbital_basis",
    "spin_gap_meV",
    "spin_multiplets",
]

# Determinant spaces up to this size are diagonalised densely, larger ones by Lanczos.
_DENSE_UP_TO = 1500
# ARPACK's relative tolerance: levels of ~100 meV to ~1e-10 meV, far below the smallest
# exchange splittings a card holds (1e-4 meV).
_LANCZOS_TOL = 1e-12
# Levels closer than this (meV) are one degenerate cluster, whose spin is sorted out: at
# least the largest residual Lanczos may leave, so that no mixed pair escapes.
_DEGENERATE_MEV = 1e-6
# Largest |<S^2> - S(S + 1)| of a level, after the clusters are sorted out.
_SPIN_TOL = 1e-6
# Levels computed beyond those asked for, so that a degenerate partner of the last one is
# never cut off (its spin would be mixed).
_EXTRA_LEVELS = 2
# Largest residual ||H c - E c|| (meV) accepted from Lanczos.
_MAX_RESIDUAL_MEV = 1e-6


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


def spin_gap_meV(levels: Levels) -> float:
    """The lowest level of another spin than the ground state, above it (meV); NaN if none.

    For two carriers, signed: ``J = E_T - E_S`` of the lowest triplet and singlet (negative
    for a triplet ground state)."""
    E, S = levels.energies_meV, levels.spin
    if levels.n_electrons == 2:
        if not (np.any(S == 0) and np.any(S == 1)):
            return float("nan")
        return float(E[S == 1][0] - E[S == 0][0])
    other = np.flatnonzero(S != S[0])
    return float(E[other[0]] - E[0]) if other.size else float("nan")


def charge_gap_meV(levels: Levels, n_spin: int) -> float:
    """Level ``n_spin`` above the ground state (meV): for ``N`` carriers on ``N`` dots, with
    ``n_spin = C(N, N // 2)`` spin multiplets of singly occupied dots, the first charge
    excitation. NaN if not computed."""
    if len(levels.energies_meV) <= n_spin:
        return float("nan")
    return float(levels.energies_meV[n_spin] - levels.energies_meV[0])


def _spin_sector(n_electrons: int) -> tuple[int, int]:
    n = int(n_electrons)
    return (n + 1) // 2, n // 2


def determinant_count(n_orbitals: int, n_electrons: int) -> int:
    """Size of the ``S_z = (N mod 2)/2`` determinant space of ``N`` carriers in ``M``
    orbitals, ``C(M, ceil(N/2)) C(M, floor(N/2))``: what :func:`ci_levels` diagonalises."""
    na, nb = _spin_sector(n_electrons)
    return comb(int(n_orbitals), na) * comb(int(n_orbitals), nb)


def spin_multiplets(n_spins: int) -> dict[float, int]:
    """``{S: count}`` of the multiplets of ``N`` spins 1/2: ``C(N, N/2 - S) - C(N, N/2 - S - 1)``
    for ``S = N/2, N/2 - 1, ...`` down to 0 or 1/2 (their count is ``C(N, N // 2)``)."""
    n = int(n_spins)
    out = {}
    for k in range(n // 2 + 1):  # k = N/2 - S
        out[n / 2 - k] = comb(n, k) - (comb(n, k - 1) if k else 0)
    return out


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
        If Lanczos does not converge every level to a residual of 1e-6 meV, or a level is no
        spin eigenstate (a degenerate cluster the solver mixed).

    Notes
    -----
    Spaces of up to 1500 determinants are diagonalised densely (pyscf's ``pspace``
    Hamiltonian of all of them); larger ones by implicitly restarted Lanczos (ARPACK,
    ``scipy.sparse.linalg.eigsh``) on pyscf's ``contract_2e``: pyscf's Davidson solver missed
    members of the near-degenerate spin multiplets of weakly coupled dots, Lanczos does not.
    """
    h1 = np.asarray(h1_meV, dtype=float)
    m = h1.shape[0]
    if h1.shape != (m, m) or not np.allclose(h1, h1.T, atol=1e-12 * max(1, np.abs(h1).max())):
        raise ValueError(f"h1_meV must be a symmetric square matrix, got shape {h1.shape}")
    n = int(n_electrons)
    if not 1 <= n <= 2 * m:
        raise ValueError(f"n_electrons must be in [1, {2 * m}], got {n_electrons!r}")
    nelec = _spin_sector(n)
    size = determinant_count(m, n)
    k = int(n_levels)
    if not 1 <= k <= size:
        raise ValueError(f"n_levels must be in [1, {size}] for {n} carriers in {m} orbitals")
    k_all = min(k + _EXTRA_LEVELS, size)
    energies, vectors = _lowest(h1, np.asarray(eri_meV, dtype=float), m, nelec, k_all)
    vectors, spin = _spin_adapted(
        energies, vectors.reshape(k_all, cistring.num_strings(m, nelec[0]), -1), m, nelec)
    energies, vectors, spin = energies[:k], vectors[:k], spin[:k]
    weight = _band_weight(vectors, m, nelec, m if n_band is None else int(n_band))
    order = np.argsort(energies, kind="stable")
    return Levels(
        energies_meV=_frozen(energies[order]),
        spin=_frozen(spin[order]),
        one_band_weight=_frozen(weight[order]),
        n_electrons=n,
        vectors=_frozen(vectors[order]),
    )


def _lowest(h1: np.ndarray, eri: np.ndarray, m: int, nelec: tuple[int, int], k: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """``k`` lowest eigenpairs of the ``S_z`` sector (vectors as rows)."""
    na, nb = (cistring.num_strings(m, n) for n in nelec)
    size = na * nb
    if size <= _DENSE_UP_TO:
        addr, h0 = direct_spin1.pspace(h1, eri, m, nelec, np=size)
        e, v = linalg.eigh(h0, subset_by_index=(0, k - 1))
        vectors = np.zeros((k, size))
        vectors[:, addr] = v.T
        return e, vectors
    h2e = direct_spin1.absorb_h1e(h1, eri, m, nelec, 0.5)
    link = direct_spin1._unpack(m, nelec, None)

    def apply(c: np.ndarray) -> np.ndarray:
        return direct_spin1.contract_2e(h2e, c.reshape(na, nb), m, nelec, link).ravel()

    op = LinearOperator((size, size), matvec=apply, dtype=float)
    # A fixed, generic start vector: reproducible, and not orthogonal to any symmetry sector.
    v0 = np.random.default_rng(0).standard_normal(size)
    try:
        e, v = eigsh(op, k=k, which="SA", v0=v0, tol=_LANCZOS_TOL, ncv=max(2 * k + 1, 40))
    except ArpackNoConvergence as err:
        raise CIError(f"Lanczos did not converge: {err}") from err
    order = np.argsort(e)
    e, v = e[order], v[:, order]
    residual = np.linalg.norm(np.stack([apply(c) for c in v.T]).T - v * e, axis=0)
    if residual.max() > _MAX_RESIDUAL_MEV:
        raise CIError(f"Lanczos levels have residuals up to {residual.max():.2e} meV")
    return e, v.T


def _spin_adapted(energies: np.ndarray, vectors: np.ndarray, m: int, nelec: tuple[int, int]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The vectors with ``S^2`` diagonalised within each cluster of degenerate levels (within
    ``_DEGENERATE_MEV``), and each one's ``S``: an eigensolver returns any mixture of a
    degenerate singlet and triplet, whose ``S`` would then be meaningless. ``S`` is rounded
    to the nearest half-integer (exact up to the solver's tolerance: ``H`` commutes with
    ``S^2``)."""
    out = vectors.copy()
    ss = _s_squared(out, m, nelec)
    start = 0
    for stop in range(1, len(energies) + 1):
        if stop < len(energies) and energies[stop] - energies[stop - 1] < _DEGENERATE_MEV:
            continue
        if stop - start > 1:
            _, rot = linalg.eigh(ss[start:stop, start:stop])
            out[start:stop] = np.tensordot(rot.T, out[start:stop], axes=1)
        start = stop
    s2 = np.einsum("kab,kab->k", out, _apply_s_squared(out, m, nelec))
    s = np.round(2 * (np.sqrt(np.maximum(s2, 0.0) + 0.25) - 0.5)) / 2
    # The last levels may be cut from a degenerate cluster (they are computed beyond the ones
    # returned); every other one must be a pure spin state.
    kept = len(s) - _EXTRA_LEVELS if len(s) > _EXTRA_LEVELS else len(s)
    impure = np.abs(s2 - s * (s + 1))[:kept] > _SPIN_TOL
    if np.any(impure):
        raise CIError(f"levels {np.flatnonzero(impure).tolist()} are no spin eigenstates "
                      f"(<S^2> = {s2[:kept][impure].round(6).tolist()}): mixed degenerate "
                      "levels the solver did not resolve")
    return out, s


def _s_squared(vectors: np.ndarray, m: int, nelec: tuple[int, int]) -> np.ndarray:
    """``<c_k|S^2|c_l>`` of the vectors (``(K, na, nb)``)."""
    flat = vectors.reshape(len(vectors), -1)
    return flat @ _apply_s_squared(vectors, m, nelec).reshape(len(vectors), -1).T


def _apply_s_squared(vectors: np.ndarray, m: int, nelec: tuple[int, int]) -> np.ndarray:
    """``S^2 c_k`` for each vector: by the cached matrix in a dense-sized space (the fit
    calls the lattice models' CI many times), else by pyscf's ``contract_ss``."""
    if vectors[0].size <= _DENSE_UP_TO:
        return (vectors.reshape(len(vectors), -1) @ _s_squared_matrix(m, nelec)).reshape(
            vectors.shape)
    return np.stack([fci.spin_op.contract_ss(c, m, nelec) for c in vectors])


@lru_cache(maxsize=32)
def _s_squared_matrix(m: int, nelec: tuple[int, int]) -> np.ndarray:
    """``S^2`` on the determinants of ``nelec`` carriers in ``m`` orbitals (symmetric)."""
    na, nb = (cistring.num_strings(m, n) for n in nelec)
    unit = np.eye(na * nb).reshape(na * nb, na, nb)
    matrix = np.stack([fci.spin_op.contract_ss(c, m, nelec).ravel() for c in unit])
    matrix.setflags(write=False)
    return matrix


def _band_strings(m: int, n_alpha: int, n_band: int) -> np.ndarray:
    """Mask of pyscf's strings of ``n_alpha`` carriers in ``m`` orbitals that occupy only the
    ``n_band`` lowest."""
    strings = cistring.make_strings(range(m), n_alpha)
    return (strings >> n_band) == 0


def _band_weight(vectors: np.ndarray, m: int, nelec: tuple[int, int], n_band: int) -> np.ndarray:
    a = _band_strings(m, nelec[0], n_band)
    b = _band_strings(m, nelec[1], n_band)
    return np.einsum("kab->k", vectors[:, a][:, :, b] ** 2)
