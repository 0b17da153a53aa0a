"""One-band lattice models of ``N`` dots: the card's Hubbard model, the extended model in the
dots' Wannier orbitals, and their many-body levels.

A :class:`LatticeModel` is a one-body matrix ``h`` (``e_i`` on the diagonal, ``t_ij`` off it)
and the two-body integrals ``(ij|kl)`` of ``N`` site orbitals; its levels come from the same
CI as the device's (:func:`qdlib.hubbard.manybody.ci_levels`). Named integrals, for real
orbitals:

- on-site ``U_i = (ii|ii)``, inter-site ``V_ij = (ii|jj)``;
- direct exchange ``X_ij = (ij|ji)``, which lowers the triplet and couples in
  ``-X_ij (2 S_i . S_j + n_i n_j / 2)``, and the pair hopping ``P_ij = (ij|ij)``
  (``= X_ij`` for real orbitals);
- density-assisted hopping ``T_ij = (ii|ij)``, a hopping ``t_ij + T_ij n_{i,-sigma}``.

:func:`hubbard_model` is the paper's (only ``U_i``); :func:`wannier_model` projects the device's
Hamiltonian onto the Wannier orbitals of its ``N`` lowest grid states, every integral kept
(the extended model: CI in ``N`` orbitals); :func:`extended_hubbard` builds a model from named
``t``, ``U``, ``V`` and ``X`` (the effective model of :mod:`qdlib.hubbard.effective`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pyscf import ao2mo

from qdlib._util import read_only as _frozen
from qdlib.hubbard.manybody import Levels, OrbitalBasis, ci_levels, determinant_count

__all__ = ["LatticeModel", "extended_hubbard", "hubbard_model", "wannier_model"]


@dataclass(frozen=True, eq=False)
class LatticeModel:
    """``h`` (``(N, N)``, meV) and ``(ij|kl)`` (``(N, N, N, N)``, meV) of ``N`` sites."""

    h_meV: np.ndarray
    eri_meV: np.ndarray

    @property
    def n_sites(self) -> int:
        """``N``."""
        return len(self.h_meV)

    @property
    def e_meV(self) -> np.ndarray:
        """``(N,)`` on-site energies."""
        return np.diag(self.h_meV).copy()

    @property
    def t_meV(self) -> np.ndarray:
        """``(N, N)`` hoppings, zero diagonal."""
        return self.h_meV - np.diag(np.diag(self.h_meV))

    @property
    def U_meV(self) -> np.ndarray:
        """``(N,)`` ``(ii|ii)``."""
        i = np.arange(self.n_sites)
        return self.eri_meV[i, i, i, i].copy()

    def _pairs(self, values: np.ndarray) -> np.ndarray:
        return values - np.diag(np.diag(values))

    @property
    def V_meV(self) -> np.ndarray:
        """``(N, N)`` ``(ii|jj)``, zero diagonal."""
        return self._pairs(np.einsum("iijj->ij", self.eri_meV))

    @property
    def X_meV(self) -> np.ndarray:
        """``(N, N)`` direct exchange ``(ij|ji)``, zero diagonal."""
        return self._pairs(np.einsum("ijji->ij", self.eri_meV))

    @property
    def pair_hopping_meV(self) -> np.ndarray:
        """``(N, N)`` ``(ij|ij)``, zero diagonal."""
        return self._pairs(np.einsum("ijij->ij", self.eri_meV))

    @property
    def assisted_hopping_meV(self) -> np.ndarray:
        """``(N, N)`` density-assisted hopping ``(ii|ij)`` (row ``i``: the density), zero
        diagonal."""
        return self._pairs(np.einsum("iiij->ij", self.eri_meV))

    def levels(self, n_electrons: int, n_levels: int | None = None) -> Levels:
        """The lowest ``n_levels`` (default all) levels of ``n_electrons`` carriers."""
        if n_levels is None:
            n_levels = determinant_count(self.n_sites, n_electrons)
        return ci_levels(self.h_meV, self.eri_meV, n_electrons, n_levels)


def _checked(h_meV: ArrayLike) -> np.ndarray:
    h = np.asarray(h_meV, dtype=float)
    if h.ndim != 2 or h.shape[0] != h.shape[1] or not np.allclose(h, h.T):
        raise ValueError(f"h must be a symmetric (N, N) matrix, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("h contains NaN or inf")
    return h


def extended_hubbard(
    h_meV: ArrayLike,
    U_meV: ArrayLike,
    V_meV: ArrayLike | None = None,
    X_meV: ArrayLike | None = None,
) -> LatticeModel:
    """The model with ``h`` (``e`` and ``t``), ``U_i``, and (optional, ``(N, N)`` symmetric)
    ``V_ij`` and ``X_ij``, the pair hopping ``P_ij = X_ij``; no other integral."""
    h = _checked(h_meV)
    n = len(h)
    eri = np.zeros((n,) * 4)
    i = np.arange(n)
    eri[i, i, i, i] = np.broadcast_to(np.asarray(U_meV, dtype=float), (n,))
    a, b = np.triu_indices(n, 1)
    for values, slots in ((V_meV, ((a, a, b, b), (b, b, a, a))),
                          (X_meV, ((a, b, b, a), (b, a, a, b), (a, b, a, b), (b, a, b, a)))):
        if values is None:
            continue
        m = np.asarray(values, dtype=float)
        if m.shape != (n, n) or not np.allclose(m, m.T):
            raise ValueError(f"V and X must be symmetric ({n}, {n}) matrices")
        for slot in slots:
            eri[slot] = m[a, b]
    return LatticeModel(h_meV=_frozen(h), eri_meV=_frozen(eri))


def hubbard_model(e_meV: ArrayLike, t_meV: ArrayLike, U_meV: ArrayLike) -> LatticeModel:
    """The paper's model: ``h = diag(e) + t``, on-site ``U_i`` only."""
    e = np.asarray(e_meV, dtype=float)
    return extended_hubbard(np.diag(e) + np.asarray(t_meV, dtype=float), U_meV)


def wannier_model(basis: OrbitalBasis, wannier: ArrayLike) -> tuple[LatticeModel, np.ndarray]:
    """The device's Hamiltonian in the Wannier orbitals of its ``N`` lowest states.

    ``wannier`` (``(N, ny, nx)``, nm^-1, the card's dot orbitals) is projected onto the ``N``
    lowest orbitals of ``basis`` and made orthonormal by the polar decomposition (the
    orthonormal set nearest to it in that span), ``W = C (C^T C)^{-1/2}`` with ``C_pi =
    h^2 <phi_p|w_i>``; then ``h = W^T diag(eps) W`` and ``(ij|kl)`` follows from the basis's
    integrals. Returns the model and the singular values of ``C``: 1 where the card's
    orbitals lie in the span; well below 1, the ``N`` lowest states are not the dots'
    s-orbitals (the certificate then says no one-band model holds).
    """
    w = np.asarray(wannier, dtype=float)
    n = len(w)
    if n > basis.n_orbitals:
        raise ValueError(f"{n} Wannier orbitals need at least {n} basis orbitals")
    C = np.einsum("pyx,iyx->pi", basis.orbitals[:n], w) * basis.h_nm**2
    u, s, vt = np.linalg.svd(C)
    W = u @ vt  # (p, i): Wannier i in the N lowest states
    h = W.T @ np.diag(basis.energies_meV[:n]) @ W
    # pyscf's pair order puts the pairs of the n lowest orbitals first.
    p = n * (n + 1) // 2
    eri_band = ao2mo.restore(1, np.asarray(basis.eri_meV)[:p, :p], n)
    eri = np.einsum("pqrs,pi,qj,rk,sl->ijkl", eri_band, W, W, W, W, optimize=True)
    return LatticeModel(h_meV=_frozen(0.5 * (h + h.T)), eri_meV=_frozen(eri)), s

