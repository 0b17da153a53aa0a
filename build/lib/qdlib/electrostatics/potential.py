"""Carrier potential energy at the 2DEG for any gate voltages, by superposition.

``V(Z) = q (phi_0 + sum_g Z_g phi_g)`` with the unit potentials ``phi_g`` of
:func:`qdlib.electrostatics.unit_potentials.unit_potentials` (V per V) and the carrier charge
``q = -e`` (electrons) or ``+e`` (holes). A positive plunger voltage makes a well for
electrons. No Poisson solve is needed per voltage vector. :func:`grid_spacing_nm` checks a
potential map on its uniform square grid, for every stage that reads one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr

from qdlib.material import Material

_SPACING_RTOL = 1e-6  # tolerates float64 rounding in coordinates built by arange or linspace


def voltage_vector(
    gates: Sequence[str], voltages: Mapping[str, float] | Sequence[float]
) -> np.ndarray:
    """Voltages (V) in the order of ``gates``.

    A mapping must name every gate exactly (unknown or missing names are errors); a sequence
    must have one value per gate.
    """
    gates = list(gates)
    if isinstance(voltages, Mapping):
        unknown = sorted(set(voltages) - set(gates))
        if unknown:
            raise KeyError(f"no gate named {unknown}; gates are {gates}")
        missing = [g for g in gates if g not in voltages]
        if missing:
            raise KeyError(f"no voltage given for gates {missing}; gates are {gates}")
        vec = np.array([float(voltages[g]) for g in gates])
    else:
        vec = np.asarray(voltages, dtype=float)
        if vec.shape != (len(gates),):
            raise ValueError(
                f"expected {len(gates)} voltages for gates {gates}, got shape {vec.shape}"
            )
    if not np.all(np.isfinite(vec)):
        raise ValueError(f"gate voltages must be finite, got {vec}")
    return vec


def potential_energy_meV(
    unit: xr.Dataset,
    voltages: Mapping[str, float] | Sequence[float],
    *,
    material: Material | None = None,
) -> xr.DataArray:
    """Carrier potential energy map at the 2DEG (meV) for gate ``voltages`` (V).

    Parameters
    ----------
    unit
        Dataset with ``phi`` (gate, y, x) in V/V and ``phi0`` (y, x) in V, as written by the
        ``unit_potentials`` rule.
    voltages
        Mapping gate name -> volts naming every gate, or one value per gate in
        ``unit.gate`` order.
    material
        Fixes the carrier sign (default electrons).

    Returns
    -------
    xarray.DataArray
        ``V`` with dims ("y", "x") in meV.
    """
    material = material or Material()
    z = voltage_vector([str(g) for g in unit["gate"].values], voltages)
    phi = unit["phi0"].values + np.tensordot(z, unit["phi"].values, axes=1)
    V = material.charge_sign * 1e3 * phi
    return xr.DataArray(
        V,
        dims=("y", "x"),
        coords={"y": unit["y"], "x": unit["x"]},
        attrs={"units": "meV", "long_name": "carrier potential energy at the 2DEG"},
        name="V",
    )


Voltages = Mapping[str, float] | Sequence[float]


def grid_spacing_nm(potential: xr.DataArray) -> float:
    """Validate ``potential`` as a ``("y", "x")`` field on a uniform square grid; return ``h``.

    Raises
    ------
    ValueError
        If the dims are not ``y`` and ``x``, a coordinate is missing, not increasing, not
        uniform, the two spacings differ, an axis has fewer than 2 nodes, the values are not
        finite, or a ``units`` attribute is present and is not meV (values) / nm (coords).
    """
    if not isinstance(potential, xr.DataArray):
        raise ValueError(f"potential must be an xarray.DataArray, got {type(potential).__name__}")
    if set(potential.dims) != {"y", "x"}:
        raise ValueError(f"potential dims must be ('y', 'x'), got {potential.dims}")
    units = potential.attrs.get("units")
    if units is not None and units != "meV":
        raise ValueError(f"potential units must be 'meV', got {units!r}")
    spacing = {}
    for dim in ("x", "y"):
        if dim not in potential.coords:
            raise ValueError(f"potential has no coordinate {dim!r}")
        coord = potential.coords[dim]
        c_units = coord.attrs.get("units")
        if c_units is not None and c_units != "nm":
            raise ValueError(f"coordinate {dim!r} units must be 'nm', got {c_units!r}")
        c = np.asarray(coord.values, dtype=float)
        if c.size < 2:
            raise ValueError(f"coordinate {dim!r} needs >= 2 nodes, got {c.size}")
        d = np.diff(c)
        if not np.all(d > 0):
            raise ValueError(f"coordinate {dim!r} is not strictly increasing")
        if not np.allclose(d, d.mean(), rtol=_SPACING_RTOL, atol=0):
            raise ValueError(
                f"coordinate {dim!r} is not uniform: spacings from {d.min()} to {d.max()} nm"
            )
        spacing[dim] = float(d.mean())
    if not np.isclose(spacing["x"], spacing["y"], rtol=_SPACING_RTOL, atol=0):
        raise ValueError(
            f"x and y spacings differ: h_x = {spacing['x']} nm, h_y = {spacing['y']} nm"
        )
    if not np.all(np.isfinite(potential.values)):
        raise ValueError("potential contains NaN or inf")
    return spacing["x"]
