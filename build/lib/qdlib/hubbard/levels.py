"""On-site levels of the dots and their lever arms on every gate.

:func:`onsite_levels` gives ``e_i`` and the first-order lever arms ``de_i/dV_g =
<w_i| q phi_g |w_i>`` (Hellmann-Feynman on the dot orbitals); :func:`density_lever_arms` and
:func:`lever_arms` are the same for any density and for a tuned point of a design.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib._util import attrs as _attrs
from qdlib._util import read_only as _frozen
from qdlib.electrostatics.pitch import Units, at_pitch, gate_names
from qdlib.electrostatics.potential import Voltages, grid_spacing_nm
from qdlib.electrostatics.translation import translate_pitch
from qdlib.material import Material
from qdlib.states.lcho import (
    fit_oscillators,
    lcho_basis,
    lcho_matrices,
)
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings, site_model
from qdlib.states.window import potential_at_pitch

__all__ = [
    "OnSite",
    "density_lever_arms",
    "lever_arms",
    "onsite_levels",
]


@dataclass(frozen=True, eq=False)
class OnSite:
    """On-site energies of the dots and their first-order lever arms (:func:`onsite_levels`).

    Attributes
    ----------
    e_meV
        ``(N,)`` on-site energies (meV).
    arms_meV_per_V
        ``(N, n_gate)`` ``d e_i / d Z_g`` (meV/V) for the requested gates.
    projection_weight
        ``(N,)`` as in :class:`qdlib.hubbard.model.HubbardParameters`.
    source
        ``"wannier"``: ``e_i = h_ii`` of the Wannier-like orbitals (the Hubbard model's);
        ``"oscillator"``: ``<phi_i|H|phi_i>`` of each dot's fitted ``(0, 0)`` oscillator
        orbital, defined whatever the lowest states are (a coarse level for dots so
        detuned that the Wannier construction does not hold).
    """

    e_meV: np.ndarray
    arms_meV_per_V: np.ndarray
    projection_weight: np.ndarray
    source: str


def onsite_levels(
    unit: Units,
    voltages: Voltages,
    *,
    gates: Sequence[str],
    centres_nm: ArrayLike,
    material: Material,
    pitch_nm: float | Sequence[float] | None = None,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    source: str = "wannier",
) -> OnSite:
    """On-site energies and lever arms ``d e_i / d Z_g = <w_i| q phi_g |w_i>`` (meV/V).

    ``source="wannier"`` uses the Hubbard model's orbitals (:func:`lever_arms`; raises
    :class:`qdlib.states.lcho.WellError` where the model does not hold); ``"oscillator"`` the fitted
    ``(0, 0)`` orbitals ``phi_i``, normalised on the grid, with ``e_i = <phi_i|H|phi_i>`` (raises
    only for missing wells). No Coulomb integral either way.
    """
    if source not in ("wannier", "oscillator"):
        raise ValueError(f"source must be 'wannier' or 'oscillator', got {source!r}")
    names = gate_names(unit)
    unknown = sorted(set(gates) - set(names))
    if unknown:
        raise KeyError(f"no gate named {unknown}; gates are {names}")
    moved = potential_at_pitch(
        unit,
        voltages,
        centres_nm=centres_nm,
        material=material,
        pitch_nm=pitch_nm,
        margin_nm=settings.margin_nm,
    )
    h = grid_spacing_nm(moved.potential)
    x = moved.potential.coords["x"].values
    y = moved.potential.coords["y"].values
    if source == "wannier":
        dots = site_model(moved.potential, moved.centres_nm, material=material,
                          settings=settings).require()
        e, weight, density = dots.e_meV, dots.projection_weight, dots.orbitals**2 * h * h
    else:
        oscillators = fit_oscillators(moved.potential, moved.centres_nm, material=material)
        phi, _ = lcho_basis(oscillators, x, y, n_shell=0, material=material)
        H, S = lcho_matrices(moved.potential, phi, material=material, fd_order=settings.fd_order)
        e = np.diag(H) / np.diag(S)
        density = phi**2 * h * h / np.diag(S)[:, None, None]
        weight = np.full(len(e), np.nan)
    arms = density_lever_arms(unit, density, x, y, gates=gates, material=material,
                              centres_nm=centres_nm, pitch_nm=pitch_nm)
    return OnSite(
        e_meV=_frozen(np.asarray(e, dtype=float)),
        arms_meV_per_V=_frozen(arms),
        projection_weight=_frozen(np.asarray(weight, dtype=float)),
        source=source,
    )


def density_lever_arms(
    unit: Units,
    density: np.ndarray,
    x_nm: np.ndarray,
    y_nm: np.ndarray,
    *,
    gates: Sequence[str],
    material: Material,
    centres_nm: ArrayLike | None = None,
    pitch_nm: float | Sequence[float] | None = None,
) -> np.ndarray:
    """``(N, n_gate)`` first-order lever arms ``q sum_nodes rho_i phi_g`` (meV/V) of the dot
    densities ``density`` (``(N, ny, nx)``, each summing to 1 on the window's nodes
    ``x_nm``, ``y_nm``: ``h^2 w_i^2`` of the orbitals). With ``pitch_nm`` each ``phi_g`` is
    at that pitch like the potential (:func:`potential_at_pitch`; ``centres_nm`` the nominal
    centres)."""
    window = {"x": x_nm, "y": y_nm}
    unit, centres_nm, pitch_nm = at_pitch(unit, centres_nm, pitch_nm)
    arms = np.empty((density.shape[0], len(gates)))
    for k, g in enumerate(gates):
        phi_g = unit["phi"].sel(gate=g).transpose("y", "x")
        phi_g = xr.DataArray(phi_g.values, dims=("y", "x"), coords={"y": phi_g.y, "x": phi_g.x})
        if pitch_nm is not None:
            phi_g = translate_pitch(phi_g, centres_nm, pitch_nm).potential
        qphi = material.charge_sign * 1e3 * phi_g.sel(window).values  # meV per V
        arms[:, k] = np.tensordot(density, qphi, axes=2)
    return arms


def lever_arms(
    unit: Units,
    voltages: Voltages,
    *,
    centres_nm: ArrayLike,
    material: Material,
    gates: Sequence[str] | None = None,
    pitch_nm: float | Sequence[float] | None = None,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> xr.DataArray:
    """Lever arms ``d e_i / d Z_g`` (meV/V) of every dot ``i`` and gate ``g``, first order.

    ``H(Z) = T + q (phi_0 + sum_g Z_g phi_g)`` is affine in the voltages, so first-order
    perturbation theory in the dot orbitals gives

    .. math::

        \\frac{\\partial e_i}{\\partial Z_g} \\approx \\langle w_i | q \\phi_g | w_i \\rangle
        = q\\, h^2 \\sum_{\\mathrm{nodes}} w_i^2 \\phi_g ,

    one weighted sum a gate, no further solve. It neglects the rotation of the orbitals
    within the span of the ``N`` lowest states, ``2 t_ij <d w_i / dZ_g | w_j>`` (of the order
    of ``t`` times the change of the dots' mixing angle a volt; zero for an isolated dot),
    and the drift of the fitted ``(0, 0)`` orbitals that define ``w_i``. Measured against
    central differences of ``e_i`` (``tests/test_hubbard.py``): within 3e-4 of the largest
    arm with ``t`` comparable to the detuning. Translation and the stack's spline are linear,
    so at a pitch the ``phi_g`` at that pitch are used.

    Parameters
    ----------
    unit, voltages, centres_nm, material, pitch_nm
        As in :func:`potential_at_pitch`.
    gates
        Gates to report, in this order; all gates of ``unit`` by default.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``margin_nm`` (the window).

    Returns
    -------
    xarray.DataArray
        dims ``("dot", "gate")`` in meV/V. Negative for an electron under its plunger: a more
        positive plunger lowers the level (the conventional lever arm is
        ``alpha = -(d e / d Z) / e``, in eV/V).
    """
    names = gate_names(unit)
    chosen = names if gates is None else [str(g) for g in gates]
    levels = onsite_levels(
        unit,
        voltages,
        gates=chosen,
        centres_nm=centres_nm,
        material=material,
        pitch_nm=pitch_nm,
        settings=settings,
    )
    arms = levels.arms_meV_per_V
    return xr.DataArray(
        arms,
        dims=("dot", "gate"),
        coords={
            "dot": ("dot", np.arange(arms.shape[0]), _attrs("1", "dot index along the chain")),
            "gate": ("gate", chosen, _attrs("1", "gate name")),
        },
        name="lever_arm",
        attrs=_attrs("meV/V", "first-order lever arm d e_i / d Z_g of the dot level"),
    )
