"""What the figures show (qdlib.plots.data), on small synthetic datasets, without drawing."""

from __future__ import annotations

import ast
import dataclasses
import logging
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
from scipy.sparse.linalg import ArpackNoConvergence

from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.plots import data, tuning_data
from qdlib.states import svm
from qdlib.states.sites import HubbardSettings
from qdlib.states.svm import VoltageFilter
from qdlib.states.window import potential_at_pitch
from qdlib.tuning.loss import PENALTY, Evaluation, loss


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


@pytest.fixture(scope="module")
def trainset() -> xr.Dataset:
    """Labelled samples like trainset.nc, gates stored in reverse order of the filter's."""
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 2, (120, 5))
    y = ((X[:, 1] > 1.0) & (X[:, 3] > 1.0)).astype(int)
    return xr.Dataset({"voltage": (("sample", "gate"), X[:, ::-1]), "label_strict": ("sample", y)},
                      coords={"gate": GATES[::-1]})


def test_data_module_draws_nothing():
    source = Path(data.__file__).read_text()
    imported = [alias.name for node in ast.walk(ast.parse(source))
                if isinstance(node, ast.Import) for alias in node.names]
    imported += [node.module for node in ast.walk(ast.parse(source))
                 if isinstance(node, ast.ImportFrom) and node.module]
    assert not [m for m in imported if m.split(".")[0] == "matplotlib"]
    # qdlib.layouts.gates uses matplotlib.path for polygon geometry; nothing may pull in drawing.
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
    def evaluate(z: np.ndarray, a: float) -> Evaluation:
        t = 10.0 ** (z[1] - 1.0)  # |t| = 1 meV at P0 = 1 V
        return Evaluation(accepted=z[3] > 0, decision=z[3], t_meV=[t])

    base = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    scan = data.loss_scan(evaluate, base, GATES, 100.0, 1.0,
                          {"P1": np.array([-1.0, 1.0]), "P0": np.array([0.0, 1.0])})
    assert scan["loss"].dims == ("P1", "P0")
    np.testing.assert_allclose(scan["loss"].sel(P1=-1.0), PENALTY)
    np.testing.assert_allclose(scan["loss"].sel(P1=1.0), [loss(0.1, 1.0), 0.0], atol=1e-12)
    assert scan["accepted"].sum() == 2


def test_gp_line_interpolates_the_trials():
    ds = study(np.arange(30) % 3 == 0)
    trial = int(ds.attrs["selected_trial"])
    v = np.append(np.linspace(-1, 2, 7), float(ds["voltage"].sel(trial=trial, gate="B1")))
    gp = data.gp_line(ds, "B1", v, trial=trial)
    assert np.all(np.isfinite(gp["gp_mean"])) and np.all(gp["gp_sd"] >= 0)
    assert float(gp["gp_mean"][-1]) == pytest.approx(float(ds["loss"].sel(trial=trial)),
                                                     abs=0.05)
    # A study at a fixed pitch: the pitch is no input of the refit (no 0/0 scaling).
    fixed = ds.assign(pitch=ds["pitch"] * 0 + 105.0, pitch_low=105.0, pitch_high=105.0)
    gp = data.gp_line(fixed, "B1", v, trial=trial)
    assert np.all(np.isfinite(gp["gp_mean"])) and np.all(np.isfinite(gp["gp_sd"]))


# ---------------------------------------------------------------------------------------------
# What each figure shows
# ---------------------------------------------------------------------------------------------


def test_two_dot_window_names_the_gates():
    w = data.TwoDotWindow(*["Bl", "Pl", "Bm", "Pr", "Br"])
    assert (w.p0, w.b1, w.p1) == ("Pl", "Bm", "Pr")
    with pytest.raises(TypeError):
        data.TwoDotWindow(*GATES[:4])


def test_reference_potential_window_first_then_fixed(unit):
    ts = xr.Dataset({"voltage": (("sample", "gate"), np.zeros((1, 5))),
                     "label_strict": ("sample", [1])}, coords={"gate": GATES})
    table = {"P0": 1.5, "B1": 0.2, "P1": 1.4, "B0": 9.0}  # B0 is not a window gate here
    ref = data.reference_potential(unit, ts, window=["P0", "B1", "P1"],
                                   fixed_V={"B0": -1.0, "B2": -0.5}, table_V=table,
                                   material=MATERIAL)
    assert ref.voltages_V == {"P0": 1.5, "B1": 0.2, "P1": 1.4, "B0": -1.0, "B2": -0.5}
    assert list(ref.voltages_V) == ["P0", "B1", "P1", "B0", "B2"]
    assert ref.origin == "tables.voltages_V"
    expected = potential_energy_meV(unit, [-1.0, 1.5, 0.2, 1.4, -0.5], material=MATERIAL)
    np.testing.assert_allclose(ref.potential, expected, rtol=1e-12)


def test_held_out_verdicts_are_the_svm_rule_split(trainset, model):
    held = data.held_out_verdicts(trainset, model, label="strict", test_fraction=0.25, seed=7)
    _, test = svm.train_test_rows(trainset["label_strict"].values, 0.25, 7)
    X = trainset["voltage"].values[:, ::-1][test]  # back to the filter's gate order
    assert held.gates == GATES
    np.testing.assert_array_equal(held.voltages_V, X)
    np.testing.assert_array_equal(held.y_true, trainset["label_strict"].values[test])
    np.testing.assert_array_equal(held.y_pred, model.predict(X, gates=GATES))
    np.testing.assert_array_equal(held.y_pred == 1, held.decision > 0)


def test_dot_axis_cut():
    assert data.dot_axis_cut([[-50.0, 2.0], [50.0, 4.0], [150.0, 6.0]], 30.0) == (
        4.0, (-80.0, 180.0))


def test_fig2_data_cuts_the_held_out_samples_and_scans_through_a_true_positive(
    unit, trainset, model
):
    kwargs = {"label": "strict", "test_fraction": 0.25, "seed": 7}
    cuts, planes = data.fig2_data(unit, CENTRES, trainset, model, window=GATES, fixed_V={},
                                  margin_nm=30.0, bounds_V=(-1.0, 2.0), material=MATERIAL,
                                  **kwargs)
    held = data.held_out_verdicts(trainset, model, **kwargs)
    assert cuts.sizes["sample"] == len(held.y_true)
    np.testing.assert_array_equal(
        cuts["category"], data.classification_categories(held.y_true, held.y_pred))
    np.testing.assert_array_equal(cuts["x"], np.arange(-80.0, 80.1, 10.0))
    assert cuts.attrs["y_nm"] == 0.0
    assert [p.dims for p in planes] == [("P1", "P0"), ("B1", "P0")]
    tp = np.flatnonzero((held.y_true == 1) & (held.y_pred == 1))
    assert tp.size  # else the check below tests a fallback
    best = held.voltages_V[tp[np.argmax(held.decision[tp])]]
    for plane in planes:
        assert plane.attrs["base_V"] == dict(zip(GATES, best.tolist(), strict=True))
        assert float(plane["P0"].min()) == -1.0 and float(plane["P0"].max()) == 2.0


def test_through_value_adds_the_value_once():
    np.testing.assert_allclose(tuning_data.through_value((-1.0, 2.0), 4, 0.5), [-1, 0, 0.5, 1, 2])
    np.testing.assert_allclose(tuning_data.through_value((-1.0, 2.0), 4, 1.0), [-1, 0, 1, 2])


def test_loss_objective_is_the_study_objective_with_fourier_coulomb(unit, model):
    hubbard = HubbardSettings(coulomb="vegas", n_shell=3, margin_nm=80.0)
    objective = tuning_data.loss_objective(unit, CENTRES, model, window=GATES, fixed_V={},
                                    bounds_V=[-1.0, 2.0], material=MATERIAL, hubbard=hubbard,
                                    seed=4)
    assert objective.dots.hubbard == dataclasses.replace(hubbard, coulomb="fourier")
    assert objective.dots.tuned == tuple(GATES) and objective.dots.bounds_V == (-1.0, 2.0)
    assert objective.dots.seed == 4 and objective.svm is model


def test_fig5_data_scans_through_the_selected_trial():
    ds = study(np.arange(30) % 3 == 0)
    trial_V = ds["voltage"].sel(trial=int(ds.attrs["selected_trial"]))
    pitch = float(ds["pitch"].sel(trial=int(ds.attrs["selected_trial"])))
    calls = []

    def evaluate(z: np.ndarray, a: float) -> Evaluation:
        calls.append((z.copy(), a))
        return Evaluation(accepted=True, decision=1.0, t_meV=[10.0 ** (z[1] - 1.0)])

    plane, line = tuning_data.fig5_data(ds, evaluate, window=GATES, t_target_meV=0.5,
                                 bounds_V=(-1.0, 2.0), resolution=4, line_points=5)
    assert plane["loss"].dims == ("P1", "P0") and dict(plane.sizes) == {"P1": 5, "P0": 5}
    assert line["loss"].dims == ("B1",) and line.sizes["B1"] == 6
    assert {"gp_mean", "gp_sd"} <= set(line) and line.attrs["n_trials"] == 30
    assert len(calls) == 25 + 6 and {a for _, a in calls} == {pitch}
    V = trial_V.values
    for z, _ in calls[:25]:  # the plane moves the plungers only
        np.testing.assert_array_equal(z[[0, 2, 4]], V[[0, 2, 4]])
    for z, _ in calls[25:]:  # the line moves the middle barrier only
        np.testing.assert_array_equal(z[[0, 1, 3, 4]], V[[0, 1, 3, 4]])
    at_trial = plane["loss"].sel(P0=V[1], P1=V[3])
    assert float(at_trial) == pytest.approx(loss(10.0 ** (V[1] - 1.0), 0.5))
    assert plane.attrs["base_V"] == dict(zip(GATES, V.tolist(), strict=True))


def test_chosen_trial_title_says_whether_the_trial_was_accepted():
    ds = study(np.arange(10) % 3 == 0)
    number = int(ds.attrs["selected_trial"])
    title = tuning_data.chosen_trial_title(ds, name="model", t_target_meV=0.5)
    assert title == f"model, study s-penalty-s0, trial {number} (accepted), t~ = 0.5 meV"
    rejected = tuning_data.chosen_trial_title(study(np.zeros(4, bool)), name="m", t_target_meV=0.5)
    assert "(rejected: no accepted trial scores below the penalty" in rejected


def test_trial_voltages_take_the_window_from_the_trial():
    ds = study(np.ones(3, bool))
    V = tuning_data.trial_voltages(ds, 2, window=["P1", "P0"], fixed_V={"B0": -1.0})
    assert V == {"B0": -1.0, "P1": float(ds["voltage"].sel(trial=2, gate="P1")),
                 "P0": float(ds["voltage"].sel(trial=2, gate="P0"))}


def test_levels_at_pitch_solves_the_translated_potential(unit):
    V = dict(zip(GATES, [-1.0, 1.5, 0.2, 1.5, -1.0], strict=True))
    got = tuning_data.levels_at_pitch(unit, V, centres_nm=CENTRES, material=MATERIAL,
                                      pitch_nm=110.0, margin_nm=50.0, n_states=3)
    moved = potential_at_pitch(unit, V, centres_nm=CENTRES, material=MATERIAL, pitch_nm=110.0,
                               margin_nm=50.0)
    expected = data.levels_on_cut(moved.potential, moved.centres_nm, material=MATERIAL,
                                  n_states=3)
    xr.testing.assert_allclose(got, expected)
    np.testing.assert_allclose(got["centre_x"], [-55.0, 55.0])


def test_levels_at_pitch_gives_none_when_the_eigensolver_fails(unit, monkeypatch, caplog):
    def fail(*args, **kwargs):
        raise ArpackNoConvergence("no convergence", np.array([]), np.array([]))

    monkeypatch.setattr(tuning_data, "levels_on_cut", fail)
    V = dict(zip(GATES, [-1.0, 1.5, 0.2, 1.5, -1.0], strict=True))
    with caplog.at_level(logging.WARNING, logger="qdlib.plots.data"):
        assert tuning_data.levels_at_pitch(unit, V, centres_nm=CENTRES, material=MATERIAL,
                                    pitch_nm=100.0, margin_nm=50.0, n_states=3) is None
    assert "no levels" in caplog.text


def recorded_levels(monkeypatch) -> list[dict]:
    """Replace data.levels_at_pitch by a recorder of its arguments."""
    calls = []
    monkeypatch.setattr(tuning_data, "levels_at_pitch",
                        lambda unit, voltages, **kw: calls.append({"voltages": voltages, **kw}))
    return calls


def test_selected_trial_levels_use_the_selected_trial(monkeypatch):
    ds = study(np.arange(8) % 2 == 0)
    number = int(ds.attrs["selected_trial"])
    calls = recorded_levels(monkeypatch)
    tuning_data.selected_trial_levels(ds, None, CENTRES, window=GATES[1:4], fixed_V={"B0": 0.0,
                               "B2": 0.1}, material=MATERIAL, margin_nm=60.0, n_states=6)
    (call,) = calls
    assert call["voltages"] == tuning_data.trial_voltages(ds, number, window=GATES[1:4],
                                                   fixed_V={"B0": 0.0, "B2": 0.1})
    assert call["pitch_nm"] == float(ds["pitch"].sel(trial=number))
    assert (call["margin_nm"], call["n_states"]) == (60.0, 6)


def test_chain_final_levels_use_the_final_voltages_and_pitches(monkeypatch):
    ds = xr.Dataset({"final_voltage": ("gate", [-1.0, 1.5, 0.2]),
                     "final_pitch": ("bond", [100.0, 104.0])},
                    coords={"gate": ["B0", "P0", "B1"], "bond": [0, 1], "dot": [0, 1, 2]})
    calls = recorded_levels(monkeypatch)
    tuning_data.chain_final_levels(ds, None, CENTRES, material=MATERIAL, margin_nm=60.0)
    (call,) = calls
    assert call["voltages"] == {"B0": -1.0, "P0": 1.5, "B1": 0.2}
    assert call["pitch_nm"] == [100.0, 104.0] and call["n_states"] == 9


def test_sampler_rows_group_the_seeds_of_a_study():
    summaries = [
        {"study_name": "model-t05-penalty-s0", "sampler": "gp", "mode": "penalty",
         "trials_to_target": 12, "trials_used": 12, "seed": 0},
        {"study_name": "model-t05-constraint-s1", "sampler": "tpe", "mode": "constraint",
         "trials_to_target": None, "trials_used": 200, "seed": 1},
    ]
    assert tuning_data.sampler_rows(iter(summaries)) == [
        {"config": "model-t05: gp-penalty", "trials_to_target": 12, "trials_used": 12},
        {"config": "model-t05: tpe-constraint", "trials_to_target": None, "trials_used": 200},
    ]
