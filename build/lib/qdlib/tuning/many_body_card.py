"""The many-body part of a simulator card: the certificate (:mod:`qdlib.hubbard.certificate`)
as the card's JSON block and as Dataset variables.

Per bond ``(i, j)`` of the card: ``t``, ``V``, ``X`` of the extended and the effective model
(the extended also its pair hopping ``(ij|ij)`` and density-assisted hoppings ``(ii|ij)``,
``(jj|ji)``); per dot ``U``. ``J`` and the charge gap are read off the levels
(:func:`qdlib.hubbard.manybody.spin_gap_meV`, :func:`~qdlib.hubbard.manybody.charge_gap_meV`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from qdlib import io
from qdlib.hubbard.certificate import Certificate
from qdlib.hubbard.lattice_model import LatticeModel
from qdlib.hubbard.manybody import charge_gap_meV, spin_gap_meV
from qdlib.io import Variable

__all__ = ["many_body_card", "many_body_dataset"]

_MODELS = ("card", "extended", "effective")


def _bond_values(model: LatticeModel, bonds: np.ndarray) -> dict[str, np.ndarray]:
    i, j = bonds.T
    return {"t_meV": model.t_meV[i, j], "U_meV": model.U_meV, "V_meV": model.V_meV[i, j],
            "X_meV": model.X_meV[i, j]}


def many_body_card(cert: Certificate, bonds: np.ndarray) -> dict[str, Any]:
    """The card's ``many_body`` block (JSON-able): the device's levels (above its ground
    state) with spin and one-band weight, each model's error on them, the models'
    parameters on ``bonds``, ``J`` and the charge gap of each, and the one-band verdict."""
    n_spin = cert.one_band.n_spin
    ext = cert.extended_model
    i, j = np.asarray(bonds, dtype=int).T
    block: dict[str, Any] = {
        "n_orbitals": cert.n_orbitals,
        "n_electrons": cert.device.n_electrons,
        "ground_meV": float(cert.device.energies_meV[0]),
        "levels_meV": cert.excitations_meV("device"),
        "spin": cert.device.spin,
        "one_band_weight": cert.device.one_band_weight,
        "J_meV": spin_gap_meV(cert.device),
        "charge_gap_meV": charge_gap_meV(cert.device, n_spin),
        "one_band_holds": cert.one_band.holds,
        "one_band_reason": cert.one_band.reason,
        "min_one_band_weight": cert.min_weight,
        "spin_miss": cert.spin_miss,
        "orbital_overlap": cert.overlap,
    }
    for which in _MODELS:
        levels = cert.levels_of(which)
        block[which] = {
            "levels_meV": cert.excitations_meV(which),
            "spin": levels.spin,
            "error_meV": cert.errors_meV(which),
            "J_meV": spin_gap_meV(levels),
            "charge_gap_meV": charge_gap_meV(levels, n_spin),
        }
    block["extended"].update(_bond_values(ext, bonds))
    block["extended"]["pair_hopping_meV"] = ext.pair_hopping_meV[i, j]
    block["extended"]["assisted_hopping_meV"] = np.stack(
        [ext.assisted_hopping_meV[i, j], ext.assisted_hopping_meV[j, i]], axis=-1)
    block["effective"].update(_bond_values(cert.effective.model, bonds))
    block["effective"]["residual_meV"] = cert.effective.residual_meV
    p = cert.effective.corrections
    block["effective"]["corrections"] = {"t": p[:-3], "U": p[-3], "V": p[-2], "X": p[-1]}
    return io.jsonable(block)


_VARIABLES = {
    "mb_levels": Variable(("mb_level",), "meV", "device many-body levels above its ground state"),
    "mb_spin": Variable(("mb_level",), "1", "total spin S of each device level"),
    "mb_one_band_weight": Variable(("mb_level",), "1", "weight of each device level in the "
                                   "determinants of the N lowest orbitals"),
    "mb_card_error": Variable(("mb_level",), "meV", "card's Hubbard model minus device, "
                              "per matched level (excitation energies)"),
    "mb_extended_error": Variable(("mb_level",), "meV", "extended (Wannier) model minus "
                                  "device, per matched level"),
    "mb_effective_error": Variable(("mb_level",), "meV", "effective model minus device, per "
                                   "matched level"),
    "mb_t_effective": Variable(("bond",), "meV", "effective one-band hopping per bond"),
    "mb_V_effective": Variable(("bond",), "meV", "effective inter-site Coulomb V per bond"),
    "mb_X_effective": Variable(("bond",), "meV", "effective direct exchange per bond"),
    "mb_U_effective": Variable(("mb_dot",), "meV", "effective on-site U per dot"),
    "mb_V_extended": Variable(("bond",), "meV", "inter-site Coulomb (ii|jj) per bond, Wannier"),
    "mb_X_extended": Variable(("bond",), "meV", "direct exchange (ij|ji) per bond, Wannier"),
    "mb_U_extended": Variable(("mb_dot",), "meV", "on-site (ii|ii) per dot, Wannier"),
    "mb_one_band_holds": Variable((), "1", "1 where a one-band model holds for the device's "
                                  "levels (the reason in mb_one_band_reason)"),
    "mb_one_band_reason": Variable((), "1", "why a one-band model does not hold (empty: it "
                                   "does)"),
    "mb_J": Variable((), "meV", "device's lowest level of another spin than its ground state"),
    "mb_charge_gap": Variable((), "meV", "device's first level above the spin multiplets"),
    "mb_effective_residual": Variable((), "meV", "rms of the effective model's fit to the "
                                      "device's one-band levels"),
    "mb_n_orbitals": Variable((), "1", "grid orbitals of the CI"),
    "mb_level": Variable(("mb_level",), "1", "device many-body level"),
    "mb_dot": Variable(("mb_dot",), "1", "dot of the many-body certificate"),
}


def many_body_dataset(cert: Certificate, bonds: np.ndarray) -> xr.Dataset:
    """The certificate's arrays (dims ``mb_level``, ``mb_dot`` and the card's ``bond``; the
    verdict, ``J``, the charge gap and the fit's residual as scalars)."""
    eff = _bond_values(cert.effective.model, bonds)
    ext = _bond_values(cert.extended_model, bonds)
    data = {
        "mb_levels": cert.excitations_meV("device"),
        "mb_spin": cert.device.spin,
        "mb_one_band_weight": cert.device.one_band_weight,
        **{f"mb_{w}_error": cert.errors_meV(w) for w in _MODELS},
        "mb_t_effective": eff["t_meV"], "mb_V_effective": eff["V_meV"],
        "mb_X_effective": eff["X_meV"], "mb_U_effective": eff["U_meV"],
        "mb_V_extended": ext["V_meV"], "mb_X_extended": ext["X_meV"],
        "mb_U_extended": ext["U_meV"],
        "mb_one_band_holds": int(cert.one_band.holds),
        "mb_one_band_reason": cert.one_band.reason,
        "mb_J": spin_gap_meV(cert.device),
        "mb_charge_gap": charge_gap_meV(cert.device, cert.one_band.n_spin),
        "mb_effective_residual": cert.effective.residual_meV,
        "mb_n_orbitals": cert.n_orbitals,
        "mb_level": np.arange(len(cert.device.energies_meV)),
        "mb_dot": np.arange(cert.n_sites),
    }
    return io.build_dataset(_VARIABLES, data)
