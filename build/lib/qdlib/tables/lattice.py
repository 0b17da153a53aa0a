"""Hubbard parameters of a dot array read on its lattice: t on every bond and diagonal, U, e.

For gate voltages on an array design (:mod:`qdlib.layouts.arrays`) the ``N``-site model of all its
dots
(:func:`qdlib.hubbard.model.hubbard_parameters`, validity checked) gives the full matrix ``t_ij``.
Here it is read on the lattice (:func:`qdlib.layouts.arrays.array_bonds`,
:func:`qdlib.layouts.arrays.diagonal_pairs`): ``t`` and the two-site exchange ``J`` of every
nearest-neighbour bond, ``t`` of every diagonal (next-nearest) pair, and per dot ``e``,
``U``, the projection weight and the first-order lever arms ``d e_i / d V_g`` (meV/V) of
every gate, the on-site rows of the virtual-gate matrix (as :func:`qdlib.hubbard.levels.lever_arms`,
from the same orbitals).

Geometry: the design as drawn. A line of dots changes pitch by translating its potential
(:mod:`qdlib.electrostatics.translation`); a 2D array has no such shortcut, its other pitches are
other designs with the gates re-placed.

:func:`lattice_vs_barrier` sweeps the barrier gates of the bonds together, the plaquette's
analogue of the paper's Fig. 3c: ``|t|`` against the inner-barrier voltage, with the plungers
corrected at every point to equal on-site energies (virtual gates) if asked. A point without
a valid ``N``-site model (:class:`qdlib.states.lcho.WellError`, or plungers that cannot be
equalised) is NaN with ``valid = False`` and its reason in the ``failures`` attribute.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib.electrostatics.potential import voltage_vector
from qdlib.hubbard.levels import OnSite, density_lever_arms, onsite_levels
from qdlib.hubbard.model import HubbardParameters, hubbard_parameters
from qdlib.hubbard.virtual_gates import EqualiseError, equalise_plungers
from qdlib.io import Variable, build_dataset
from qdlib.layouts.arrays import array_bonds, diagonal_pairs, tuned_gates
from qdlib.material import Material
from qdlib.states.lcho import WellError
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings
from qdlib.states.window import potential_at_pitch

__all__ = ["lattice_vs_barrier", "row_voltages", "swept_barriers"]

_B, _D = ("barrier_voltage", "bond"), ("barrier_voltage", "dot")
_VARIABLES = {
    "t": Variable(_B, "meV", "hopping t of the nearest-neighbour bond"),
    "abs_t": Variable(_B, "meV", "|t| of the nearest-neighbour bond"),
    "J": Variable(_B, "meV", "exchange J of the bond's two-site Hubbard model"),
    "t_diagonal": Variable(
        ("barrier_voltage", "diagonal"), "meV", "hopping t of the diagonal pair"
    ),
    "e": Variable(_D, "meV", "on-site energy"),
    "U": Variable(_D, "meV", "on-site Coulomb energy U"),
    "U_sdev": Variable(_D, "meV", "Monte Carlo standard deviation of U (0: Fourier)"),
    "projection_weight": Variable(_D, "1", "weight of the dot's s-orbital in the N lowest states"),
    "lever_arm": Variable(
        ("barrier_voltage", "dot", "gate"), "meV/V", "first-order lever arm d e_i / d V_g"
    ),
    "plunger_V": Variable(
        _D, "V", "voltage of the dot's plunger (equalised; NaN: the equalisation failed)"
    ),
    "valid": Variable(("barrier_voltage",), "1", "the N-site model holds (1) or not (0)"),
    "bond_dots": Variable(("bond", "end"), "1", "the two dots (row by row) of the bond"),
    "bond_barrier": Variable(("bond",), "1", "barrier gate of the bond"),
    "diagonal_dots": Variable(("diagonal", "end"), "1", "the two dots of the diagonal pair"),
    "barrier_voltage": Variable(("barrier_voltage",), "V", "voltage on every swept barrier"),
    "bond": Variable(("bond",), "1", "nearest-neighbour bond: along the rows, then columns"),
    "diagonal": Variable(("diagonal",), "1", "diagonal (next-nearest) pair"),
    "dot": Variable(("dot",), "1", "dot index, row by row"),
    "gate": Variable(("gate",), "1", "gate name"),
    "end": Variable(("end",), "1", "end of the pair"),
}


def swept_barriers(spec: Mapping[str, object]) -> list[str]:
    """The gates an array design's ``lattice_table`` sweeps: its ``barrier_gates``, else the
    barrier of every bond."""
    table = spec["lattice_table"]
    if table.get("barrier_gates"):
        return list(table["barrier_gates"])
    return [bond.barrier for bond in array_bonds(spec["shape"])]


def row_voltages(table: xr.Dataset, row: int) -> dict[str, float]:
    """Every gate's voltage (V) at ``row`` of a :func:`lattice_vs_barrier` table: the base
    voltages, the swept barriers at the row's value, the plungers at the row's (equalised)
    voltages."""
    voltages = dict(zip(table.attrs["gates"], table.attrs["base_voltages_V"], strict=True))
    value = float(table["barrier_voltage"].values[row])
    voltages |= dict.fromkeys(np.atleast_1d(table.attrs["barrier_gates"]).tolist(), value)
    plungers = table["plunger_V"].values[row]
    voltages |= dict(zip(np.atleast_1d(table.attrs["plunger_gates"]).tolist(),
                         plungers.tolist(), strict=True))
    return {str(g): float(v) for g, v in voltages.items()}


def lattice_vs_barrier(
    unit: xr.Dataset,
    base_voltages: Mapping[str, float] | Sequence[float],
    barrier_gates: Sequence[str],
    barrier_values_V: ArrayLike,
    *,
    shape: Sequence[int],
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    seed: int = 0,
    equalise_tol_meV: float | None = None,
    bounds_V: tuple[float, float] = (-2.0, 2.0),
) -> xr.Dataset:
    """The lattice's Hubbard parameters with ``barrier_gates`` all at each of
    ``barrier_values_V`` (module docstring), the plungers optionally re-equalised.

    Parameters
    ----------
    unit
        Unit potentials of the array design (``phi`` (gate, y, x), ``phi0``).
    base_voltages
        Every gate's voltage (V); the swept gates' values are replaced.
    barrier_gates
        The gates set to the swept value (typically every bond's barrier).
    barrier_values_V
        ``(n_v,)`` their voltages (V), finite.
    shape
        ``(rows, cols)`` of the array; ``centres_nm`` its ``(rows cols, 2)`` dot centres,
        row by row (the design's ``dot_centre_nm``).
    material, settings, seed
        As in :func:`qdlib.hubbard.model.hubbard_parameters`; the same ``seed`` at every point gives
        vegas common random numbers.
    equalise_tol_meV
        If given, at every row the plungers ``P{r}_{c}`` are corrected by the virtual gates
        until the on-site energies agree within it
        (:func:`qdlib.hubbard.virtual_gates.equalise_plungers`),
        starting from the previous row's correction: a larger array's inner dots sit deeper
        than its corners at equal plunger voltages. A row where that fails is invalid and
        the next starts from the last row that succeeded, so a row's outcome can depend on
        the rows before it (the order of ``barrier_values_V``).
    bounds_V
        Box the corrected plungers must stay in (V).

    Returns
    -------
    xarray.Dataset
        dims ``barrier_voltage``, ``bond``, ``diagonal``, ``dot``, ``gate``, ``end``;
        variables as listed in the module's table, every one with ``units`` and
        ``long_name``.

    Raises
    ------
    KeyError
        For a swept gate the design does not have.
    ValueError
        For bad voltages, or centres that do not match ``shape``.
    """
    names, base, values, centres = _checked_sweep(unit, base_voltages, barrier_gates,
                                                  barrier_values_V, centres_nm, shape)
    n = len(centres)
    bonds, diagonals = array_bonds(shape), diagonal_pairs(shape)
    pairs = np.array([b.dots for b in bonds], dtype=int)
    diag = np.array(diagonals, dtype=int).reshape(-1, 2)
    nv, nb, nd = values.size, len(bonds), len(diag)
    out = {
        "t": np.full((nv, nb), np.nan),
        "J": np.full((nv, nb), np.nan),
        "t_diagonal": np.full((nv, nd), np.nan),
        "e": np.full((nv, n), np.nan),
        "U": np.full((nv, n), np.nan),
        "U_sdev": np.full((nv, n), np.nan),
        "projection_weight": np.full((nv, n), np.nan),
        "lever_arm": np.full((nv, n, len(names)), np.nan),
        "plunger_V": np.full((nv, n), np.nan),
    }
    valid = np.zeros(nv, dtype=bool)
    failures = []
    swept = [names.index(g) for g in barrier_gates]
    plunger_gates = list(tuned_gates(shape)[:n])  # P{r}_{c}, row by row
    plungers = [names.index(g) for g in plunger_gates]
    start = base.copy()  # the previous row's corrected plungers: a continuation in the sweep

    def levels(w: np.ndarray, source: str) -> OnSite:
        return onsite_levels(unit, w, gates=plunger_gates, centres_nm=centres,
                             material=material, settings=settings, source=source)

    for i, v in enumerate(values):
        z = start.copy()
        z[swept] = v
        if equalise_tol_meV is not None:
            try:
                z = equalise_plungers(levels, z, plungers, bounds_V=bounds_V,
                                      tol_meV=equalise_tol_meV).voltages_V
            except (EqualiseError, WellError) as err:
                failures.append(f"barriers {v} V: equalising the plungers: {err}")
                continue
            start[plungers] = z[plungers]
        out["plunger_V"][i] = z[plungers]
        window = potential_at_pitch(unit, z, centres_nm=centres, material=material,
                                    margin_nm=settings.margin_nm)
        try:
            hp = hubbard_parameters(window.potential, centres_nm=centres, material=material,
                                    settings=settings, seed=seed)
        except WellError as err:
            failures.append(f"barriers {v} V: {err}")
            continue
        valid[i] = True
        _fill_row(out, i, hp, pairs, diag, unit, material)
    data = out | {
        "abs_t": np.abs(out["t"]),
        "valid": valid,
        "bond_dots": pairs,
        "bond_barrier": [b.barrier for b in bonds],
        "diagonal_dots": diag,
        "barrier_voltage": values,
        "bond": np.arange(nb),
        "diagonal": np.arange(nd),
        "dot": np.arange(n),
        "gate": names,
        "end": np.arange(2),
    }
    attrs = {
        "shape": [int(k) for k in shape],
        "barrier_gates": list(barrier_gates),
        "base_voltages_V": base.tolist(),
        "gates": names,
        "plunger_gates": plunger_gates,
        "pitch_realisation": "the design as drawn (no translation)",
        "equalise_tol_meV": "none" if equalise_tol_meV is None else float(equalise_tol_meV),
        **asdict(settings),
        "failures": "; ".join(failures),
    }
    return build_dataset(_VARIABLES, data, attrs=attrs)


def _checked_sweep(
    unit: xr.Dataset,
    base_voltages: Mapping[str, float] | Sequence[float],
    barrier_gates: Sequence[str],
    barrier_values_V: ArrayLike,
    centres_nm: ArrayLike,
    shape: Sequence[int],
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """The gate names, base voltages, swept values and ``(n, 2)`` centres, checked."""
    names = [str(g) for g in unit["gate"].values]
    unknown = sorted(set(barrier_gates) - set(names))
    if unknown:
        raise KeyError(f"no gate named {unknown}; gates are {names}")
    base = voltage_vector(names, base_voltages)
    values = np.asarray(barrier_values_V, dtype=float)
    if values.ndim != 1 or values.size < 1 or not np.all(np.isfinite(values)):
        raise ValueError(f"barrier_values_V must be a finite 1D array, got {values!r}")
    centres = np.asarray(centres_nm, dtype=float)
    n = int(np.prod(shape))
    if centres.shape != (n, 2):
        raise ValueError(f"an array of shape {list(shape)} has {n} dot centres, got "
                         f"{centres.shape}")
    return names, base, values, centres


def _fill_row(
    out: dict[str, np.ndarray],
    i: int,
    hp: HubbardParameters,
    pairs: np.ndarray,
    diag: np.ndarray,
    unit: xr.Dataset,
    material: Material,
) -> None:
    """Row ``i`` of the table from the array's model ``hp``."""
    out["t"][i], out["J"][i] = hp.t_meV[tuple(pairs.T)], hp.J_meV[tuple(pairs.T)]
    if len(diag):
        out["t_diagonal"][i] = hp.t_meV[tuple(diag.T)]
    out["e"][i], out["U"][i], out["U_sdev"][i] = hp.e_meV, hp.U_meV, hp.U_sdev_meV
    out["projection_weight"][i] = hp.projection_weight
    # From this row's orbitals: a second fit and diagonalisation would give the same.
    h2 = float(hp.x_nm[1] - hp.x_nm[0]) ** 2
    out["lever_arm"][i] = density_lever_arms(unit, hp.orbitals**2 * h2, hp.x_nm, hp.y_nm,
                                             gates=[str(g) for g in unit["gate"].values],
                                             material=material)
