"""What the figures show (qdlib.plots.data), on small synthetic datasets, without drawing."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from plot_samples import (
    CENTRES,
    GATES,
    MATERIAL,
    double_well_potential,
    study,
    unit_potentials,
    voltage_filter,
)

from qdlib import bo
from qdlib.plots import data
from qdlib.potential import potential_energy_meV
from qdlib.svm import VoltageFilter


@pytest.fixture(scope="module")
def unit() -> xr.Dataset:
    return unit_potentials()


@pytest.fixture(scope="module")
def double_well() -> xr.DataArray:
    return double_well_potential()


@pytest.fixture(scope="module")
def levels(double_well) -> xr.Dataset:
    return data.levels_on_cut(double_well, CENTRES, material=MATERIAL, n_states=4)


@pytest.fixture(scope="module")
def model() -> VoltageFilter:
    return voltage_filter()


def test_data_module_draws_nothing():
    source = Path(data.__file__).read_text()
    imported = [alias.name for node in ast.walk(ast.parse(source))
                if isinstance(node, ast.Import) for alias in node.names]
    imported += [node.module for node in ast.walk(ast.parse(source))
                 if isinstance(node, ast.ImportFrom) and node.module]
    assert not [m for m in imported if m.split(".")[0] == "matplotlib"]
    # qdlib.gates uses matplotlib.path for polygon geometry; nothing may pull in drawing.
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, qdlib.plots.data; print(' '.join(sys.modules))"],
        capture_output=True, text=True, check=True).stdout.split()
    drawing = ("matplotlib.figure", "matplotlib.axes", "matplotlib.pyplot", "qdlib.plots.figures")
    assert not set(drawing) & set(loaded)


# ---------------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------------


def test_potential_cuts_match_the_full_superposition(unit):
    Z = np.array([[-1.0, 1.5, 0.2, 1.4, -0.5], [0.0, 1.0, 0.0, 1.0, 0.0]])
    cuts = data.potential_cuts(unit, Z[:, 1:4], GATES[1:4], fixed_V={"B0": -1.0, "B2": -0.5},
                               y_nm=0.0, material=MATERIAL, x_range_nm=(-100, 100))
    full = potential_energy_meV(unit, Z[0], material=MATERIAL).sel(y=0.0)
    np.testing.assert_allclose(cuts.isel(sample=0), full.sel(x=cuts["x"]), rtol=1e-12)
    assert cuts.sizes["x"] == 21 and cuts.attrs["units"] == "meV"


def test_categories_and_accepted_sample():
    cats = data.classification_categories([0, 0, 1, 1], [0, 1, 0, 1])
    assert list(cats) == ["TN", "FP", "FN", "TP"]
    assert data.pick_accepted_sample([0, 1, 1], [1, 1, 1], [5.0, 1.0, 2.0]) == 2
    # No true positive: the truly accepted one; nothing accepted: the largest decision.
    assert data.pick_accepted_sample([0, 1], [1, 0], [3.0, -1.0]) == 1
    assert data.pick_accepted_sample([0, 0], [0, 0], [-3.0, -1.0]) == 1


def test_reference_voltages_prefer_the_table():
    ts = xr.Dataset({"voltage": (("sample", "gate"), np.arange(10.0).reshape(2, 5)),
                     "label_strict": ("sample", [0, 1])}, coords={"gate": GATES})
    table = dict(zip(GATES, [-2.0, 1.2, 0.7, 1.2, -2.0], strict=True))
    assert data.reference_voltages(GATES, table, ts)[0] == table
    V, origin = data.reference_voltages(GATES, None, ts)
    assert V["B0"] == 5.0 and "sample 1" in origin


def test_minima_row_and_levels(double_well, levels):
    assert data.minima_row(double_well, CENTRES) == 0.0
    share = levels["share"].values
    np.testing.assert_allclose(share.sum(axis=1), 1.0)
    # A symmetric double well: every state is shared equally by the two dots.
    np.testing.assert_allclose(share, 0.5, atol=1e-6)
    assert np.all(np.diff(levels["energy"].values) >= 0)
    assert levels["V"].min() == pytest.approx(double_well.sel(y=0).min())


def test_svm_plane_follows_the_filter(model):
    base = dict(zip(GATES, [0.0, 1.5, 0.0, 1.5, 0.0], strict=True))
    plane = data.svm_plane(model, base, "P0", "P1", (-1.0, 2.0), n=31)
    assert plane.dims == ("P1", "P0")
    assert plane.sel(P0=2.0, P1=2.0) > 0 > plane.sel(P0=-1.0, P1=-1.0)


def test_loss_scan_uses_the_study_loss():
    def evaluate(z: np.ndarray, a: float) -> bo.Evaluation:
        t = 10.0 ** (z[1] - 1.0)  # |t| = 1 meV at P0 = 1 V
        return bo.Evaluation(accepted=z[3] > 0, decision=z[3], t_meV=[t])

    base = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    scan = data.loss_scan(evaluate, base, GATES, 100.0, 1.0,
                          {"P1": np.array([-1.0, 1.0]), "P0": np.array([0.0, 1.0])})
    assert scan["loss"].dims == ("P1", "P0")
    np.testing.assert_allclose(scan["loss"].sel(P1=-1.0), bo.PENALTY)
    np.testing.assert_allclose(scan["loss"].sel(P1=1.0), [bo.loss(0.1, 1.0), 0.0], atol=1e-12)
    assert scan["accepted"].sum() == 2


def test_gp_line_interpolates_the_trials():
    ds = study(np.arange(30) % 3 == 0)
    trial = int(ds.attrs["selected_trial"])
    v = np.append(np.linspace(-1, 2, 7), float(ds["voltage"].sel(trial=trial, gate="B1")))
    gp = data.gp_line(ds, "B1", v, trial=trial)
    assert np.all(np.isfinite(gp["gp_mean"])) and np.all(gp["gp_sd"] >= 0)
    assert float(gp["gp_mean"][-1]) == pytest.approx(float(ds["loss"].sel(trial=trial)),
                                                     abs=0.05)

