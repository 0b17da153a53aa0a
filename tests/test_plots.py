"""Figures on small synthetic datasets: non-blank PNGs, empty cases, the figure-data helpers."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure
from PIL import Image

from qdlib import plots
from qdlib.material import Material
from qdlib.potential import potential_energy_meV
from qdlib.svm import VoltageFilter
from qdlib.tuning.loss import PENALTY, Evaluation, loss

GATES = ["B0", "P0", "B1", "P1", "B2"]
ROLES = ["barrier", "plunger", "barrier", "plunger", "barrier"]
CENTRES = np.array([[-50.0, 0.0], [50.0, 0.0]])
X_NM = np.arange(-150.0, 150.1, 10.0)
Y_NM = np.arange(-80.0, 80.1, 10.0)
MATERIAL = Material()


def nm(dim: str, values: np.ndarray) -> tuple:
    return (dim, values, {"units": "nm", "long_name": dim})


@pytest.fixture(scope="module")
def design() -> xr.Dataset:
    X, Y = np.meshgrid(X_NM, Y_NM)
    gate_x = [-100.0, -50.0, 0.0, 50.0, 100.0]
    cov = []
    for gx, role in zip(gate_x, ROLES, strict=True):
        if role == "plunger":
            cov.append((np.hypot(X - gx, Y) <= 30).astype(float))
        else:
            cov.append(((np.abs(X - gx) <= 7.5) & (np.abs(Y) <= 60)).astype(float))
    z = np.arange(0.0, 131.0, 5.0)
    z_mid = 0.5 * (z[1:] + z[:-1])
    eps = np.select([z_mid < 30, z_mid < 70], [1.0, 10.0], 16.0)
    one = {"units": "1", "long_name": "x"}
    return xr.Dataset(
        {
            "coverage": (("gate", "y", "x"), np.array(cov), one),
            "role": ("gate", np.array(ROLES, dtype=object), one),
            "dot_centre_nm": (("dot", "xy"), CENTRES, {"units": "nm", "long_name": "c"}),
            "eps_r": ("z_mid", eps, one),
            "layer_top_nm": ("layer", [0.0, 30.0, 40.0, 70.0], one),
            "layer_thickness_nm": ("layer", [30.0, 10.0, 30.0, 60.0], one),
            "layer_eps_r": ("layer", [1.0, 10.0, 10.0, 16.0], one),
        },
        coords={"gate": GATES, "x": nm("x", X_NM), "y": nm("y", Y_NM), "z": nm("z", z),
                "z_mid": nm("z_mid", z_mid), "dot": [0, 1], "xy": ["x", "y"],
                "layer": ["vacuum", "gates", "spacer", "well"]},
        attrs={"gate_layer": "gates", "two_deg_depth_nm": 70.0},
    )


@pytest.fixture(scope="module")
def unit(design) -> xr.Dataset:
    """Gaussian lever-arm maps: each gate raises phi under itself."""
    X, Y = np.meshgrid(X_NM, Y_NM)
    gate_x = [-100.0, -50.0, 0.0, 50.0, 100.0]
    phi = np.array([0.3 * np.exp(-((X - gx) ** 2 + Y**2) / (2 * 35.0**2)) for gx in gate_x])
    attrs = {"units": "V/V", "long_name": "phi"}
    return xr.Dataset(
        {"phi": (("gate", "y", "x"), phi, attrs),
         "phi0": (("y", "x"), np.zeros(X.shape), {"units": "V", "long_name": "phi0"})},
        coords={"gate": GATES, "x": nm("x", X_NM), "y": nm("y", Y_NM)},
    )


@pytest.fixture(scope="module")
def double_well() -> xr.DataArray:
    """Symmetric quartic double well (meV) with minima at x = +-50 nm, 5 nm grid."""
    x, y = np.arange(-120.0, 120.1, 5.0), np.arange(-60.0, 60.1, 5.0)
    V = 40.0 * ((x[None, :] / 50.0) ** 2 - 1) ** 2 + 0.02 * y[:, None] ** 2 - 300.0
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, attrs={"units": "meV"})


@pytest.fixture(scope="module")
def levels(double_well) -> xr.Dataset:
    return plots.levels_on_cut(double_well, CENTRES, material=MATERIAL, n_states=4)


@pytest.fixture(scope="module")
def model() -> VoltageFilter:
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 2, (300, 5))
    y = ((X[:, 1] > 1.0) & (X[:, 3] > 1.0)).astype(int)
    return VoltageFilter(C_grid=[10.0], gamma_grid=[0.5], class_weight_grid=["balanced"]).fit(
        X, y, gates=GATES)


def learning_curve(sizes: list[int]) -> xr.Dataset:
    n = len(sizes)
    one = {"units": "1", "long_name": "score"}
    scores = {k: ("train_size", np.linspace(0.5, 0.95, n), one)
              for k in ("accuracy", "rejection_success", "acceptance_success", "precision",
                        "balanced_accuracy")}
    return xr.Dataset(
        {**scores, "accepted_fraction": ("train_size", np.linspace(0.05, 0.02, n), one),
         "true_accepted_fraction": ((), 0.02, one)},
        coords={"train_size": sizes}, attrs={"n_test": 100},
    )


def study(accepted: np.ndarray, seed: int = 0) -> xr.Dataset:
    """A study dataset like results.study_dataset: t grows towards the 0.5 meV target."""
    rng = np.random.default_rng(seed)
    n = len(accepted)
    V = rng.uniform(-1, 2, (n, 5))
    t = np.where(accepted, 0.5 * 10 ** (-3 * rng.random(n)), np.nan)
    f = np.where(accepted, loss(np.nan_to_num(t), 0.5), PENALTY)
    best = int(np.argmin(f))
    return xr.Dataset(
        {"voltage": (("trial", "gate"), V), "pitch": ("trial", rng.uniform(95, 115, n)),
         "accepted": ("trial", accepted.astype(np.int8)), "t": (("trial", "bond"), t[:, None]),
         "loss": ("trial", f), "t_target": ("bond", [0.5]),
         "voltage_low": ("gate", np.full(5, -1.0)), "voltage_high": ("gate", np.full(5, 2.0)),
         "pitch_low": 95.0, "pitch_high": 115.0},
        coords={"trial": np.arange(n), "iteration": ("trial", np.arange(1, n + 1)),
                "gate": GATES, "bond": [0]},
        attrs={"study_name": "s-penalty-s0", "mode": "penalty", "sampler": "gp",
               "selected_trial": best},
    )


def chain(n_trials: int, accepted: bool) -> xr.Dataset:
    gates = ["B0", "P0", "B1", "P1", "B2", "P2", "B3"]
    rng = np.random.default_rng(1)
    t = rng.uniform(0.01, 0.5, (2, n_trials, 2)) if accepted else np.full((2, n_trials, 2), np.nan)
    free = np.array([[1, 1, 1, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1, 1]], dtype=np.int8)
    tied_to = np.array([[-1, -1, -1, -1, 2, 1, 0], [-1] * 7])  # B2 = B1, P2 = P0, B3 = B0
    return xr.Dataset(
        {"t": (("step", "trial", "bond"), t),
         "accepted": (("step", "trial"), np.full((2, n_trials), int(accepted), np.int8)),
         "free": (("step", "gate"), free), "tied_to": (("step", "gate"), tied_to),
         "n_trials": ("step", [n_trials, n_trials]),
         "selected": ("step", [0, 1]), "t_target": ("bond", [0.3, 0.3]),
         "final_t": ("bond", t[-1, 1])},
        coords={"step": [0, 1], "trial": np.arange(n_trials), "gate": gates, "bond": [0, 1],
                "dot": [0, 1, 2]},
        attrs={"within_tolerance": 0},
    )


def assert_nontrivial(fig: Figure, tmp_path, min_kb: float = 10.0) -> None:
    """The PNG is written, of some size, not one flat colour, with no temporary file left."""
    assert isinstance(fig, Figure)
    path = plots.save_png(fig, tmp_path / "fig.png", dpi=72)  # low dpi keeps the suite fast
    assert path.stat().st_size > min_kb * 1024
    pixels = np.asarray(Image.open(path).convert("L"), dtype=float)
    assert pixels.var() > 0
    assert list(tmp_path.iterdir()) == [path]


# ---------------------------------------------------------------------------------------------
# Figure data
# ---------------------------------------------------------------------------------------------


def test_potential_cuts_match_the_full_superposition(unit):
    Z = np.array([[-1.0, 1.5, 0.2, 1.4, -0.5], [0.0, 1.0, 0.0, 1.0, 0.0]])
    cuts = plots.potential_cuts(unit, Z[:, 1:4], GATES[1:4], fixed_V={"B0": -1.0, "B2": -0.5},
                                y_nm=0.0, material=MATERIAL, x_range_nm=(-100, 100))
    full = potential_energy_meV(unit, Z[0], material=MATERIAL).sel(y=0.0)
    np.testing.assert_allclose(cuts.isel(sample=0), full.sel(x=cuts["x"]), rtol=1e-12)
    assert cuts.sizes["x"] == 21 and cuts.attrs["units"] == "meV"


def test_categories_and_accepted_sample():
    cats = plots.classification_categories([0, 0, 1, 1], [0, 1, 0, 1])
    assert list(cats) == ["TN", "FP", "FN", "TP"]
    assert plots.pick_accepted_sample([0, 1, 1], [1, 1, 1], [5.0, 1.0, 2.0]) == 2
    # No true positive: the truly accepted one; nothing accepted: the largest decision.
    assert plots.pick_accepted_sample([0, 1], [1, 0], [3.0, -1.0]) == 1
    assert plots.pick_accepted_sample([0, 0], [0, 0], [-3.0, -1.0]) == 1


def test_reference_voltages_prefer_the_table():
    ts = xr.Dataset({"voltage": (("sample", "gate"), np.arange(10.0).reshape(2, 5)),
                     "label_strict": ("sample", [0, 1])}, coords={"gate": GATES})
    table = dict(zip(GATES, [-2.0, 1.2, 0.7, 1.2, -2.0], strict=True))
    assert plots.reference_voltages(GATES, table, ts)[0] == table
    V, origin = plots.reference_voltages(GATES, None, ts)
    assert V["B0"] == 5.0 and "sample 1" in origin


def test_minima_row_and_levels(double_well, levels):
    assert plots.minima_row(double_well, CENTRES) == 0.0
    share = levels["share"].values
    np.testing.assert_allclose(share.sum(axis=1), 1.0)
    # A symmetric double well: every state is shared equally by the two dots.
    np.testing.assert_allclose(share, 0.5, atol=1e-6)
    assert np.all(np.diff(levels["energy"].values) >= 0)
    assert levels["V"].min() == pytest.approx(double_well.sel(y=0).min())


def test_svm_plane_follows_the_filter(model):
    base = dict(zip(GATES, [0.0, 1.5, 0.0, 1.5, 0.0], strict=True))
    plane = plots.svm_plane(model, base, "P0", "P1", (-1.0, 2.0), n=31)
    assert plane.dims == ("P1", "P0")
    assert plane.sel(P0=2.0, P1=2.0) > 0 > plane.sel(P0=-1.0, P1=-1.0)


def test_loss_scan_uses_the_study_loss():
    def evaluate(z: np.ndarray, a: float) -> Evaluation:
        t = 10.0 ** (z[1] - 1.0)  # |t| = 1 meV at P0 = 1 V
        return Evaluation(accepted=z[3] > 0, decision=z[3], t_meV=[t])

    base = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    scan = plots.loss_scan(evaluate, base, GATES, 100.0, 1.0,
                           {"P1": np.array([-1.0, 1.0]), "P0": np.array([0.0, 1.0])})
    assert scan["loss"].dims == ("P1", "P0")
    np.testing.assert_allclose(scan["loss"].sel(P1=-1.0), PENALTY)
    np.testing.assert_allclose(scan["loss"].sel(P1=1.0), [loss(0.1, 1.0), 0.0], atol=1e-12)
    assert scan["accepted"].sum() == 2


def test_gp_line_interpolates_the_trials():
    ds = study(np.arange(30) % 3 == 0)
    trial = int(ds.attrs["selected_trial"])
    v = np.append(np.linspace(-1, 2, 7), float(ds["voltage"].sel(trial=trial, gate="B1")))
    gp = plots.gp_line(ds, "B1", v, trial=trial)
    assert np.all(np.isfinite(gp["gp_mean"])) and np.all(gp["gp_sd"] >= 0)
    assert float(gp["gp_mean"][-1]) == pytest.approx(float(ds["loss"].sel(trial=trial)),
                                                      abs=0.05)


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def test_fig1(design, unit, tmp_path):
    V = dict(zip(GATES, [-1.0, 1.5, 0.2, 1.5, -1.0], strict=True))
    pot = potential_energy_meV(unit, V)
    assert_nontrivial(plots.plot_fig1({"model": design, "copy": design},
                                      {"model": pot, "copy": pot},
                                      {"model": V, "copy": V}), tmp_path)


def test_fig2_with_an_empty_category(unit, model, tmp_path):
    rng = np.random.default_rng(2)
    Z = rng.uniform(-1, 2, (40, 5))
    cuts = plots.potential_cuts(unit, Z, GATES, fixed_V={}, y_nm=0.0, material=MATERIAL)
    cats = np.array(["TN"] * 30 + ["FP"] * 6 + ["FN"] * 4)  # no TP
    cuts = cuts.assign_coords(category=("sample", cats))
    base = dict(zip(GATES, [0.0, 1.5, 0.0, 1.5, 0.0], strict=True))
    planes = [plots.svm_plane(model, base, "P0", "P1", (-1, 2), n=41),
              plots.svm_plane(model, base, "P0", "B1", (-1, 2), n=41)]
    metrics = {"n_test": 40, "accuracy": 0.9, "rejection_success": 0.95,
               "acceptance_success": None}
    assert_nontrivial(plots.plot_fig2(cuts, planes, learning_curve([100, 200, 400]),
                                      metrics=metrics, title="model"), tmp_path)


def test_fig2_single_training_size_and_no_plane(unit, tmp_path):
    cuts = plots.potential_cuts(unit, np.ones((3, 5)), GATES, fixed_V={}, y_nm=0.0,
                                material=MATERIAL).assign_coords(category=("sample", ["TN"] * 3))
    assert_nontrivial(plots.plot_fig2(cuts, [], learning_curve([100])), tmp_path)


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
    fig = plots.plot_fig3({"model": pitch, "experimental": pitch.isel(variant=[0])},
                          {"model": barrier})
    assert_nontrivial(fig, tmp_path)


def test_fig4a(tmp_path):
    assert_nontrivial(plots.plot_fig4a(), tmp_path)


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
    plane = plots.loss_scan(evaluate, base, GATES, 100.0, 0.5, {"P1": v, "P0": v})
    line = xr.merge([plots.loss_scan(evaluate, base, GATES, 100.0, 0.5, {"B1": v}),
                     plots.gp_line(ds, "B1", v, trial=trial)], combine_attrs="no_conflicts")
    assert_nontrivial(plots.plot_fig5(plane, line, title="synthetic"), tmp_path)


def test_fig6_two_designs_one_without_accepted_trials(levels, tmp_path):
    studies = {"model": study(np.arange(25) % 2 == 0), "experimental": study(np.zeros(5, bool))}
    fig = plots.plot_fig6(studies, {"model": levels, "experimental": None})
    assert_nontrivial(fig, tmp_path)


def test_fig6_no_study(tmp_path):
    assert_nontrivial(plots.plot_fig6({}, {}), tmp_path, min_kb=2)


@pytest.mark.parametrize("accepted", [True, False])
def test_fig8(accepted, levels, tmp_path):
    fig = plots.plot_fig8(chain(6, accepted), levels if accepted else None, title="chain3")
    assert_nontrivial(fig, tmp_path)


def test_validation(tmp_path):
    a = np.array([95.0, 105.0])
    t = np.array([[[[0.7], [0.3]], [[0.72], [0.3]]], [[[1.2], [0.3]], [[1.25], [0.31]]]])
    ds = xr.Dataset(
        {"t": (("geometry", "source", "pitch", "bond"), t),
         "translation_error": (("source", "pitch", "bond"), t[0] / t[1] - 1),
         "lcho_error": (("geometry", "pitch", "bond"), t[:, 0] / t[:, 1] - 1)},
        coords={"geometry": ["translation", "exact"], "source": ["lcho", "grid"], "pitch": a,
                "bond": [0]},
        attrs={"nominal_pitch_nm": 105.0},
    )
    assert_nontrivial(plots.plot_validation({"model": ds}), tmp_path)
    assert_nontrivial(plots.plot_validation({}), tmp_path / "empty", min_kb=2)


def test_samplers(tmp_path):
    rows = [{"config": "gp-penalty", "trials_to_target": 40, "trials_used": 40},
            {"config": "gp-penalty", "trials_to_target": None, "trials_used": 200},
            {"config": "random-penalty", "trials_to_target": None, "trials_used": 200}]
    assert_nontrivial(plots.plot_samplers(rows, tolerance=0.01), tmp_path)
    assert_nontrivial(plots.plot_samplers([], tolerance=0.01), tmp_path / "empty", min_kb=2)


@pytest.mark.parametrize("make", [lambda: plots.plot_fig1({}, {}, {}),
                                  lambda: plots.plot_fig3({}, {})], ids=["fig1", "fig3"])
def test_nothing_configured(make, tmp_path):
    assert_nontrivial(make(), tmp_path, min_kb=2)
