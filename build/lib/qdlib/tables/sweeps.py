"""``e``, ``t``, ``U`` and ``J`` of a chain swept over pitch and barrier voltage (paper Fig. 3).

:func:`table_vs_pitch` and :func:`table_vs_barrier` return Datasets whose variables and
coordinates all carry ``units`` and ``long_name``; a pitch with no valid ``N``-site model is
kept with ``valid = 0`` and NaN parameters.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib.electrostatics.pitch import (
    PITCH_REALISATION,
    Units,
    gate_names,
    realisation,
)
from qdlib.electrostatics.potential import Voltages, voltage_vector
from qdlib.hubbard.model import hubbard_parameters
from qdlib.io import Variable, build_dataset
from qdlib.material import Material
from qdlib.states.lcho import (
    WellError,
)
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings, site_model
from qdlib.states.window import potential_at_pitch

if TYPE_CHECKING:  # only the tables' optional argument; importing it would load the solver
    from qdlib.hubbard.screening import DeviceElectrostatics

__all__ = [
    "barrier_sweep",
    "table_vs_barrier",
    "table_vs_pitch",
]


CHAIN_COORDS = {
    "pitch": Variable(("pitch",), "nm", "dot pitch a"),
    "bond": Variable(("bond",), "1", "bond k between dots k and k+1"),
    "dot": Variable(("dot",), "1", "dot index along the chain"),
    "level": Variable(("level",), "1", "single-particle level"),
}
"""The coordinates of the tables below; each function fills those its variables use."""


_PB, _PD = ("pitch", "bond"), ("pitch", "dot")


_PITCH_VARIABLES = {
    "t": Variable(_PB, "meV", "hopping t between dots k and k+1"),
    "J": Variable(_PB, "meV", "exchange J of the bond's two-site Hubbard model"),
    "U_over_t": Variable(_PB, "1", "U/|t| with U the harmonic mean of the bond's two dots"),
    "U": Variable(_PD, "meV", "on-site Coulomb energy U"),
    "U_sdev": Variable(_PD, "meV", "Monte Carlo standard deviation of U"),
    "U_screened": Variable(
        _PD, "meV",
        "on-site U in the device's electrostatics (qdlib.hubbard.screening); NaN: not computed",
    ),
    "U_screened_over_t": Variable(_PB, "1", "U/|t| with the bond's harmonic mean of U_screened"),
    "e": Variable(_PD, "meV", "on-site energy e"),
    "x_dot": Variable(_PD, "nm", "fitted x of the well bottom"),
    "energy": Variable(("pitch", "level"), "meV", "lowest single-particle levels"),
    "valid": Variable(("pitch",), "1", "the N-site model holds (wells, projection weights)"),
    **CHAIN_COORDS,
}
"""The variables of :func:`table_vs_pitch`."""


_VPB = ("barrier_voltage", "pitch", "bond")


_BARRIER_VARIABLES = {
    "abs_t": Variable(_VPB, "meV", "magnitude of the hopping |t| between dots k and k+1"),
    "t": Variable(_VPB, "meV", "hopping t between dots k and k+1"),
    "e": Variable(("barrier_voltage", "pitch", "dot"), "meV", "on-site energy e"),
    "valid": Variable(
        ("barrier_voltage", "pitch"), "1", "the N-site model holds (wells, projection weights)"
    ),
    # table_vs_barrier names the gate in the long name
    "barrier_voltage": Variable(("barrier_voltage",), "V", "voltage on the barrier gate"),
    **CHAIN_COORDS,
}
"""The variables of :func:`table_vs_barrier`."""


def table_vs_pitch(
    unit: Units,
    voltages: Voltages,
    pitches_nm: ArrayLike,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    seed: int = 0,
    electrostatics: DeviceElectrostatics | None = None,
) -> xr.Dataset:
    """Hubbard parameters against the pitch ``a`` (paper Fig. 3a, b), at fixed voltages.

    Every bond gets the same pitch ``a`` (gates re-placed with a stack for ``unit``, else
    translation of the nominal potential: :func:`potential_at_pitch`). A pitch
    where the wells are missing or merged (:class:`WellError`) gives NaN and
    ``valid = False``, its reason in the ``failures`` attribute.

    Parameters
    ----------
    unit, voltages, centres_nm, material
        As in :func:`potential_at_pitch`.
    pitches_nm
        ``(n_pitch,)`` pitches (nm), each > 0.
    settings, seed
        As in :func:`hubbard_parameters` (the same seed at every pitch); ``settings.margin_nm``
        is the window.
    electrostatics
        The design's image charges (:mod:`qdlib.hubbard.screening`) for ``U_screened``, each orbital
        moved back under its own gates; ``None``: ``U_screened`` is NaN.

    Returns
    -------
    xarray.Dataset
        dims ``pitch``, ``dot``, ``bond`` (bond ``k`` joins dots ``k`` and ``k + 1``),
        ``level``; variables ``t``, ``J``, ``U_over_t`` (``U_k k+1 / |t|`` with the harmonic
        mean ``U`` of the bond, so ``J = 4 |t| / (U/t)``), ``U``, ``U_sdev``, ``U_screened``
        and ``U_screened_over_t``, ``e``, ``x_dot``, ``energy``, ``valid``.
    """
    pitches = positive_1d(pitches_nm, "pitches_nm")
    margin_nm = settings.margin_nm
    n = np.asarray(centres_nm, dtype=float).shape[0]
    t, J = (np.full((pitches.size, n - 1), np.nan) for _ in range(2))
    U, U_sdev, U_screened, e, x_dot, energy = (np.full((pitches.size, n), np.nan) for _ in range(6))
    valid = np.zeros(pitches.size, dtype=bool)
    failures = []
    for p, a in enumerate(pitches):
        moved = potential_at_pitch(
            unit,
            voltages,
            centres_nm=centres_nm,
            material=material,
            pitch_nm=float(a),
            margin_nm=margin_nm,
        )
        try:
            hub = hubbard_parameters(
                moved.potential,
                centres_nm=moved.centres_nm,
                material=material,
                settings=settings,
                seed=seed,
            )
        except WellError as err:
            failures.append(f"pitch {a} nm: {err}")
            continue
        valid[p] = True
        t[p], J[p] = bond_elements(hub.t_meV), bond_elements(hub.J_meV)
        U[p], U_sdev[p], e[p] = hub.U_meV, hub.U_sdev_meV, hub.e_meV
        x_dot[p], energy[p] = hub.centres_nm[:, 0], hub.energies_meV
        if electrostatics is not None:
            U_screened[p] = electrostatics.screened_U(
                hub.orbitals,
                hub.x_nm,
                hub.y_nm,
                material=material,
                shift_nm=np.asarray(centres_nm, dtype=float) - moved.centres_nm,
            ).U_meV
    U_bond = 2 / (1 / U[:, :-1] + 1 / U[:, 1:])
    U_screened_bond = 2 / (1 / U_screened[:, :-1] + 1 / U_screened[:, 1:])
    data = {
        "t": t,
        "J": J,
        "U_over_t": U_bond / np.abs(t),
        "U": U,
        "U_sdev": U_sdev,
        "U_screened": U_screened,
        "U_screened_over_t": U_screened_bond / np.abs(t),
        "e": e,
        "x_dot": x_dot,
        "energy": energy,
        "valid": valid,
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
        "level": np.arange(n),
    }
    attrs = table_settings(settings, unit) | {
        "coulomb": settings.coulomb,
        "well_width_nm": float(settings.well_width_nm),
        "neval": int(settings.neval),
        "seed": int(seed),
        "failures": "; ".join(failures),
    }
    return build_dataset(_PITCH_VARIABLES, data, attrs=attrs)


def table_vs_barrier(
    unit: Units,
    base_voltages: Voltages,
    barrier_gate: str,
    barrier_values_V: ArrayLike,
    pitches_nm: ArrayLike,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> xr.Dataset:
    """``|t|`` against one barrier voltage for several pitches (paper Fig. 3c, d).

    Single-particle only (no ``U``). Points without one separate well a dot give NaN and
    ``valid = False``.

    Parameters
    ----------
    unit, centres_nm, material
        As in :func:`potential_at_pitch`.
    base_voltages
        Voltages of every gate (V); ``barrier_gate``'s value is replaced by the sweep.
    barrier_gate
        Name of the swept gate.
    barrier_values_V
        ``(n_v,)`` its voltages (V).
    pitches_nm
        ``(n_pitch,)`` pitches (nm), each > 0, applied to every bond.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``margin_nm`` (the window); no Coulomb
        integral.

    Returns
    -------
    xarray.Dataset
        dims ``barrier_voltage``, ``pitch``, ``bond``, ``dot``; variables ``abs_t``, ``t``,
        ``e``, ``valid``.
    """
    margin_nm = settings.margin_nm
    names, base, values, pitches, g = barrier_sweep(unit, base_voltages, barrier_gate,
                                                   barrier_values_V, pitches_nm)
    n = np.asarray(centres_nm, dtype=float).shape[0]
    t = np.full((values.size, pitches.size, n - 1), np.nan)
    e = np.full((values.size, pitches.size, n), np.nan)
    valid = np.zeros((values.size, pitches.size), dtype=bool)
    failures = []
    for i, v in enumerate(values):
        z = base.copy()
        z[g] = v
        for p, a in enumerate(pitches):
            moved = potential_at_pitch(
                unit,
                z,
                centres_nm=centres_nm,
                material=material,
                pitch_nm=float(a),
                margin_nm=margin_nm,
            )
            model = site_model(moved.potential, moved.centres_nm, material=material,
                               settings=settings)
            if not model.verdict.valid:
                failures.append(f"{barrier_gate} = {v} V, pitch {a} nm: {model.verdict.reason}")
                continue
            valid[i, p] = True
            t[i, p], e[i, p] = bond_elements(model.dots.t_meV), model.dots.e_meV
    data = {
        "abs_t": np.abs(t),
        "t": t,
        "e": e,
        "valid": valid,
        "barrier_voltage": values,
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
    }
    table = dict(_BARRIER_VARIABLES)
    table["barrier_voltage"] = replace(
        table["barrier_voltage"], long_name=f"voltage on barrier gate {barrier_gate}"
    )
    attrs = table_settings(settings, unit) | {
        "barrier_gate": barrier_gate,
        "base_voltages_V": base.tolist(),
        "gates": names,
        "failures": "; ".join(failures),
    }
    return build_dataset(table, data, attrs=attrs)


def barrier_sweep(
    unit: Units,
    base_voltages: Voltages,
    barrier_gate: str,
    barrier_values_V: ArrayLike,
    pitches_nm: ArrayLike,
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, int]:
    """A barrier sweep's inputs, checked: the gate names, the base voltage vector, the
    barrier's values, the pitches and the barrier's index among the gates."""
    names = gate_names(unit)
    if barrier_gate not in names:
        raise KeyError(f"no gate named {barrier_gate!r}; gates are {names}")
    base = voltage_vector(names, base_voltages)
    values = np.asarray(barrier_values_V, dtype=float)
    if values.ndim != 1 or values.size < 1 or not np.all(np.isfinite(values)):
        raise ValueError(f"barrier_values_V must be a finite 1D array, got {values!r}")
    pitches = positive_1d(pitches_nm, "pitches_nm")
    return names, base, values, pitches, names.index(barrier_gate)


def bond_elements(matrix: np.ndarray) -> np.ndarray:
    """Nearest-neighbour elements ``M_k,k+1`` of an ``(N, N)`` matrix."""
    return np.diagonal(matrix, offset=1).copy()


def chain_centres(n: int, pitch_nm: float) -> np.ndarray:
    """Dot centres of the model chain: ``x_j = (j - (N - 1)/2) a``, ``y = 0``."""
    return np.column_stack([(np.arange(n) - (n - 1) / 2) * pitch_nm, np.zeros(n)])


def positive_1d(values: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"{name} must be a 1D array of finite values > 0, got {values!r}")
    return a


def table_settings(
    settings: HubbardSettings, unit: Units | None = None, method: str | None = None
) -> dict[str, object]:
    realised = {} if unit is None else {
        "pitch_method": realisation(unit),
        "pitch_realisation": PITCH_REALISATION[realisation(unit)],
    }
    return realised | {
        "method": method or settings.method,
        "n_shell": int(settings.n_shell),
        "fd_order": int(settings.fd_order),
        "window_margin_nm": float(settings.margin_nm),
        "min_projection_weight": float(settings.min_projection_weight),
    }
