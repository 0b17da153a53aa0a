"""Parametric 2D arrays (``kind: array``): the ``[1, N]`` array is the model chain, a symmetric
2x2 plaquette is C4-symmetric (coverage, unit potentials, t on its four bonds), bonds and
diagonals index the lattice, and bad sizes give their errors."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from test_config_checks import TEST, run_snakemake

from qdlib.config import ConfigError, design_hubbard, validate
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.hubbard.levels import lever_arms
from qdlib.hubbard.model import hubbard_parameters
from qdlib.layouts.arrays import (
    array_bonds,
    array_design,
    array_footprints,
    diagonal_pairs,
    tuned_gates,
)
from qdlib.layouts.design import build_design, design_dataset, resolve_record, runs_window
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.layouts.shapes import model_design
from qdlib.material import Material
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import lattice_point, lattice_potential
from qdlib.plots.tuning_figures import plot_lattice
from qdlib.states.labels import label_potential
from qdlib.states.sites import HubbardSettings, site_model
from qdlib.tables.lattice import lattice_vs_barrier
from qdlib.tuning.loss import Evaluation, Targets, capped, check_evaluation
from qdlib.tuning.physics import DotArray, LatticeObjective
from qdlib.tuning.settings import BOSettings, StudySpec
from qdlib.tuning.studies import LatticeInputs, StudyContext, tune_lattice
from qdlib.tuning.warm_start import lattice_warm_start

RTOL = 1e-8  # the Poisson solver's tolerance (config default poisson.rtol)
SQUARE = LateralGrid.from_size(10.0, (300.0, 300.0))
# A plaquette whose bars fit between the rows: length + width below the pitch.
PLAQUETTE = {"shape": (2, 2), "barrier_length_nm": 60.0}


def _rotate(a: np.ndarray) -> np.ndarray:
    """``a(y, x)`` on a square grid symmetric about 0, turned by +90 degrees:
    ``a'(x, y) = a(y, -x)``."""
    return a[..., ::-1, :].swapaxes(-1, -2)


def _rotation_map(coverage: np.ndarray) -> list[int]:
    """For each gate, the gate its coverage turns into under a +90 degree rotation."""
    turned = _rotate(coverage)
    out = []
    for cov in turned:
        match = [k for k, other in enumerate(coverage) if np.abs(other - cov).max() < 1e-12]
        assert len(match) == 1, "a rotated gate is no gate of the design"
        out.append(match[0])
    return out


@pytest.mark.parametrize("n_dots", [2, 4])
def test_a_one_row_array_is_the_model_chain(n_dots):
    grid = LateralGrid.from_size(5.0, (600.0, 400.0))
    model, array = model_design(grid, n_dots=n_dots), array_design(grid, shape=(1, n_dots))
    assert array.names == tuple(
        name.replace("B", "BH0_").replace("P", "P0_") for name in model.names
    )
    assert array.roles == model.roles
    np.testing.assert_array_equal(array.coverage, model.coverage)
    np.testing.assert_array_equal(array.dot_centres_nm, model.dot_centres_nm)
    # A column is the same chain turned by -90 degrees (dot 0 on top), gate for gate:
    # column(x, y) = model(-y, x) on the transposed box.
    column = array_design(LateralGrid(x_nm=grid.y_nm, y_nm=grid.x_nm), shape=(n_dots, 1))
    assert column.names == tuple(
        f"BV{name[1:]}_0" if name[0] == "B" else f"{name}_0" for name in model.names
    )
    np.testing.assert_allclose(column.coverage, model.coverage[:, :, ::-1].swapaxes(1, 2),
                               atol=1e-12)


def test_the_two_dot_array_has_the_model_designs_potentials_labels_and_t(paper_layers):
    grid = LateralGrid.from_size(10.0, (400.0, 300.0))
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0).grid(5.0)
    voltages = [-2.0, 1.2, 0.72, 1.2, -2.0]  # B0 P0 B1 P1 B2, the model's table point
    out = {}
    for kind, design in (("model", model_design(grid)), ("array", array_design(grid))):
        units = unit_potentials(PoissonProblem(design, stack), rtol=RTOL)
        V = potential_energy_meV(units, voltages)
        out[kind] = (
            units["phi"].values,
            label_potential(V, design.dot_centres_nm),
            site_model(V, design.dot_centres_nm, material=Material(),
                       settings=HubbardSettings(n_shell=4, coulomb="fourier")
                       ).require().t_meV[0, 1],
        )
    (phi_m, label_m, t_m), (phi_a, label_a, t_a) = out["model"], out["array"]
    assert np.abs(phi_a - phi_m).max() <= 10 * RTOL * np.abs(phi_m).max()
    assert (label_a.label_strict, label_a.label_paper) == (label_m.label_strict,
                                                          label_m.label_paper)
    np.testing.assert_allclose(label_a.levels_meV, label_m.levels_meV, rtol=1e-9)
    np.testing.assert_allclose(t_a, t_m, rtol=1e-9)
    assert abs(t_m) > 0.01  # a coupled double dot, not a trivial zero


def test_lattice_bonds_and_diagonals():
    bonds = array_bonds((2, 3))
    assert [b.dots for b in bonds] == [(0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5)]
    assert [b.barrier for b in bonds] == ["BH0_1", "BH0_2", "BH1_1", "BH1_2",
                                          "BV1_0", "BV1_1", "BV1_2"]
    assert diagonal_pairs((2, 3)) == ((0, 4), (1, 3), (1, 5), (2, 4))
    assert diagonal_pairs((1, 4)) == ()
    # On a rectangular lattice every bond's barrier sits midway between its dots, and the
    # closing bars half a pitch beyond the outer dots, across the bond they would make.
    a_x, a_y = 105.0, 120.0
    outlines, _, centres = array_footprints(shape=(2, 3), pitch_y_nm=a_y,
                                            barrier_length_nm=60.0)
    by_name = {fp.name: fp for fp in outlines}

    def middle(name):
        x0, x1, y0, y1 = by_name[name].bounds()
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2]), (x1 - x0, y1 - y0)

    for bond in bonds:
        np.testing.assert_allclose(middle(bond.barrier)[0], centres[list(bond.dots)].mean(0))
    for r in range(2):
        for c, dot, side in ((0, 3 * r, -1), (3, 3 * r + 2, 1)):
            at, size = middle(f"BH{r}_{c}")
            np.testing.assert_allclose(at, centres[dot] + [side * a_x / 2, 0])
            assert size == (15.0, 60.0)  # long along y
    for c in range(3):
        for r, dot, side in ((0, c, 1), (2, 3 + c, -1)):
            at, size = middle(f"BV{r}_{c}")
            np.testing.assert_allclose(at, centres[dot] + [0, side * a_y / 2])
            assert size == (60.0, 15.0)  # long along x


def test_a_rectangular_lattice_has_its_two_pitches():
    _, _, centres = array_footprints(shape=(2, 2), pitch_y_nm=120.0, barrier_length_nm=60.0)
    np.testing.assert_allclose(centres, [[-52.5, 60.0], [52.5, 60.0], [-52.5, -60.0],
                                         [52.5, -60.0]])


def test_the_plaquette_coverage_is_c4_symmetric():
    design = array_design(SQUARE, **PLAQUETTE, screen_diameter_nm=30.0)
    turn = _rotation_map(design.coverage)
    roles = np.array(design.roles)
    assert np.array_equal(roles[turn], roles)
    assert sorted(turn) == list(range(len(turn)))  # a permutation of the gates
    p = [design.names.index(f"P{r}_{c}") for r, c in ((0, 0), (0, 1), (1, 1), (1, 0))]
    # +90 degrees takes the top-left dot's plunger to the bottom-left one's, and so on.
    assert [turn[j] for j in p] == [p[3], p[0], p[1], p[2]]


@pytest.fixture(scope="module")
def plaquette_units(paper_layers):
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0).grid(5.0)
    design = array_design(SQUARE, **PLAQUETTE)
    return design, unit_potentials(PoissonProblem(design, stack), rtol=RTOL)


def test_the_plaquette_unit_potentials_are_c4_symmetric(plaquette_units):
    design, units = plaquette_units
    phi = units["phi"].values
    turn = _rotation_map(design.coverage)
    diff = np.abs(_rotate(phi) - phi[turn]).max() / np.abs(phi).max()
    assert diff <= 10 * RTOL


def test_equal_t_on_the_four_bonds_at_symmetric_voltages(plaquette_units):
    design, units = plaquette_units
    voltages = {
        name: (1.2 if role == "plunger" else
               -2.0 if name in {"BH0_0", "BH1_0", "BH0_2", "BH1_2", "BV0_0", "BV0_1", "BV2_0",
                                "BV2_1"} else 0.6)
        for name, role in zip(design.names, design.roles, strict=True)
    }
    settings = HubbardSettings(n_shell=4, coulomb="fourier")
    V = potential_energy_meV(units, voltages)
    dots = site_model(V, design.dot_centres_nm, material=Material(), settings=settings).require()
    t = dots.t_meV
    bonds = [t[b.dots] for b in array_bonds((2, 2))]
    diagonals = [t[pair] for pair in diagonal_pairs((2, 2))]
    assert np.min(np.abs(bonds)) > 1e-3, bonds  # the dots are coupled...
    np.testing.assert_allclose(bonds, bonds[0], rtol=1e-6)  # ...equally, on every bond
    np.testing.assert_allclose(diagonals, diagonals[0], rtol=1e-6)
    assert np.abs(diagonals[0]) < 0.5 * np.abs(bonds[0])
    np.testing.assert_allclose(dots.e_meV, dots.e_meV[0], rtol=1e-6)
    # A broken symmetry shows: a higher barrier on one bond weakens it alone.
    voltages["BH0_1"] -= 0.1
    V = potential_energy_meV(units, voltages)
    t = site_model(V, design.dot_centres_nm, material=Material(), settings=settings).require().t_meV
    assert abs(t[0, 1]) < 0.9 * abs(bonds[0])


@pytest.mark.parametrize(
    ("sizes", "words"),
    [
        ({"shape": (1, 1)}, "at least two dots"),
        ({"shape": (2, 2)}, "touch or overlap"),  # 120 nm bars cross between the rows
        ({"shape": (2, 2), "barrier_length_nm": 60.0, "pitch_y_nm": 80.0}, "pitch_y_nm = 80"),
        ({"shape": (3, 1), "pitch_nm": 80.0}, "^pitch_nm = 80"),  # a column: a_y = pitch_nm
        ({"shape": (1, 2), "plunger_diameter_nm": -5.0}, "plunger_diameter_nm = -5"),
        ({"shape": (2, 2), "barrier_length_nm": 60.0, "screen_diameter_nm": 200.0},
         "touch or overlap"),
    ],
)
def test_bad_sizes_give_their_errors(sizes, words):
    with pytest.raises(ValueError, match=words):
        array_footprints(**sizes)


def test_an_array_beyond_the_grid_names_its_gate():
    with pytest.raises(ValueError, match="beyond the grid"):
        array_design(LateralGrid.from_size(10.0, (200.0, 200.0)), **PLAQUETTE)


# ------------------------------------------------------------------ arrays in the config


def _with_plaquette(**change) -> dict:
    config = copy.deepcopy(TEST)
    config["designs"]["plaq"] = {"kind": "array", "shape": [2, 2], "barrier_length_nm": 60.0,
                                 "grid": {"spacing_nm": 10.0, "size_nm": [300.0, 300.0]},
                                 **change}
    return config


def test_an_array_may_set_the_basis_of_its_hubbard_evaluation():
    config = validate(_with_plaquette(hubbard={"method": "grid"}))
    own = design_hubbard(config, "plaq")
    assert own == {**config["hubbard"], "method": "grid"} and config["hubbard"]["method"] == "lcho"
    assert design_hubbard(config, "model") == config["hubbard"]  # no block: the run's
    with pytest.raises(ConfigError, match=r"designs.plaq.hubbard"):
        validate(_with_plaquette(hubbard={"coulomb": "fourier"}))  # the basis only


def test_a_plaquette_config_builds_the_plaquette():
    config = validate(_with_plaquette())
    spec = config["designs"]["plaq"]
    assert not runs_window(spec) and runs_window({"kind": "array", "shape": [1, 3]})
    design = build_design(spec, config["grid"])
    np.testing.assert_array_equal(design.coverage, array_design(SQUARE, **PLAQUETTE).coverage)
    assert resolve_record(spec, design).nominal_pitch_nm == 105.0


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"shape": [1, 1]}, "designs.plaq.shape"),
        ({"barrier_length_nm": 120.0}, "designs.plaq.barrier_length_nm"),
        ({"pitch_y_nm": 80.0}, "designs.plaq.pitch_y_nm"),
        ({"screen_diameter_nm": 200.0}, "designs.plaq.screen_diameter_nm"),
        ({"grid": {"spacing_nm": 10.0, "size_nm": [200.0, 200.0]}},
         "designs.plaq.grid.size_nm"),
        ({"shape": [2, 2, 2]}, "designs.plaq.shape"),
        ({"shape": [3, 1], "pitch_nm": 80.0}, "designs.plaq.pitch_nm"),
    ],
)
def test_bad_arrays_name_their_key(change, key):
    with pytest.raises(ConfigError) as info:
        validate(_with_plaquette(**change))
    assert f"config error at '{key}'" in str(info.value), str(info.value)


def test_a_study_of_a_2d_array_needs_its_lattice_table_and_every_bond_in_the_loss():
    config = _with_plaquette()
    config["bo"]["studies"]["onPlaq"] = {"design": "plaq", "t_target_meV": 0.1}
    with pytest.raises(ConfigError, match=r"'bo.studies.onPlaq.design'.*has none"):
        validate(config)
    config["designs"]["plaq"]["lattice_table"] = {
        "voltages_V": {**dict.fromkeys(tuned_gates((2, 2)), 0.5),
                       **{g: -2.0 for g in ("BH0_0", "BH0_2", "BH1_0", "BH1_2", "BV0_0",
                                            "BV0_1", "BV2_0", "BV2_1")}},
        "barrier_V": [0.5, 0.6]}
    assert validate(config)["bo"]["studies"]["onPlaq"]["design"] == "plaq"
    for key, value, where, words in [
        ("loss", "paper", "bo.studies.onPlaq.design", "scores every bond"),
        ("warm_start_trials", 0, "bo.warm_start_trials", "0 start points for bo.studies.onPlaq"),
        ("equalise_tol_meV", None, "bo.equalise_tol_meV", "equalised in every trial"),
    ]:
        bad = copy.deepcopy(config)
        bad["bo"][key] = value
        with pytest.raises(ConfigError, match=rf"'{re.escape(where)}'.*{words}"):
            validate(bad)
    table = "designs.plaq.lattice_table"
    for change, where, words in [
        ({"barrier_gates": ["BH0_0"]}, f"{table}.barrier_gates", r"\['BH0_0'\] are no bond"),
        ({"barrier_V": [0.5, 2.5]}, table, r"\[2.5\] V lie outside the study.s voltage box"),
    ]:
        bad = copy.deepcopy(config)
        bad["designs"]["plaq"]["lattice_table"].update(change)
        with pytest.raises(ConfigError, match=rf"'{re.escape(where)}'.*{words}"):
            validate(bad)


@pytest.mark.workflow
def test_snakemake_solves_a_plaquette_without_the_window_pipeline(tmp_path):
    run = run_snakemake(_with_plaquette(), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "results/test/plaq/unit_potentials.nc" in run.stdout
    assert "results/test/plaq/trainset" not in run.stdout
    assert "results/test/plaq/svm" not in run.stdout


# ------------------------------------------------------------------ Hubbard model on the lattice


def test_the_plaquette_table_has_c4_equal_bonds_and_a_monotonic_t(plaquette_units):
    design, units = plaquette_units
    outer = [g for g in design.names if g[0] == "B" and g not in
             {b.barrier for b in array_bonds((2, 2))}]
    inner = [b.barrier for b in array_bonds((2, 2))]
    base = {g: 1.2 if r == "plunger" else -2.0 for g, r in
            zip(design.names, design.roles, strict=True)}
    table = lattice_vs_barrier(
        units, base, inner, [0.45, 0.6, 0.75], shape=(2, 2),
        centres_nm=design.dot_centres_nm, material=Material(),
        settings=HubbardSettings(n_shell=4, coulomb="fourier"),
    )
    assert len(outer) == 8 and list(table["bond_barrier"].values) == inner
    for name in (*table.coords, *table.data_vars):
        assert table[name].attrs.get("units") and table[name].attrs.get("long_name"), name
    valid = table["valid"].values
    assert valid[:2].all() and not valid[2]  # 0.75 V: the s-orbitals leave the 4 lowest states
    assert "barriers 0.75 V" in table.attrs["failures"]
    assert np.isnan(table["t"].values[2]).all()
    t = table["abs_t"].values[valid]
    np.testing.assert_allclose(t, t[:, :1] * np.ones((1, 4)), rtol=1e-6)  # C4: all bonds equal
    assert t[1, 0] > 5 * t[0, 0]  # a lower barrier couples the dots more
    diag = np.abs(table["t_diagonal"].values[valid])
    assert np.all(diag < 0.2 * t[:, :2])
    U = table["U"].values[valid]
    np.testing.assert_allclose(U, U[:, :1] * np.ones((1, 4)), rtol=1e-6)
    assert np.all((U > 1.0) & (U < 30.0))  # meV: a dot of ~70 nm in GaAs-like material
    J = table["J"].values[valid]
    i, j = table["bond_dots"].values.T
    U_bond = 2 / (1 / U[:, i] + 1 / U[:, j])
    np.testing.assert_allclose(J, 4 * t**2 / U_bond, rtol=0.1)  # |t| << U: J = 4 t^2 / U
    # Each dot's own plunger is its strongest lever arm, equal for all four by symmetry.
    arms = table["lever_arm"].sel(barrier_voltage=0.6)
    plungers = [f"P{j // 2}_{j % 2}" for j in range(4)]
    own = [float(arms.sel(dot=j, gate=g)) for j, g in enumerate(plungers)]
    np.testing.assert_allclose(own, own[0], rtol=1e-6)
    assert [design.names[k] for k in arms.values.argmin(axis=1)] == plungers and own[0] < 0
    # The row's own orbitals give the arms that a separate lever-arm solve gives.
    direct = lever_arms(units, {**base, **dict.fromkeys(inner, 0.6)},
                        centres_nm=design.dot_centres_nm, material=Material(),
                        settings=HubbardSettings(n_shell=4, coulomb="fourier"))
    np.testing.assert_allclose(arms.values, direct.values, rtol=1e-10, atol=1e-10)


def test_the_lattice_table_refuses_bad_input(plaquette_units):
    design, units = plaquette_units
    base = dict.fromkeys(design.names, 0.0)
    kwargs = {"shape": (2, 2), "centres_nm": design.dot_centres_nm, "material": Material()}
    with pytest.raises(KeyError, match="no gate named"):
        lattice_vs_barrier(units, base, ["B9"], [0.5], **kwargs)
    with pytest.raises(ValueError, match="finite 1D"):
        lattice_vs_barrier(units, base, ["BH0_1"], [np.nan], **kwargs)
    with pytest.raises(ValueError, match="has 6 dot centres"):
        lattice_vs_barrier(units, base, ["BH0_1"], [0.5], **{**kwargs, "shape": (2, 3)})


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"voltages_V": {"P0_0": 1.0}, "barrier_V": [0.5]}, "lattice_table.voltages_V"),
        ({"voltages_V": "ALL", "barrier_gates": ["B1"], "barrier_V": [0.5]},
         "lattice_table.barrier_gates"),
        ({"voltages_V": "ALL", "barrier_gates": ["P0_0"], "barrier_V": [0.5]},
         "lattice_table.barrier_gates"),
    ],
)
def test_a_bad_lattice_table_names_its_key(table, key):
    if table["voltages_V"] == "ALL":
        table["voltages_V"] = dict.fromkeys(array_design(SQUARE, **PLAQUETTE).names, 0.0)
    with pytest.raises(ConfigError) as info:
        validate(_with_plaquette(lattice_table=table))
    assert f"config error at 'designs.plaq.{key}'" in str(info.value), str(info.value)


def test_the_lattice_figure_shows_the_strongest_valid_point(plaquette_units, paper_layers,
                                                           tmp_path):
    design, units = plaquette_units
    base = {g: 1.2 if r == "plunger" else -2.0 for g, r in
            zip(design.names, design.roles, strict=True)}
    inner = [b.barrier for b in array_bonds((2, 2))]
    table = lattice_vs_barrier(
        units, base, inner, [0.5, 0.6, 0.75], shape=(2, 2), centres_nm=design.dot_centres_nm,
        material=Material(), settings=HubbardSettings(n_shell=4, coulomb="fourier"),
    )
    point = lattice_point(table)
    assert point == 1  # 0.75 V holds no model; 0.6 V couples more than 0.5 V
    V = lattice_potential(units, table, point, material=Material())
    at_point = {**base, **dict.fromkeys(inner, 0.6)}
    np.testing.assert_allclose(V, potential_energy_meV(units, at_point))
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0)
    ds = design_dataset(design, stack, stack.grid(5.0), resolve_record(
        {"kind": "array", "shape": [2, 2]}, design))
    fig = plot_lattice(ds, V, table, point, name="plaquette")
    titles = [ax.get_title() for ax in fig.axes]
    assert any("barriers 0.6 V" in t for t in titles) and any("(1 invalid)" in t for t in titles)
    save_png(fig, tmp_path / "lattice.png")
    assert (tmp_path / "lattice.png").stat().st_size > 20_000
    none = table.assign(valid=table["valid"] * False)
    assert lattice_point(none) is None
    texts = [t.get_text() for ax in plot_lattice(ds, None, none, None, name="p").axes
             for t in ax.texts]
    assert any("no valid point" in t for t in texts)


def test_the_lattice_table_equalises_the_plungers(plaquette_units):
    design, units = plaquette_units
    inner = [b.barrier for b in array_bonds((2, 2))]
    base = {g: 1.2 if r == "plunger" else -2.0 for g, r in
            zip(design.names, design.roles, strict=True)}
    base["P0_0"] = 1.25  # one dot detuned by its own plunger
    kwargs = {"shape": (2, 2), "centres_nm": design.dot_centres_nm, "material": Material(),
              "settings": HubbardSettings(n_shell=4, coulomb="fourier")}
    plain = lattice_vs_barrier(units, base, inner, [0.5, 0.6], **kwargs)
    tuned = lattice_vs_barrier(units, base, inner, [0.5, 0.6], equalise_tol_meV=1e-3, **kwargs)
    # The figure's potential is the corrected one: the row's plungers, not the base ones.
    V = lattice_potential(units, tuned, 1, material=Material())
    rows = zip(tuned.attrs["plunger_gates"], tuned["plunger_V"].values[1], strict=True)
    corrected = {**base, **dict.fromkeys(inner, 0.6), **dict(rows)}
    np.testing.assert_allclose(V, potential_energy_meV(units, corrected))
    assert corrected["P0_0"] < 1.25
    assert tuned["valid"].values.all()
    spread = np.ptp(tuned["e"].values, axis=1)
    assert np.all(spread <= 1e-3) and np.all(np.ptp(plain["e"].values, axis=1) > 1.0)
    # The correction lowers the detuned plunger back towards the others, and the dots, now
    # symmetric again, have C4-equal bonds.
    P = tuned["plunger_V"].values
    assert np.all(P[:, 0] < 1.25) and np.allclose(P[:, 1:], P[:, 1:2], atol=1e-3)
    t = tuned["abs_t"].values
    np.testing.assert_allclose(t, t[:, :1] * np.ones((1, 4)), rtol=0.05)
    np.testing.assert_array_equal(plain["plunger_V"].values[:, 0], [1.25, 1.25])
    # A box the correction would leave: the row is refused with the reason.
    boxed = lattice_vs_barrier(units, base, inner, [0.5], equalise_tol_meV=1e-3,
                               bounds_V=(1.0, 1.201), **kwargs)  # the others must rise
    assert not boxed["valid"].values.any()
    assert "equalising the plungers" in boxed.attrs["failures"]


# ------------------------------------------------------------------ tuning on the lattice

FAST = HubbardSettings(n_shell=4, coulomb="fourier")
INNER = [b.barrier for b in array_bonds((2, 2))]
BONDS = tuple(b.dots for b in array_bonds((2, 2)))


def _plaquette_dots(design, units, settings=FAST) -> DotArray:
    tuned = tuned_gates((2, 2))
    return DotArray(unit=units, tuned=tuned, fixed_V=dict.fromkeys(
        [g for g in design.names if g not in tuned], -2.0), centres_nm=design.dot_centres_nm,
        bounds_V=(-2.0, 2.0), hubbard=settings)


def test_the_tuned_gates_are_the_plungers_and_the_bond_barriers():
    assert tuned_gates((2, 2)) == ("P0_0", "P0_1", "P1_0", "P1_1", *INNER)
    assert INNER == ["BH0_1", "BH1_1", "BV1_0", "BV1_1"]
    assert tuned_gates((1, 3)) == ("P0_0", "P0_1", "P0_2", "BH0_1", "BH0_2")


def test_the_lattice_loss_scores_every_bond():
    ev = Evaluation(accepted=True, decision=1.0, t_meV=np.array([0.1, -0.1, 0.1, 0.2]),
                    U_meV=np.full(4, 9.0), e_meV=np.zeros(4))
    per_bond = Targets(t_meV=[0.1] * 4, loss="lattice")
    # Three bonds on target contribute 0; the fourth at 2 t~ gives log10(3/2), capped.
    assert per_bond.loss_of(ev) == pytest.approx(capped(np.log10(1.5)), rel=1e-12)
    # The two-dot loss sees the loss bond only, which is on target.
    assert Targets(t_meV=[0.1] * 4).loss_of(ev) == 0.0
    # With one bond, the lattice loss is the Hubbard loss, U term included.
    one = Evaluation(accepted=True, decision=1.0, t_meV=np.array([0.05]),
                     U_meV=np.array([9.0, 9.9]), e_meV=np.zeros(2))
    for U in (None, 9.0):
        assert (Targets(t_meV=[0.1], U_meV=U, loss="lattice").loss_of(one)
                == Targets(t_meV=[0.1], U_meV=U).loss_of(one))
    # An untargeted (NaN) bond does not count.
    assert Targets(t_meV=[0.1, np.nan, 0.1, 0.1], loss="lattice").loss_of(ev) == pytest.approx(
        capped(np.log10(1.5)), rel=1e-12)


def test_an_accepted_lattice_evaluation_has_as_many_dots_as_bonds():
    ev = Evaluation(accepted=True, decision=1.0, t_meV=np.full(4, 0.1), U_meV=np.full(4, 9.0),
                    e_meV=np.zeros(4))
    check_evaluation(ev, np.full(4, 0.1), n_dots=4)
    with pytest.raises(ValueError, match="U_meV has 4 values, expected 0 or 5"):
        check_evaluation(ev, np.full(4, 0.1))  # a chain of four bonds has five dots


def test_the_lattice_objective_reads_t_on_the_bonds(plaquette_units):
    design, units = plaquette_units
    dots = _plaquette_dots(design, units)
    objective = LatticeObjective(dots=dots, bonds=BONDS)
    v = np.array([1.2] * 4 + [0.6] * 4)
    ev = objective(v, 105.0)
    assert ev.accepted and ev.invalid_reason == ""
    # The decision is the validity check's margin: the smallest weight over the threshold.
    assert ev.decision == pytest.approx(ev.projection_weight.min() - 0.9, abs=1e-12)
    assert ev.decision > 0
    full = potential_energy_meV(units, dots.voltages(v))
    t = site_model(full, design.dot_centres_nm, material=Material(), settings=FAST).require().t_meV
    np.testing.assert_allclose(ev.t_meV, [t[b] for b in BONDS], rtol=1e-10)
    np.testing.assert_allclose(ev.t_meV, ev.t_meV[0], rtol=1e-6)  # C4
    assert ev.U_meV.shape == ev.e_meV.shape == ev.projection_weight.shape == (4,)
    # No SVM: a point without a four-site model is refused by the model, with its reason.
    bad = objective(np.array([1.2] * 4 + [0.75] * 4), 105.0)
    assert not bad.accepted and bad.invalid and bad.projection_weight.size == 4
    assert bad.decision == pytest.approx(bad.projection_weight.min() - 0.9, abs=1e-12)
    assert bad.decision < 0
    gone = objective(np.array([-2.0] * 4 + [0.6] * 4), 105.0)  # no wells: no weights
    assert not gone.accepted and gone.decision == -1.0 and "no local minimum" in gone.invalid_reason
    with pytest.raises(ValueError, match="outside the box"):
        objective(np.array([1.2] * 4 + [2.5] * 4), 105.0)
    with pytest.raises(ValueError, match="join two different dots"):
        LatticeObjective(dots=dots, bonds=((0, 0),))


@pytest.fixture(scope="module")
def plaquette_inputs(plaquette_units, paper_layers):
    design, units = plaquette_units
    base = {g: 1.2 if r == "plunger" else -2.0 for g, r in
            zip(design.names, design.roles, strict=True)}
    table = lattice_vs_barrier(units, base, INNER, [0.4, 0.5, 0.6, 0.75], shape=(2, 2),
                               centres_nm=design.dot_centres_nm, material=Material(),
                               settings=FAST, equalise_tol_meV=1e-3)
    stack = Heterostructure(paper_layers(60.0), "gates", 70.0)
    ds = design_dataset(design, stack, stack.grid(5.0),
                        resolve_record({"kind": "array", "shape": [2, 2]}, design))
    return LatticeInputs(unit=units, design=ds, table=table)


def test_the_warm_start_takes_the_table_rows_closest_to_the_target(plaquette_inputs):
    table = plaquette_inputs.table
    t = table["abs_t"].values[:, 0]
    assert table["valid"].values.tolist() == [True, True, True, False]
    target = 0.9 * t[1]  # closest to the 0.5 V row, then 0.4 V or 0.6 V by |ln t|
    points = lattice_warm_start(table, tuned_gates((2, 2)), n=5, t_target_meV=target)
    second = 0 if abs(np.log(t[0] / target)) < abs(np.log(t[2] / target)) else 2
    assert [p["BH0_1"] for p in points] == [0.5, [0.4, 0.5, 0.6][second],
                                            [0.4, 0.5, 0.6][2 - second]]
    assert all(set(p) == set(tuned_gates((2, 2))) for p in points)  # invalid 0.75 V left out
    assert points[0]["P0_0"] == float(table["plunger_V"].values[1, 0])
    assert len(lattice_warm_start(table, tuned_gates((2, 2)), n=1, t_target_meV=target)) == 1
    # Within Newton's basin (a factor 2) only the 0.5 V row; none within 1.01: the closest.
    for within in (2.0, 1.01):
        points = lattice_warm_start(table, tuned_gates((2, 2)), n=5, t_target_meV=target,
                                    within=within)
        assert [p["BH0_1"] for p in points] == [0.5]


def test_a_plaquette_study_meets_every_target_on_all_four_bonds(plaquette_inputs, tmp_path):
    table = plaquette_inputs.table
    # Off the table, but within Newton's basin (a factor 2) of its 0.5 V row.
    t_target = 1.5 * float(table["abs_t"].values[1, 0])
    U_target = float(table["U"].values[1].mean())
    study = {"t_target_meV": t_target, "tolerance": 0.05, "U_target_meV": U_target,
             "U_tolerance": 0.05, "detuning_tolerance_meV": 0.1 * t_target, "sampler": "gp",
             "n_trials": 30}
    bo = validate({})["bo"] | {"studies": {}}
    kwargs = dict(spec=StudySpec.from_config("plaq", {"design": "plaquette", **study}),
                  bo=BOSettings.from_config(bo), mode="constraint", seed=3,
                  context=StudyContext(bounds_V=(-2.0, 2.0), hubbard=FAST, material=Material(),
                                       storage=tmp_path / "plaq.db"))
    result, ds, summary = tune_lattice(plaquette_inputs, **kwargs)
    card = summary["card"]
    assert summary["trials_to_target"] is not None and card["meets_targets"]
    assert ds.sizes["bond"] == 4 and ds.sizes["dot"] == 4 and ds.attrs["loss"] == "lattice"
    assert card["bonds"] == [list(b) for b in BONDS] and len(card["t_diagonal_meV"]) == 2
    # Check the card's claim independently: the four-site model at its voltages.
    V = potential_energy_meV(plaquette_inputs.unit, card["voltages_V"])
    model = hubbard_parameters(V, centres_nm=plaquette_inputs.design["dot_centre_nm"].values,
                               material=Material(), settings=FAST)
    t = np.abs([model.t_meV[b] for b in BONDS])
    assert np.all(np.abs(t / t_target - 1) <= 0.05), t
    assert np.ptp(model.e_meV) <= 0.1 * t_target
    assert np.all(np.abs(model.U_meV / U_target - 1) <= 0.05)
    assert card["virtual_gates"]["parameters"] == [
        "e0", "e1", "e2", "e3", "t01", "t23", "t02", "t13", "U0", "U1", "U2", "U3"]
    matrix = np.array(card["virtual_gates"]["matrix_meV_per_V"])
    assert matrix.shape == (12, 8)
    # Each bond's own barrier moves its |t| (d|t|/dV = sign(t) dt/dV) most among the barriers.
    gates = card["virtual_gates"]["gates"]
    for k, barrier in enumerate(INNER):
        row = np.sign(card["t_meV"][k]) * matrix[4 + k, 4:]
        assert np.argmax(row) == gates.index(barrier) - 4 and row.max() > 0
    # The same call resumes the stored study: no trial more.
    n = len(result.trials)
    again, _, _ = tune_lattice(plaquette_inputs, **kwargs)
    assert len(again.trials) == n


def test_a_paper_loss_is_refused_for_a_lattice_study(plaquette_inputs):
    bo = validate({"bo": {"loss": "paper"}})["bo"]
    with pytest.raises(ValueError, match="scores every bond"):
        tune_lattice(plaquette_inputs, spec=StudySpec("p", "plaquette", 0.1),
                     bo=BOSettings.from_config(bo), mode="penalty", seed=0,
                     context=StudyContext(bounds_V=(-2, 2), hubbard=FAST, material=Material(),
                                          storage=None))
