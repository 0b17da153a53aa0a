"""Hubbard parameters of a gated dot array: ``e``, ``t``, ``U`` and ``J`` of its dots.

Paper section III (``docs/design.md``, "Hubbard parameters"). For a potential energy map ``V``
(meV) on the 2DEG plane and one centre guess per dot, :func:`hubbard_parameters`

1. builds the ``N``-site single-particle model, validity checked
   (:func:`qdlib.states.sites.site_model`: oscillator fits, Wannier-like orbitals ``w_i``,
   ``e_i = h_ii``, ``t_ij = h_ij``, the projection-weight floor); an invalid model raises
   :class:`~qdlib.states.lcho.WellError` before any Coulomb integral;
2. integrates the on-site Coulomb energy ``U_i = <w_i w_i| 2/|r - r'| |w_i w_i>`` with the
   lowest state ``xi(z) = sqrt(2/W) sin(pi z/W)`` of a well of width ``W``, by vegas
   (``coulomb="vegas"``, the paper's) or the deterministic Fourier quadrature
   (``coulomb="fourier"``) of :mod:`qdlib.hubbard.coulomb`;
3. forms the exchange ``J_ij`` of every coupled pair by exact diagonalisation of its
   two-site, two-electron Hubbard model, detuning included (:mod:`qdlib.hubbard.exchange`).

The potential at a pitch comes from :func:`qdlib.states.window.potential_at_pitch`; tables over
pitch and barrier voltage are in :mod:`qdlib.tables`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib._util import read_only as _frozen
from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.hubbard.coulomb import coulomb_fourier, coulomb_vegas
from qdlib.hubbard.exchange import pair_exchange_meV
from qdlib.material import Material
from qdlib.states.lcho import Oscillator
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings, Verdict, site_model

__all__ = [
    "HubbardParameters",
    "hubbard_parameters",
]


@dataclass(frozen=True, eq=False)
class HubbardParameters:
    """Hubbard parameters of ``N`` dots (site order = order of the given centres).

    Attributes
    ----------
    e_meV
        ``(N,)`` on-site energies ``e_i = <w_i|H|w_i>`` (meV).
    t_meV
        ``(N, N)`` hoppings ``t_ij = <w_i|H|w_j>`` (meV), symmetric, zero diagonal. Negative
        for the bonding-below-antibonding order of a symmetric double well.
    U_meV, U_sdev_meV
        ``(N,)`` on-site Coulomb energies and their Monte Carlo standard deviations (meV);
        the deviation is 0 for ``coulomb="fourier"``.
    J_meV
        ``(N, N)`` singlet-triplet splitting of each pair's two-site model with its own
        ``e``, ``t`` and ``U`` (meV; :func:`qdlib.hubbard.exchange.pair_exchange_meV`), zero
        diagonal; ``4 t^2/U`` at zero detuning and ``|t| << U``.
    energies_meV
        ``(N,)`` the ``N`` lowest single-particle levels; ``eigvalsh(diag(e) + t)`` equals them.
    orbitals
        ``(N, ny, nx)`` orthonormal dot orbitals ``w_i`` (nm^-1), ``h^2 sum w_i w_j =
        delta_ij``, on the nodes ``x_nm``, ``y_nm``.
    x_nm, y_nm
        Node coordinates of the window (nm).
    oscillators
        The oscillators fitted to the wells (centres, ``hbar w``).
    projection_weight
        ``(N,)`` weight of each dot's ``(0, 0)`` oscillator orbital inside the span of the
        ``N`` lowest states (1 = fully inside).
    verdict
        The model's :class:`~qdlib.states.sites.Verdict` (valid: parameters exist only for a
        valid model), with its margin above the weight floor.
    method, coulomb
        How ``e, t`` and ``U`` were computed.
    well_width_nm
        Width of the ``z`` well used for ``U`` (nm).
    """

    e_meV: np.ndarray
    t_meV: np.ndarray
    U_meV: np.ndarray
    U_sdev_meV: np.ndarray
    J_meV: np.ndarray
    energies_meV: np.ndarray
    orbitals: np.ndarray
    x_nm: np.ndarray
    y_nm: np.ndarray
    oscillators: tuple[Oscillator, ...]
    projection_weight: np.ndarray
    verdict: Verdict
    method: str
    coulomb: str
    well_width_nm: float

    @property
    def centres_nm(self) -> np.ndarray:
        """``(N, 2)`` fitted well centres ``(x, y)`` (nm)."""
        return np.array([[o.x_nm, o.y_nm] for o in self.oscillators])


def hubbard_parameters(
    potential: xr.DataArray,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    seed: int = 0,
) -> HubbardParameters:
    """``e``, ``t``, ``U`` and ``J`` of the dots of ``potential``.

    Parameters
    ----------
    potential
        Carrier potential energy ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
        The whole array is the Schrodinger window (``psi = 0`` outside); crop it around the
        dots first (:func:`qdlib.states.schrodinger.crop_window`, or use
        :func:`qdlib.states.window.potential_at_pitch`).
    centres_nm
        ``(N, 2)`` guesses ``(x, y)`` of the dot centres (nm); each must lie in the basin
        of its own well, within 50 nm of its minimum.
    material
        Effective mass and permittivity (units ``a_B*``, ``Ry*``; Coulomb ``2/r`` in Ry*).
    settings
        Method, basis, Coulomb integral and well width (:class:`HubbardSettings`; its
        ``margin_nm`` is not used here: ``potential`` is the window).
    seed
        Seed of vegas. One generator serves the dots in turn, so a call is reproducible, and
        the same seed across calls (a table, a study) gives common random numbers: ``U``
        varies smoothly with the potential instead of by independent noise.

    Returns
    -------
    HubbardParameters

    Raises
    ------
    InvalidModel
        The potential holds no ``N``-site model of the dots (no well near a centre, two
        centres in one well, a well at the window edge, or a dot whose ground orbital has
        less than ``settings.min_projection_weight`` of its weight in the span of the ``N``
        lowest states): its ``verdict`` says which. :func:`qdlib.states.sites.site_model`
        returns the verdict without raising.
    ValueError
        Malformed potential (NaN, wrong dims, non-uniform grid) or centres, or a bad option.
    """
    method, coulomb, neval = settings.method, settings.coulomb, settings.neval
    well_width_nm = settings.well_width_nm
    model = site_model(potential, centres_nm, material=material, settings=settings)
    dots, oscillators = model.require(), model.oscillators
    h = grid_spacing_nm(potential)
    n = len(oscillators)
    U, U_sdev = np.empty(n), np.zeros(n)
    rng = np.random.default_rng(seed)
    for i, w in enumerate(dots.orbitals):
        if coulomb == "vegas":
            res = coulomb_vegas(w, h, well_width_nm, material, neval=int(neval), seed=rng)
            U[i], U_sdev[i] = res.mean_meV, res.sdev_meV
        else:
            U[i] = coulomb_fourier(w, h, well_width_nm, material)
    t = dots.t_meV
    J = pair_exchange_meV(dots.e_meV, t, U)
    return HubbardParameters(
        e_meV=_frozen(dots.e_meV),
        t_meV=_frozen(t),
        U_meV=_frozen(U),
        U_sdev_meV=_frozen(U_sdev),
        J_meV=_frozen(J),
        energies_meV=_frozen(dots.energies_meV),
        orbitals=_frozen(dots.orbitals),
        x_nm=_frozen(dots.x_nm),
        y_nm=_frozen(dots.y_nm),
        oscillators=oscillators,
        projection_weight=_frozen(dots.projection_weight),
        verdict=model.verdict,
        method=method,
        coulomb=coulomb,
        well_width_nm=float(well_width_nm),
    )


