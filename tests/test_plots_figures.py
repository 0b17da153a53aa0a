"""Figures on small synthetic datasets: non-blank PNGs and the empty cases."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure
from PIL import Image
from plot_samples import (
    CENTRES,
    GATES,
    MATERIAL,
    chain,
    design_dataset,
    double_well_potential,
    learning_curve,
    study,
    unit_potentials,
    voltage_filter,
)

from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.plots import data, figures, style, tuning_figures
from qdlib.states.svm import VoltageFilter
from qdlib.tuning.loss import Evaluation


@pytest.fixture(scope="module")
def design() -> xr.Dataset:
    return design_dataset()


@pytest.fixture(scope="module")
def unit() -> xr.Dataset:
    return unit_potentials()


@pytest.fixture(scope="module")
def levels() -> xr.Dataset:
    return data.levels_on_cut(double_well_potential(), CENTRES, material=MATERIAL, n_states=4)


@pytest.fixture(scope="module")
def model() -> VoltageFilter:
    return voltage_filter()


def assert_nontrivial(fig: Figure, tmp_path, min_kb: float = 10.0) -> None:
    """The PNG is written, of some size, not one flat colour, with no temporary file left."""
    assert isinstance(fig, Figure)
    path = style.save_png(fig, tmp_path / "fig.png", dpi=72)  # low dpi keeps the suite fast
    assert path.stat().st_size > min_kb * 1024
    pixels = np.asarray(Image.open(path).convert("L"), dtype=float)
    assert pixels.var() > 0
    assert list(tmp_path.iterdir()) == [path]


def test_fig1(design, unit, tmp_path):
    V = dict(zip(GATES, [-1.0, 1.5, 0.2, 1.5, -1.0], strict=True))
    pot = potential_energy_meV(unit, V)
    assert_nontrivial(figures.plot_fig1({"model": design, "copy": design},
                                      {"model": pot, "copy": pot},
                                      {"model": V, "copy": V}), tmp_path)


def test_fig2_with_an_empty_category(unit, model, tmp_path):
    rng = np.random.default_rng(2)
    Z = rng.uniform(-1, 2, (40, 5))
    cuts = data.potential_cuts(unit, Z, GATES, fixed_V={}, y_nm=0.0, material=MATERIAL)
    cats = np.array(["TN"] * 30 + ["FP"] * 6 + ["FN"] * 4)  # no TP
    cuts = cuts.assign_coords(category=("sample", cats))
    base = dict(zip(GATES, [0.0, 1.5, 0.0, 1.5, 0.0], strict=True))
    planes = [data.svm_plane(model, base, "P0", "P1", (-1, 2), n=41),
              data.svm_plane(model, base, "P0", "B1", (-1, 2), n=41)]
    metrics = {"n_test": 40, "accuracy": 0.9, "rejection_success": 0.95,
               "acceptance_success": None}
    assert_nontrivial(figures.plot_fig2(cuts, planes, learning_curve([100, 200, 400]),
                                      metrics=metrics, title="model"), tmp_path)


def test_fig2_single_training_size_and_no_plane(unit, tmp_path):
    cuts = data.potential_cuts(unit, np.ones((3, 5)), GATES, fixed_V={}, y_nm=0.0,
                                material=MATERIAL).assign_coords(category=("sample", ["TN"] * 3))
    assert_nontrivial(figures.plot_fig2(cuts, [], learning_curve([100])), tmp_path)


def test_fig3_with_and_without_barrier_table(tmp_path):
    a = np.array([95.0, 105.0, 115.0])
    one = {"units": "1", "long_name": "x"}
    pitch = xr.Dataset(
        {"U_over_t": (("variant", "pitch", "bond"),
                      np.array([[[10.0], [30.0], [80.0]], [[8.0], [np.nan], [40.0]]]), one),
         "valid": (("variant", "pitch"), np.array([[True, True, True], [True, False, True]]))},
        coords={"variant": ["nominal", "plunger_diameter_nm=60"], "pitch": a, "bond": [0]},
        attrs={"method": "lcho"},
    )
    barrier = xr.Dataset(
        {"abs_t": (("barrier_voltage", "pitch", "bond"), np.array([[[0.1], [0.05]],
                                                                   [[0.3], [0.1]]])),
         "valid": (("barrier_voltage", "pitch"), np.ones((2, 2), bool))},
        coords={"barrier_voltage": [0.6, 0.8], "pitch": [100.0, 110.0], "bond": [0]},
        attrs={"barrier_gate": "B1"},
    )
    fig = figures.plot_fig3({"model": pitch, "experimental": pitch.isel(variant=[0])},
                          {"model": barrier})
    assert_nontrivial(fig, tmp_path)


def test_fig4a(tmp_path):
    assert_nontrivial(figures.plot_fig4a(), tmp_path)


@pytest.mark.parametrize("any_accepted", [True, False])
def test_fig5(any_accepted, tmp_path):
    def evaluate(z: np.ndarray, a: float) -> Evaluation:
        ok = any_accepted and z[1] + z[3] > 1.5
        return Evaluation(accepted=ok, decision=1.0 if ok else -1.0,
                             t_meV=[0.5 * 10 ** (z[2] - 1.0)])

    ds = study(np.arange(20) % 4 == 0 if any_accepted else np.zeros(20, bool))
    trial = int(ds.attrs["selected_trial"])
    base = ds["voltage"].sel(trial=trial).values
    v = np.linspace(-1, 2, 9)
    plane = data.loss_scan(evaluate, base, GATES, 100.0, 0.5, {"P1": v, "P0": v})
    line = xr.merge([data.loss_scan(evaluate, base, GATES, 100.0, 0.5, {"B1": v}),
                     data.gp_line(ds, "B1", v, trial=trial)], combine_attrs="no_conflicts")
    assert_nontrivial(tuning_figures.plot_fig5(plane, line, title="synthetic"), tmp_path)


def test_fig6_two_designs_one_without_accepted_trials(levels, tmp_path):
    studies = {"model": study(np.arange(25) % 2 == 0), "experimental": study(np.zeros(5, bool))}
    fig = tuning_figures.plot_fig6(studies, {"model": levels, "experimental": None})
    assert_nontrivial(fig, tmp_path)


def test_fig6_no_study(tmp_path):
    assert_nontrivial(tuning_figures.plot_fig6({}, {}), tmp_path, min_kb=2)


@pytest.mark.parametrize(("accepted", "polish"), [(True, False), (False, False), (True, True)])
def test_fig8(accepted, polish, levels, tmp_path):
    data = chain(6, accepted, polish)
    fig = tuning_figures.plot_fig8(data, levels if accepted else None, title="chain3")
    assert_nontrivial(fig, tmp_path)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[-2].startswith("polish: free B0, B1, B2, P2, B3") == polish


def test_validation(tmp_path):
    a = np.array([95.0, 115.0])
    t = np.array([[[[0.7], [0.3]], [[0.72], [0.3]]], [[[1.0], [0.31]], [[1.02], [0.3]]],
                  [[[1.2], [0.3]], [[1.25], [0.31]]]])
    ds = xr.Dataset(
        {"t": (("realisation", "source", "pitch", "bond"), t),
         "t_rel_error": (("compared", "pitch", "bond"), t[:2, 0] / t[2, 0] - 1),
         "lcho_error": (("realisation", "pitch", "bond"), t[:, 0] / t[:, 1] - 1)},
        coords={"realisation": ["translation", "interpolated", "replaced"],
                "compared": ["translation", "interpolated"], "source": ["lcho", "grid"],
                "pitch": a, "bond": [0]},
        attrs={"nominal_pitch_nm": 105.0, "stack_pitches_nm": [90.0, 105.0, 130.0],
               "error_method": "lcho"},
    )
    assert_nontrivial(tuning_figures.plot_validation({"model": ds}), tmp_path)
    assert_nontrivial(tuning_figures.plot_validation({}), tmp_path / "empty", min_kb=2)


def test_samplers(tmp_path):
    rows = [{"config": "gp-penalty", "trials_to_target": 40, "trials_used": 40},
            {"config": "gp-penalty", "trials_to_target": None, "trials_used": 200},
            {"config": "random-penalty", "trials_to_target": None, "trials_used": 200}]
    assert_nontrivial(tuning_figures.plot_samplers(rows, tolerance=0.01), tmp_path)
    assert_nontrivial(tuning_figures.plot_samplers([], tolerance=0.01), tmp_path / "empty",
                      min_kb=2)


@pytest.mark.parametrize("make", [lambda: figures.plot_fig1({}, {}, {}),
                                  lambda: figures.plot_fig3({}, {})], ids=["fig1", "fig3"])
def test_nothing_configured(make, tmp_path):
    assert_nontrivial(make(), tmp_path, min_kb=2)


def test_manybody_figure_of_a_card_and_of_a_pick_without_one(tmp_path):
    from qdlib.hubbard.lattice_model import extended_hubbard, hubbard_model
    from qdlib.plots.manybody_figure import manybody_figure

    def spectrum(model):
        levels = model.levels(2)
        return {"levels_meV": levels.energies_meV - levels.energies_meV[0],
                "spin": levels.spin, "charge_gap_meV": levels.energies_meV[2]
                - levels.energies_meV[0]}

    h = np.array([[0.0, -0.8], [-0.8, 0.0]])
    card = spectrum(hubbard_model([0, 0], h, [9.0, 9.0]))
    effective = spectrum(extended_hubbard(h, [7.5, 7.5], [[0, 2.9], [2.9, 0]]))
    device = {**effective, "levels_meV": [*effective["levels_meV"], 6.1, 6.2],
              "spin": [*effective["spin"], 1.0, 0.0]}
    block = {**device, "n_electrons": 2, "one_band_weight": [1, 1, 0.9, 0.9, 0.0, 0.0],
             "one_band_holds": True, "card": card, "extended": card, "effective": effective}
    fig = manybody_figure({"model": block, "chain": None})
    path = style.save_png(fig, tmp_path / "manybody.png")
    assert np.asarray(Image.open(path).convert("L")).std() > 10
    assert "one-band model holds" in fig.axes[0].get_title()
