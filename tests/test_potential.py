"""Carrier potential energy by superposition."""

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose

from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.material import Material


def _unit() -> xr.Dataset:
    rng = np.random.default_rng(0)
    return xr.Dataset(
        {
            "phi": (("gate", "y", "x"), rng.random((2, 3, 4))),
            "phi0": (("y", "x"), rng.random((3, 4))),
        },
        coords={"gate": ["A", "B"], "y": [0.0, 1.0, 2.0], "x": [0.0, 1.0, 2.0, 3.0]},
    )


def test_electron_and_hole_signs():
    unit = _unit()
    phi = unit.phi0 + 0.5 * unit.phi.sel(gate="A") - 2.0 * unit.phi.sel(gate="B")
    V = potential_energy_meV(unit, {"A": 0.5, "B": -2.0})
    assert_allclose(V.values, -1e3 * phi.values)
    assert V.attrs["units"] == "meV"
    V_hole = potential_energy_meV(unit, [0.5, -2.0], material=Material(carrier="hole"))
    assert_allclose(V_hole.values, 1e3 * phi.values)


def test_voltage_errors_name_the_gates():
    unit = _unit()
    with pytest.raises(KeyError, match=r"no gate named \['C'\]"):
        potential_energy_meV(unit, {"A": 0.0, "B": 0.0, "C": 1.0})
    with pytest.raises(KeyError, match=r"no voltage given for gates \['B'\]"):
        potential_energy_meV(unit, {"A": 0.0})
    with pytest.raises(ValueError, match="expected 2 voltages"):
        potential_energy_meV(unit, [1.0])
    with pytest.raises(ValueError, match="finite"):
        potential_energy_meV(unit, [np.nan, 1.0])
