"""The many-body certificate of a pick: what the device simulates, against what its card says.

For a pick's potential and its single-particle model (:class:`~qdlib.hubbard.model.
HubbardParameters`, the card's ``e``, ``t``, ``U`` and Wannier-like dot orbitals),
:func:`certify` solves ``N`` carriers on the ``N`` dots (half filling) by full CI in the
``M = settings.n_orbitals`` lowest grid orbitals (:mod:`qdlib.hubbard.manybody`) and sets
beside the device's lowest ``K`` levels (with spin and one-band weight) those of

- the card's Hubbard model (``e``, ``t``, ``U``: the paper's),
- the extended model: the device's Hamiltonian in the ``N`` Wannier orbitals, every
  integral kept (``V``, exchange, pair and density-assisted hopping;
  :func:`qdlib.hubbard.lattice_model.wannier_model`),
- the effective model fitted to the device's one-band levels
  (:func:`qdlib.hubbard.effective.fit_effective`),

and says whether a one-band model holds (:func:`qdlib.hubbard.effective.one_band_verdict`).
Levels are compared as excitation energies above each spectrum's own ground state (what a
measurement sees; the card's ``e`` come from another basis than the device's).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from math import comb
from typing import Any

import numpy as np
import xarray as xr

from qdlib.hubbard.effective import (
    DEFAULT_MIN_WEIGHT,
    Effective,
    OneBand,
    fit_effective,
    match_levels,
    one_band_verdict,
    spin_miss,
)
from qdlib.hubbard.lattice_model import LatticeModel, hubbard_model, wannier_model
from qdlib.hubbard.manybody import (
    CIError,
    Levels,
    ci_levels,
    determinant_count,
    orbital_basis,
    spin_multiplets,
)
from qdlib.hubbard.model import HubbardParameters
from qdlib.material import Material

__all__ = ["MAX_SITES", "MIN_OVERLAP", "Certificate", "ManyBodySettings", "certify"]

MAX_SITES = 4
"""Largest array certified as a whole (4 carriers in ``M`` orbitals); larger ones are not."""

MIN_OVERLAP = 0.99
"""Least singular value of the card's orbitals in the span of the ``N`` lowest grid states
for the extended model to be theirs."""


@dataclass(frozen=True)
class ManyBodySettings:
    """The ``manybody`` config block.

    Attributes
    ----------
    n_orbitals
        ``M``: grid orbitals of the CI (converged default: ``docs/design.md``, "Many-body
        certificate").
    max_determinants
        Largest determinant space of a CI: where ``M`` orbitals would give more (four
        carriers: ``C(M, 2)^2``), the certificate takes the largest ``M`` that fits, and
        says so (its ``n_orbitals``).
    n_levels
        ``K``: device levels reported, >= 8 (raised to ``C(N, N // 2) + 4`` where that is
        more, so the verdict sees the first charge excitation).
    min_one_band_weight
        Least one-band weight of a level a one-band model must hold.
    max_residual_meV
        Largest root-mean-square miss of the effective model's fit to the device's one-band
        levels (meV) for the effective model to stand for the device; beyond it the
        certificate says no one-band model holds.
    max_spin_miss
        Largest root-mean-square miss of its spin levels, relative to the device's spin band
        (:func:`qdlib.hubbard.effective.spin_miss`); beyond it, likewise.
    """

    n_orbitals: int = 20
    max_determinants: int = 15000
    n_levels: int = 8
    min_one_band_weight: float = DEFAULT_MIN_WEIGHT
    max_residual_meV: float = 0.01
    max_spin_miss: float = 0.1

    def __post_init__(self) -> None:
        if isinstance(self.n_orbitals, int) and self.n_orbitals < 4:
            raise ValueError(f"manybody.n_orbitals must be >= 4 (two dots' 8 levels), got "
                             f"{self.n_orbitals!r}")
        for key in ("n_orbitals", "n_levels", "max_determinants"):
            value = getattr(self, key)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"manybody.{key} must be an integer >= 1, got {value!r}")
        if self.n_levels < 8:
            raise ValueError(f"manybody.n_levels must be >= 8, got {self.n_levels!r}")
        if not self.max_spin_miss > 0:
            raise ValueError(f"manybody.max_spin_miss must be > 0, got {self.max_spin_miss!r}")
        if not self.max_residual_meV > 0:
            raise ValueError("manybody.max_residual_meV must be > 0, got "
                             f"{self.max_residual_meV!r}")
        if not 0 < self.min_one_band_weight < 1:
            raise ValueError("manybody.min_one_band_weight must be in (0, 1), got "
                             f"{self.min_one_band_weight!r}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | None) -> ManyBodySettings | None:
        """From the ``manybody`` config block; ``None`` (the block set to null): none."""
        if cfg is None:
            return None
        return cls(**{k: cfg[k] for k in cls.__dataclass_fields__ if k in cfg})

    def orbitals_for(self, n_sites: int) -> int:
        """``M`` for ``n_sites`` carriers: ``n_orbitals``, fewer where the space would exceed
        ``max_determinants``, never fewer than the sites."""
        m = int(self.n_orbitals)
        while m > n_sites and determinant_count(m, n_sites) > self.max_determinants:
            m -= 1
        return max(m, n_sites)

    def levels_for(self, n_sites: int) -> int:
        """``K`` for ``n_sites`` carriers on as many dots."""
        return max(int(self.n_levels), comb(n_sites, n_sites // 2) + 4)


@dataclass(frozen=True, eq=False)
class Certificate:
    """The many-body certificate of one pick (module docstring).

    Attributes
    ----------
    device, card, extended, effective_levels
        The levels (:class:`~qdlib.hubbard.manybody.Levels`) of the device (``K`` lowest),
        and of the card's, the extended and the effective model (all of theirs).
    extended_model
        The extended model (:class:`~qdlib.hubbard.lattice_model.LatticeModel`).
    effective
        The fit (:class:`~qdlib.hubbard.effective.Effective`).
    one_band
        Whether a one-band model holds (:class:`~qdlib.hubbard.effective.OneBand`).
    overlap
        Singular values of the card's orbitals in the ``N`` lowest grid states.
    n_orbitals
        ``M``.
    spin_miss
        The effective model's miss of the spin levels, relative to their band
        (:func:`qdlib.hubbard.effective.spin_miss`).
    min_weight
        The one-band weight floor of the matching and the verdict.
    """

    device: Levels
    card: Levels
    extended: Levels
    effective_levels: Levels
    extended_model: LatticeModel
    effective: Effective
    one_band: OneBand
    overlap: np.ndarray
    n_orbitals: int
    spin_miss: float = float("nan")
    min_weight: float = DEFAULT_MIN_WEIGHT

    @property
    def n_sites(self) -> int:
        """``N``."""
        return self.extended_model.n_sites

    def levels_of(self, which: str) -> Levels:
        """The levels of ``which``: ``device``, ``card``, ``extended`` or ``effective``."""
        return self.effective_levels if which == "effective" else getattr(self, which)

    def excitations_meV(self, which: str) -> np.ndarray:
        """Levels of ``which`` (:meth:`levels_of`) above its own ground state (meV)."""
        levels = self.levels_of(which)
        return levels.energies_meV - levels.energies_meV[0]

    def errors_meV(self, which: str) -> np.ndarray:
        """``(K,)`` excitation energy of ``which``'s level matched to each device level minus
        the device's (meV); NaN where the device level is not a one-band level or the model
        has no level of that spin left."""
        levels = self.levels_of(which)
        d, m = match_levels(self.device, levels, self.min_weight)
        out = np.full(len(self.device.energies_meV), np.nan)
        out[d] = (levels.energies_meV[m] - levels.energies_meV[0]) - self.excitations_meV(
            "device")[d]
        return out


def certify(
    potential: xr.DataArray,
    params: HubbardParameters,
    *,
    material: Material,
    fd_order: int,
    settings: ManyBodySettings = ManyBodySettings(),
) -> Certificate:
    """The certificate of the pick whose window ``potential`` (meV) gave ``params``.

    The CI is in the interaction of ``params`` (its ``well_width_nm``), on the grid and
    stencil (``fd_order``) of its ``t``.

    Raises
    ------
    ValueError
        More than :data:`MAX_SITES` dots.
    qdlib.hubbard.manybody.CIError
        A CI did not converge or missed a level.
    qdlib.hubbard.effective.FitError
        The effective model's fit did not converge.
    """
    n = len(params.e_meV)
    if n > MAX_SITES:
        raise ValueError(f"{n} dots: the certificate covers arrays of up to {MAX_SITES}")
    basis = orbital_basis(potential, settings.orbitals_for(n), material=material,
                          well_width_nm=params.well_width_nm, fd_order=fd_order)
    device = ci_levels(np.diag(basis.energies_meV), basis.eri_meV, n, settings.levels_for(n),
                       n_band=n)
    _check_spin_content(device, n, settings.min_one_band_weight)
    extended_model, overlap = wannier_model(basis, params.orbitals)
    card = hubbard_model(params.e_meV, params.t_meV, params.U_meV)
    weight = float(settings.min_one_band_weight)
    one_band = one_band_verdict(device, n, weight)
    if not np.any(device.one_band_weight >= weight):
        # No one-band level at all: nothing to fit; the effective model is the extended one.
        effective = Effective(model=extended_model, corrections=np.full(4, np.nan),
                              residual_meV=float("nan"), device_index=np.zeros(0, int),
                              model_index=np.zeros(0, int))
    else:
        effective = fit_effective(device, extended_model, weight)
    effective_levels = effective.model.levels(n)
    miss = spin_miss(device, effective, effective_levels, one_band.n_spin)
    if one_band.holds and not miss <= settings.max_spin_miss:  # NaN: nothing matched
        one_band = OneBand(False, one_band.n_spin, -1,
                           f"the effective one-band model misses the device's spin levels by "
                           f"{100 * miss:.0f} % of their band (rms; at most "
                           f"{100 * settings.max_spin_miss:g} % allowed)")
    if one_band.holds and effective.residual_meV > settings.max_residual_meV:
        one_band = OneBand(False, one_band.n_spin, -1,
                           f"the effective one-band model misses the device's one-band levels "
                           f"by {effective.residual_meV:.3g} meV (rms; at most "
                           f"{settings.max_residual_meV:g} allowed)")
    if overlap.min() < MIN_OVERLAP:
        one_band = OneBand(False, one_band.n_spin, -1,
                           f"the card's orbitals have only {overlap.min():.3f} of their "
                           f"weight in the {n} lowest states")
    return Certificate(
        device=device,
        card=card.levels(n),
        extended=extended_model.levels(n),
        effective_levels=effective_levels,
        extended_model=extended_model,
        effective=effective,
        one_band=one_band,
        overlap=overlap,
        n_orbitals=basis.n_orbitals,
        spin_miss=miss,
        min_weight=weight,
    )


def _check_spin_content(device: Levels, n: int, min_weight: float) -> None:
    """Where the ``C(N, N // 2)`` lowest levels are one-band levels they are the spin
    multiplets of ``N`` spins 1/2; another spin content means the eigensolver missed a level
    (a degenerate partner), which no residual shows."""
    n_spin = comb(n, n // 2)
    if not np.all(device.one_band_weight[:n_spin] >= min_weight):
        return  # an orbital excitation among them: the verdict says so
    spins, counts = np.unique(device.spin[:n_spin], return_counts=True)
    found = dict(zip(spins.tolist(), counts.tolist(), strict=True))
    expected = spin_multiplets(n)
    if found != expected:
        raise CIError(f"the {n_spin} lowest levels have spins {found}, not the {n}-spin "
                      f"multiplets {expected}: the eigensolver missed a level")
