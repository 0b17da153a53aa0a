"""Training-set sampling, sharding and labelling (voltages in V, energies in meV, nm)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose, assert_array_equal

from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.io import load, missing_attributes, save
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.layouts.shapes import model_design
from qdlib.material import Material
from qdlib.states.labels import check_model, label_potential, labels_from_raw
from qdlib.states.schrodinger import crop_window
from qdlib.states.sites import HubbardSettings
from qdlib.states.trainset import (
    compute_shard,
    evaluate_samples,
    gather,
    potential_window,
    sample_voltages,
    shard_rows,
)
from qdlib.states.window import potential_at_pitch

GATES = ("B0", "P0", "B1", "P1", "B2")
BOX = [(-2.0, 2.0)] * 5


@pytest.fixture(scope="module")
def model_unit(paper_layers) -> tuple[xr.Dataset, np.ndarray]:
    """Unit potentials of the default model design on a coarse grid (h = 10 nm, dz = 5 nm)."""
    grid = LateralGrid.from_size(10.0, (600.0, 400.0))
    design = model_design(grid)
    stack = Heterostructure(paper_layers(130.0), "gates", 70.0).grid(5.0)
    return unit_potentials(PoissonProblem(design, stack)), design.dot_centres_nm


def synthetic_unit(gates: tuple[str, ...] = (*GATES, "A0"), h: float = 10.0) -> xr.Dataset:
    """Gaussian ``phi_g`` (V/V) under each gate, spaced 52.5 nm along x; A-gates off-axis."""
    x = np.arange(-200.0, 200.0 + h / 2, h)
    y = np.arange(-150.0, 150.0 + h / 2, h)
    X, Y = np.meshgrid(x, y)
    phi = []
    for k, g in enumerate(gates):
        cx, cy = ((k - 2) * 52.5, 0.0) if g[0] in "BP" else (0.0, 100.0)
        amp = 0.36 if g[0] == "P" else 0.15
        phi.append(amp * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * 30.0**2)))
    return xr.Dataset(
        {"phi": (("gate", "y", "x"), np.array(phi), {"units": "V/V", "long_name": "phi_g"}),
         "phi0": (("y", "x"), np.zeros(X.shape), {"units": "V", "long_name": "phi_0"})},
        coords={"gate": ("gate", list(gates)), "y": ("y", y, {"units": "nm"}),
                "x": ("x", x, {"units": "nm"})},
    )


CENTRES = np.array([[-52.5, 0.0], [52.5, 0.0]])
# Deep, separate synthetic wells whose plungers differ by up to 0.4 V (~140 meV, several
# orbital spacings): most samples pass the strict label, many of them detuned past the model.
DETUNED_BOX = [(-1.5, -0.5), (1.2, 1.6), (-1.0, 0.0), (1.2, 1.6), (-1.5, -0.5)]
MODEL_FLAGS = ("model_checked", "model_valid", "label_model")


# ----------------------------------------------------------------------------- sampling

def test_shard_rows_partition_the_stream():
    rows = [shard_rows(10, k, 3) for k in range(3)]
    assert [list(r) for r in rows] == [[0, 1, 2], [3, 4, 5], [6, 7, 8, 9]]
    with pytest.raises(ValueError, match="n_shards"):
        shard_rows(3, 0, 4)
    with pytest.raises(ValueError, match="shard"):
        shard_rows(10, 3, 3)


def test_samples_are_one_stream_whatever_the_sharding():
    whole = sample_voltages(101, BOX, seed=5)
    for n_shards in (1, 2, 4, 7):
        parts = [sample_voltages(101, BOX, seed=5, shard=k, n_shards=n_shards)
                 for k in range(n_shards)]
        assert_array_equal(np.concatenate(parts), whole)
    # The stream is default_rng(seed) scaled into the box.
    assert_array_equal(whole, -2.0 + 4.0 * np.random.default_rng(5).random((101, 5)))


def test_samples_are_seeded_and_inside_the_box():
    bounds = [(-2.0, 2.0), (0.0, 1.0), (-1.0, -0.5)]
    a = sample_voltages(500, bounds, seed=1)
    assert_array_equal(a, sample_voltages(500, bounds, seed=1))
    assert not np.array_equal(a, sample_voltages(500, bounds, seed=2))
    low, high = np.array(bounds).T
    assert np.all(a >= low) and np.all(a < high)
    assert_allclose(a.mean(axis=0), (low + high) / 2, atol=0.1 * (high - low).max())


@pytest.mark.parametrize(
    ("bounds", "seed", "match"),
    [([(1.0, 1.0)], 0, "low < high"), ([1.0, 2.0], 0, "shape"), ([(0.0, np.nan)], 0, "finite"),
     ([(0.0, 1.0)], -1, "seed"), ([(0.0, 1.0)], 1.5, "seed")],
)
def test_bad_sampling_arguments_raise(bounds, seed, match):
    with pytest.raises(ValueError, match=match):
        sample_voltages(10, bounds, seed=seed)


# ----------------------------------------------------------------------------- labels

def test_shards_give_identical_labels_bit_for_bit(model_unit):
    unit, centres = model_unit
    kw = dict(n_total=24, bounds_V=BOX, seed=3, window_gates=GATES, centres_nm=centres)
    whole = compute_shard(unit, **kw)
    shards = [compute_shard(unit, **kw, shard=k, n_shards=4) for k in (3, 1, 0, 2)]
    xr.testing.assert_identical(gather(shards), whole)
    assert whole["shortcut"].sum() > 0 and (whole["shortcut"] == 0).sum() > 0


def test_dataset_contract(model_unit, tmp_path):
    unit, centres = model_unit
    ds = compute_shard(unit, n_total=12, bounds_V=BOX, seed=0, window_gates=GATES,
                       centres_nm=centres, n0=4)
    assert missing_attributes(ds) == []
    assert dict(ds.sizes) == {"sample": 12, "gate": 5, "level": 4, "dot": 2, "pair": 1}
    assert list(ds["gate"].values) == list(GATES)
    assert ds["voltage"].dims == ("sample", "gate") and ds["voltage"].attrs["units"] == "V"
    assert ds["levels"].dims == ("sample", "level") and ds["levels"].attrs["units"] == "meV"
    assert ds["p_j"].dims == ("sample", "dot") and ds["saddle"].dims == ("sample", "pair")
    for flag in ("shortcut", "wells_separate", "label_strict", "label_paper", *MODEL_FLAGS):
        assert ds[flag].dtype == np.int8 and set(np.unique(ds[flag])) <= {0, 1}
        assert ds[flag].attrs["units"] == "1"
    assert ds["min_projection_weight"].dims == ("sample",)
    assert ds["min_projection_weight"].attrs["units"] == "1"
    assert ds.attrs["hubbard_min_projection_weight"] == 0.9
    assert ds.attrs["hubbard_method"] == "lcho" and ds.attrs["hubbard_margin_nm"] == 120.0
    # Levels are NaN exactly where the min V shortcut settled the label, and that is
    # where min V >= mu.
    unsolved = np.isnan(ds["levels"]).all("level")
    assert_array_equal(unsolved, ds["shortcut"] == 1)
    assert_array_equal(ds["shortcut"] == 1, ds["min_V"] >= ds.attrs["mu_meV"])
    # The stored raw quantities reproduce the stored labels.
    strict, paper = labels_from_raw(ds["levels"], ds["p_j"], ds["min_V"], ds["wells_separate"],
                                    p0=ds.attrs["p0"], mu_meV=ds.attrs["mu_meV"])
    assert_array_equal(strict, ds["label_strict"] == 1)
    assert_array_equal(paper, ds["label_paper"] == 1)
    # It survives a NetCDF round trip, and a reloaded shard gathers.
    save(ds, tmp_path / "shard.nc")
    xr.testing.assert_identical(gather([load(tmp_path / "shard.nc")]), load(tmp_path / "shard.nc"))


def test_model_flags_and_their_contract():
    """Only strict-accepted samples are checked; the model label is strict and valid; the
    weight is NaN where unchecked and below the threshold where a weight made it invalid."""
    ds = compute_shard(synthetic_unit(GATES), n_total=16, bounds_V=DETUNED_BOX, seed=2,
                       window_gates=GATES, centres_nm=CENTRES)
    assert missing_attributes(ds) == []
    checked, valid = ds["model_checked"] == 1, ds["model_valid"] == 1
    assert_array_equal(checked, ds["label_strict"] == 1)
    assert_array_equal(ds["label_model"], ds["label_strict"] & ds["model_valid"])
    assert not np.any(valid & ~checked)
    weight = ds["min_projection_weight"]
    assert np.all(np.isnan(weight[~checked]))
    assert np.all(weight[valid] >= 0.9)
    assert np.all(weight.where(checked & ~valid).fillna(0.0) < 0.9)
    # Both outcomes occur among the strict-accepted samples.
    assert 0 < int(ds["label_model"].sum()) < int(ds["label_strict"].sum())


def test_model_label_is_the_check_on_the_window_bo_evaluates():
    """Symmetric plungers: a two-site model; the right plunger 0.1 V lower (~36 meV, past the
    ~29 meV orbital spacing): strict-accepted, no model. The check runs on the BO's window
    (potential_at_pitch at the nominal pitch, hubbard.margin_nm), not the labelling window."""
    unit = synthetic_unit(GATES)
    Z = np.array([[-1.0, 1.5, -0.5, 1.5, -1.0], [-1.0, 1.5, -0.5, 1.4, -1.0]])
    settings = HubbardSettings(margin_nm=110.0)
    ds = evaluate_samples(unit, Z, window_gates=GATES, centres_nm=CENTRES, window_margin_nm=100,
                          hubbard=settings)
    assert_array_equal(ds["label_strict"], [1, 1])
    assert_array_equal(ds["model_valid"], [1, 0])
    assert_array_equal(ds["label_model"], [1, 0])
    assert ds["min_projection_weight"][0] > 0.9 > ds["min_projection_weight"][1]
    for i, z in enumerate(Z):
        bo = potential_at_pitch(unit, z, centres_nm=CENTRES, material=Material(),
                                pitch_nm=105.0, margin_nm=110.0)
        assert bo.potential.shape == (1 + 2 * 110 // 10, 1 + (105 + 2 * 110) // 10)
        c = check_model(bo.potential, bo.centres_nm, settings=settings)
        assert ds["model_valid"][i] == c.valid
        assert_allclose(ds["min_projection_weight"][i], c.min_projection_weight, rtol=1e-8,
                        atol=1e-12)


def test_model_flags_do_not_depend_on_the_sharding():
    kw = dict(n_total=16, bounds_V=DETUNED_BOX, seed=2, window_gates=GATES, centres_nm=CENTRES)
    unit = synthetic_unit(GATES)
    whole = compute_shard(unit, **kw)
    shards = [compute_shard(unit, **kw, shard=k, n_shards=3) for k in (2, 0, 1)]
    xr.testing.assert_identical(gather(shards), whole)
    assert 0 < int(whole["label_model"].sum()) < int(whole["label_strict"].sum())


def test_labels_agree_with_label_potential_on_the_cropped_plane(model_unit):
    unit, centres = model_unit
    Z = sample_voltages(10, BOX, seed=8)
    ds = evaluate_samples(unit, Z, window_gates=GATES, centres_nm=centres, window_margin_nm=100)
    for i, z in enumerate(Z):
        V = crop_window(potential_energy_meV(unit, z), centres, 100.0)
        r = label_potential(V, centres)
        assert_allclose(ds["min_V"][i], r.min_V_meV, rtol=1e-12)
        assert_allclose(ds["levels"][i], r.levels_meV, rtol=1e-10)
        assert_allclose(ds["p_j"][i], r.p_j, atol=1e-10)
        assert ds["label_strict"][i] == r.label_strict
        assert ds["label_paper"][i] == r.label_paper
        assert ds["wells_separate"][i] == r.wells_separate


def test_accepted_fraction_is_plausible_for_the_model_design(model_unit):
    """Uniform [-2, 2]^5 V: percent-level acceptance, a fifth settled by the shortcut."""
    unit, centres = model_unit
    ds = compute_shard(unit, n_total=400, bounds_V=BOX, seed=0, window_gates=GATES,
                       centres_nm=centres)
    shortcut = float(ds["shortcut"].mean())
    paper, strict = float(ds["label_paper"].mean()), float(ds["label_strict"].mean())
    assert 0.05 < shortcut < 0.5
    assert 0.002 <= paper <= 0.06
    assert strict <= paper
    assert np.all(ds["label_paper"] >= ds["label_strict"])  # strict adds a condition
    assert np.all(ds["label_strict"] >= ds["label_model"])  # and the model another
    solved = ds["levels"].isel(level=-1).dropna("sample")
    assert float((solved <= ds.attrs["mu_meV"]).mean()) > 0.8  # (b) rarely decides


# ----------------------------------------------------------------------------- gates

def test_fixed_voltages_of_other_gates_are_applied():
    unit = synthetic_unit()
    Z = np.array([[-1.0, 1.5, -0.5, 1.5, -1.0], [0.5, 2.0, 0.0, 1.0, -2.0]])
    for a0 in (-1.0, 2.0):
        ds = evaluate_samples(unit, Z, window_gates=GATES, centres_nm=CENTRES,
                              fixed_voltages={"A0": a0}, window_margin_nm=100.0)
        for i, z in enumerate(Z):
            full = dict(zip(GATES, z, strict=True)) | {"A0": a0}
            V = crop_window(potential_energy_meV(unit, full), CENTRES, 100.0)
            assert_allclose(ds["min_V"][i], float(V.min()), rtol=1e-12)
        assert ds.attrs["fixed_voltages_V"] == f'{{"A0": {a0}}}'


def test_window_gates_may_come_in_any_order():
    unit = synthetic_unit()
    z = {"B0": -1.0, "P0": 1.5, "B1": -0.5, "P1": 1.0, "B2": 0.3, "A0": 0.7}
    order = ("P1", "A0", "B1", "B0", "P0")
    win = potential_window(unit, window_gates=order, centres_nm=CENTRES,
                           fixed_voltages={"B2": z["B2"]})
    expected = crop_window(potential_energy_meV(unit, z), CENTRES, 120.0)
    assert_allclose(win.potential([z[g] for g in order]), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("window", "fixed", "match"),
    [((*GATES[:4], "X9"), {"A0": 0.0, "B2": 0.0}, "unknown gate"),
     (GATES, {"A0": 0.0, "Q": 1.0}, "unknown gate"),
     (GATES, {}, r"no voltage for gates \['A0'\]"),
     (GATES, {"A0": 0.0, "B1": 1.0}, "both sampled"),
     (("P0", "P0"), {}, "repeated"),
     (GATES, {"A0": np.inf}, "finite")],
)
def test_bad_gate_names_raise(window, fixed, match):
    with pytest.raises(ValueError, match=match):
        evaluate_samples(synthetic_unit(), np.zeros((1, len(window))), window_gates=window,
                         centres_nm=CENTRES, fixed_voltages=fixed)


def test_voltages_of_the_wrong_width_raise():
    with pytest.raises(ValueError, match=r"shape \(n, 5\)"):
        evaluate_samples(synthetic_unit(GATES), np.zeros((3, 4)), window_gates=GATES,
                         centres_nm=CENTRES)


# ----------------------------------------------------------------------------- gather

@pytest.fixture(scope="module")
def synthetic_shards() -> list[xr.Dataset]:
    unit = synthetic_unit(GATES)
    return [compute_shard(unit, n_total=9, bounds_V=BOX, seed=1, shard=k, n_shards=3,
                          window_gates=GATES, centres_nm=CENTRES) for k in range(3)]


def test_gather_orders_shards_by_sample(synthetic_shards):
    ds = gather(synthetic_shards[::-1])
    assert_array_equal(ds["sample"], np.arange(9))
    assert_array_equal(ds["voltage"], sample_voltages(9, BOX, seed=1))


def test_gather_rejects_inconsistent_shards(synthetic_shards):
    a, b, c = synthetic_shards
    with pytest.raises(ValueError, match="no shards"):
        gather([])
    with pytest.raises(ValueError, match="missing"):
        gather([a, b])
    with pytest.raises(ValueError, match="overlap"):
        gather([a, b, c, b])
    with pytest.raises(ValueError, match="mu_meV"):
        gather([a, b, c.assign_attrs(mu_meV=-100.0)])
    with pytest.raises(ValueError, match="voltage_high"):
        gather([a, b, c.assign(voltage_high=c["voltage_high"] + 1)])
    with pytest.raises(ValueError, match="variables"):
        gather([a, b, c.drop_vars("saddle")])
