"""Tables of the many-body certificate: the effective model over barrier voltage and pitch,
and the certificate's convergence in the orbitals ``M`` and the grid spacing ``h``.

:func:`effective_vs_barrier` certifies (:func:`qdlib.hubbard.certificate.certify`) the
two-dot model of a design at every barrier voltage and pitch of its barrier sweep and sets the
card's ``t`` and ``U`` beside the effective model's ``t``, ``U``, ``V`` and the device's ``J``
and charge gap: the table the default effective ``U`` targets are chosen from.

:func:`certificate_convergence` solves the certificate of one potential for several ``M`` and
spacings: the potential is interpolated (bicubic) onto grids of ``h / r`` for each refinement
``r``, and the Hubbard parameters recomputed there, so ``h`` enters the orbitals, the
integrals and the card's Wannier orbitals alike.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy import interpolate

from qdlib.electrostatics.pitch import Units
from qdlib.electrostatics.potential import Voltages, grid_spacing_nm
from qdlib.hubbard.certificate import Certificate, ManyBodySettings, certify
from qdlib.hubbard.manybody import charge_gap_meV, spin_gap_meV
from qdlib.hubbard.model import hubbard_parameters
from qdlib.io import Variable, build_dataset
from qdlib.material import Material
from qdlib.states.lcho import WellError
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tables.sweeps import barrier_sweep, table_settings

__all__ = ["certificate_convergence", "effective_vs_barrier"]

_P = ("barrier_voltage", "pitch")
_PD = (*_P, "dot")
_EFFECTIVE_VARIABLES = {
    "abs_t_card": Variable(_P, "meV", "|t| of the card's (single-particle) model"),
    "U_card": Variable(_PD, "meV", "on-site U of the card's model"),
    "abs_t_effective": Variable(_P, "meV", "|t| of the effective model"),
    "U_effective": Variable(_PD, "meV", "on-site U of the effective model"),
    "V_effective": Variable(_P, "meV", "inter-site V of the effective model"),
    "J_device": Variable(_P, "meV", "singlet-triplet splitting of the device (CI)"),
    "J_card": Variable(_P, "meV", "singlet-triplet splitting of the card's model"),
    "charge_gap_device": Variable(_P, "meV", "first charge excitation of the device (CI)"),
    "charge_gap_card": Variable(_P, "meV", "first charge excitation of the card's model"),
    "residual": Variable(_P, "meV", "rms of the effective model's fit"),
    "one_band": Variable(_P, "1", "a one-band model holds (0/1)"),
    "valid": Variable(_P, "1", "the two-site model holds (0/1)"),
    "barrier_voltage": Variable(("barrier_voltage",), "V", "voltage on the swept barrier"),
    "pitch": Variable(("pitch",), "nm", "dot pitch"),
    "dot": Variable(("dot",), "1", "dot"),
}


def _row(cert: Certificate) -> dict[str, float | np.ndarray]:
    n_spin = cert.one_band.n_spin
    eff, card = cert.effective.model, cert.card
    return {
        "abs_t_effective": abs(eff.t_meV[0, 1]),
        "U_effective": eff.U_meV,
        "V_effective": eff.V_meV[0, 1],
        "J_device": spin_gap_meV(cert.device),
        "J_card": spin_gap_meV(card),
        "charge_gap_device": charge_gap_meV(cert.device, n_spin),
        "charge_gap_card": charge_gap_meV(card, n_spin),
        "residual": cert.effective.residual_meV,
        "one_band": float(cert.one_band.holds),
    }


def effective_vs_barrier(
    unit: Units,
    base_voltages: Voltages,
    barrier_gate: str,
    barrier_values_V: ArrayLike,
    pitches_nm: ArrayLike,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings,
    manybody: ManyBodySettings,
) -> xr.Dataset:
    """The card's and the effective model of two dots over a barrier sweep (module
    docstring); ``U`` by the deterministic Fourier quadrature. Points without a valid
    two-site model keep ``valid = 0`` and NaN; where no one-band model holds (``one_band = 0``)
the effective model's values are NaN."""
    names, base, values, pitches, g = barrier_sweep(unit, base_voltages, barrier_gate,
                                                   barrier_values_V, pitches_nm)
    settings = replace(settings, coulomb="fourier")
    shape = (values.size, pitches.size)
    data: dict[str, np.ndarray] = {
        k: np.full((*shape, 2) if v.dims == _PD else shape, np.nan)
        for k, v in _EFFECTIVE_VARIABLES.items() if v.dims in (_P, _PD)
    }
    data["valid"] = np.zeros(shape)
    for i, v in enumerate(values):
        z = base.copy()
        z[g] = v
        for p, a in enumerate(pitches):
            moved = potential_at_pitch(unit, z, centres_nm=centres_nm, material=material,
                                       pitch_nm=float(a), margin_nm=settings.margin_nm)
            try:
                hp = hubbard_parameters(moved.potential, centres_nm=moved.centres_nm,
                                        material=material, settings=settings)
            except WellError:
                continue
            cert = certify(moved.potential, hp, material=material, fd_order=settings.fd_order,
                           settings=manybody)
            row = {"abs_t_card": abs(hp.t_meV[0, 1]), "U_card": hp.U_meV, **_row(cert)}
            if not cert.one_band.holds:  # the effective model then stands for nothing
                for key in ("abs_t_effective", "U_effective", "V_effective"):
                    row[key] = np.nan
            for key, value in row.items():
                data[key][i, p] = value
            data["valid"][i, p] = 1
    data.update(barrier_voltage=values, pitch=pitches, dot=np.arange(2))
    attrs = table_settings(settings, unit) | {
        "barrier_gate": barrier_gate, "base_voltages_V": base.tolist(), "gates": names,
        "n_orbitals": manybody.orbitals_for(2),
    }
    return build_dataset(_EFFECTIVE_VARIABLES, data, attrs=attrs)


def refined(potential: xr.DataArray, factor: int) -> xr.DataArray:
    """``potential`` (meV, dims ``y``, ``x``) on a grid ``factor`` times finer (bicubic)."""
    if factor == 1:
        return potential
    x, y = potential["x"].values, potential["y"].values
    h = grid_spacing_nm(potential) / factor
    xf = x[0] + h * np.arange((len(x) - 1) * factor + 1)
    yf = y[0] + h * np.arange((len(y) - 1) * factor + 1)
    spline = interpolate.RectBivariateSpline(y, x, potential.transpose("y", "x").values,
                                             kx=3, ky=3)
    return xr.DataArray(spline(yf, xf), coords={"y": yf, "x": xf}, dims=("y", "x"),
                        attrs=potential.attrs)


_C = ("refinement", "n_orbitals")
_CONVERGENCE_VARIABLES = {
    "levels": Variable((*_C, "mb_level"), "meV", "device levels above its ground state"),
    "spin": Variable((*_C, "mb_level"), "1", "total spin S of each level"),
    "J_device": Variable(_C, "meV", "device's lowest level of another spin"),
    "charge_gap_device": Variable(_C, "meV", "device's first charge excitation"),
    "U_effective": Variable(_C, "meV", "effective U, mean over the dots"),
    "abs_t_effective": Variable(_C, "meV", "effective |t|, mean over the bonds"),
    "spacing": Variable(("refinement",), "nm", "grid spacing h"),
    "refinement": Variable(("refinement",), "1", "h of the window over h"),
    "n_orbitals": Variable(("n_orbitals",), "1", "grid orbitals M of the CI"),
    "mb_level": Variable(("mb_level",), "1", "device many-body level"),
}


def certificate_convergence(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    *,
    material: Material,
    settings: HubbardSettings,
    manybody: ManyBodySettings,
    n_orbitals: ArrayLike,
    refinements: ArrayLike = (1, 2),
    bonds: ArrayLike = ((0, 1),),
) -> xr.Dataset:
    """The certificate of ``potential``'s dots (guesses ``centres_nm``) for every ``M`` of
    ``n_orbitals`` and every grid ``h / r`` of ``refinements`` (module docstring)."""
    ms = [int(m) for m in np.atleast_1d(n_orbitals)]
    rs = [int(r) for r in np.atleast_1d(refinements)]
    if min(rs) < 1:
        raise ValueError(f"refinements must be integers >= 1, got {rs}")
    settings = replace(settings, coulomb="fourier")
    i, j = np.asarray(bonds, dtype=int).reshape(-1, 2).T
    k = manybody.levels_for(len(np.atleast_2d(centres_nm)))
    data = {key: np.full((len(rs), len(ms), k) if "mb_level" in v.dims else
                         (len(rs), len(ms)), np.nan)
            for key, v in _CONVERGENCE_VARIABLES.items() if v.dims[:2] == _C}
    spacing = []
    for a, r in enumerate(rs):
        fine = refined(potential, r)
        spacing.append(grid_spacing_nm(fine))
        hp = hubbard_parameters(fine, centres_nm=centres_nm, material=material,
                                settings=settings)
        for b, m in enumerate(ms):
            cert = certify(fine, hp, material=material, fd_order=settings.fd_order,
                           settings=replace(manybody, n_orbitals=m, max_determinants=10**9))
            n_spin = cert.one_band.n_spin
            data["levels"][a, b] = cert.excitations_meV("device")
            data["spin"][a, b] = cert.device.spin
            data["J_device"][a, b] = spin_gap_meV(cert.device)
            data["charge_gap_device"][a, b] = charge_gap_meV(cert.device, n_spin)
            data["U_effective"][a, b] = float(np.mean(cert.effective.model.U_meV))
            data["abs_t_effective"][a, b] = float(np.mean(np.abs(
                cert.effective.model.t_meV[i, j])))
    data.update(spacing=np.array(spacing), refinement=np.array(rs), n_orbitals=np.array(ms),
                mb_level=np.arange(k))
    return build_dataset(_CONVERGENCE_VARIABLES, data)
