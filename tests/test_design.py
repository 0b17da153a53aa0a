"""The design record (window, fixed voltages, nominal pitch) and the names of derived designs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qdlib import io
from qdlib.config import PROJECT_ROOT, load
from qdlib.layouts.design import (
    all_designs,
    build_design,
    design_dataset,
    design_record,
    from_dataset,
    resolve_record,
    validation_designs,
)
from qdlib.layouts.gates import subgrid_stride
from qdlib.layouts.heterostructure import Heterostructure

GRID = {"spacing_nm": 10.0, "size_nm": [400.0, 300.0]}
MODEL = {
    "kind": "model",
    "n_dots": 2,
    "pitch_nm": 105.0,
    "plunger_diameter_nm": 70.0,
    "barrier_width_nm": 15.0,
    "barrier_length_nm": 120.0,
}


def _stored(spec: dict, tmp_path) -> tuple:
    config = load(PROJECT_ROOT / "config" / "test.yaml")
    design = build_design(spec, GRID)
    stack = Heterostructure.from_config(config["heterostructure"])
    record = resolve_record(spec, design)
    ds = design_dataset(design, stack, stack.grid(5.0), record)
    io.save(ds, tmp_path / "design.nc")
    return record, design_record(io.load(tmp_path / "design.nc"))


def test_model_record_round_trips_through_design_nc(tmp_path):
    spec = {**MODEL, "n_dots": 3, "window_gates": ["B1", "P1", "B2", "P2", "B3"],
            "fixed_voltages_V": {"B0": -1.5}}
    made, read = _stored(spec, tmp_path)
    assert read.gates == ("B0", "P0", "B1", "P1", "B2", "P2", "B3")
    assert read.window_gates == ("B1", "P1", "B2", "P2", "B3")
    # Gates outside the window and not configured are held at 0 V.
    assert read.fixed_voltages_V == {"B0": -1.5, "P0": 0.0}
    assert read.nominal_pitch_nm == 105.0
    assert made.fixed_voltages_V == read.fixed_voltages_V
    assert read.voltages({"P1": 1.0}) == {"B0": -1.5, "P0": 0.0, "P1": 1.0}


def test_shapes_record_pitch_is_the_first_dot_distance(tmp_path):
    gates = [
        {"name": "B0", "role": "barrier", "shape": "rectangle", "x_nm": [-110, -95],
         "y_nm": [-60, 60]},
        {"name": "P0", "role": "plunger", "shape": "disc", "centre_nm": [-60, 0],
         "diameter_nm": 60},
        {"name": "B1", "role": "barrier", "shape": "rectangle", "x_nm": [-7.5, 7.5],
         "y_nm": [-60, 0]},
        {"name": "P1", "role": "plunger", "shape": "disc", "centre_nm": [60, 40],
         "diameter_nm": 60},
        {"name": "B2", "role": "barrier", "shape": "rectangle", "x_nm": [95, 110],
         "y_nm": [-60, 60]},
    ]
    _, read = _stored({"kind": "shapes", "gates": gates}, tmp_path)
    assert read.window_gates == ("B0", "P0", "B1", "P1", "B2")
    assert read.fixed_voltages_V == {}
    assert math.isclose(read.nominal_pitch_nm, math.hypot(120.0, 40.0), rel_tol=1e-12)


def test_record_refuses_an_unknown_window_gate():
    design = build_design(MODEL, GRID)
    with pytest.raises(KeyError, match="X9"):
        resolve_record({**MODEL, "window_gates": ["B0", "P0", "X9", "P1", "B2"]}, design)


def test_derived_design_names_are_made_in_one_place():
    spec = {**MODEL, "tables": {"variants": [{"plunger_diameter_nm": 60.0}],
                                "validation_pitches_nm": [95, 105, 120]}}
    assert validation_designs("m", spec) == {95.0: "m-a0", 105.0: "m", 120.0: "m-a2"}
    config = {"designs": {"m": spec},
              "chains": {"c3": {"svm_design": "m", "n_dots": 3},
                         "c4": {"svm_design": "m", "n_dots": 4, "pitch_nm": 95.0}}}
    designs = all_designs(config)
    assert sorted(designs) == ["c3", "c4", "m", "m-a0", "m-a2", "m-v1"]
    assert designs["c3"]["pitch_nm"] == MODEL["pitch_nm"] and designs["c4"]["pitch_nm"] == 95.0
    # The chain's own pitch is its gates re-placed: the same design as the model's at it.
    c4 = build_design(designs["c4"], GRID)
    np.testing.assert_array_equal(
        c4.coverage, build_design({**MODEL, "n_dots": 4, "pitch_nm": 95.0}, GRID).coverage)
    np.testing.assert_allclose(np.diff(c4.dot_centres_nm[:, 0]), 95.0)
    assert designs["m-v1"]["plunger_diameter_nm"] == 60.0
    assert designs["m-a2"]["pitch_nm"] == 120.0 and "tables" not in designs["m-a2"]
    assert designs["c3"]["n_dots"] == 3 and "tables" not in designs["c3"]
    with pytest.raises(ValueError, match=r"chains\.c3\.svm_design"):
        all_designs({"designs": {"m": spec},
                     "chains": {"c3": {"svm_design": "nope", "n_dots": 3}}})


def test_record_of_a_one_dot_design_has_no_pitch():
    design = build_design({**MODEL, "n_dots": 3}, GRID)
    one_dot = type(design)(
        names=design.names, roles=design.roles, coverage=design.coverage,
        dot_centres_nm=design.dot_centres_nm[:1], grid=design.grid,
    )
    record = resolve_record({"kind": "shapes"}, one_dot)
    assert np.isnan(record.nominal_pitch_nm)


def test_poisson_grid_coverage_round_trips_through_design_nc(tmp_path):
    """With ``lateral_refine`` the design stores its coverage on both grids: each reads back
    on its own nodes, the coarse nodes are a subset of the fine ones, and the gates' areas
    (coverage is area) are right on both, better on the finer."""
    config = load(PROJECT_ROOT / "config" / "test.yaml")
    design = build_design(MODEL, GRID)
    fine = build_design(MODEL, GRID, refine=2)
    assert fine.grid.spacing_nm == 5.0 and subgrid_stride(fine.grid, design.grid) == 2
    stack = Heterostructure.from_config(config["heterostructure"])
    ds = design_dataset(design, stack, stack.grid(5.0), resolve_record(MODEL, design), fine)
    io.save(ds, tmp_path / "design.nc")
    back = io.load(tmp_path / "design.nc")
    coarse_back, _ = from_dataset(back)
    fine_back, _ = from_dataset(back, poisson=True)
    np.testing.assert_array_equal(coarse_back.coverage, design.coverage)
    np.testing.assert_array_equal(fine_back.coverage, fine.coverage)
    np.testing.assert_array_equal(fine_back.grid.x_nm, fine.grid.x_nm)
    area = [d.coverage.sum(axis=(1, 2)) * d.grid.spacing_nm**2 for d in (design, fine)]
    exact = np.array([1800.0, math.pi * 35.0**2] * 2 + [1800.0])  # 15 x 120 bars, 70 nm discs
    np.testing.assert_allclose(area[0], exact, rtol=5e-3)  # discs: 0.37 % at 10 nm
    np.testing.assert_allclose(area[1], exact, rtol=1e-3)  # 0.04 % at 5 nm
    # Without a Poisson grid, poisson=True is the design grid.
    plain = design_dataset(design, stack, stack.grid(5.0), resolve_record(MODEL, design))
    assert from_dataset(plain, poisson=True)[0].grid.spacing_nm == 10.0
    with pytest.raises(ValueError, match="does not hold every node"):
        subgrid_stride(build_design(MODEL, {**GRID, "spacing_nm": 4.0}).grid,
                       design.grid)
    with pytest.raises(ValueError, match="refine must be an integer"):
        build_design(MODEL, GRID, refine=0)


def test_a_designs_tables_are_not_its_geometry():
    from qdlib.layouts.design import geometry_spec

    designs = load(PROJECT_ROOT / "config" / "config.yaml")["designs"]
    spec = designs["plaquette"]
    geometry = geometry_spec(spec)
    assert {"lattice_table", "hubbard"} <= set(spec) and not {"lattice_table", "hubbard"} & set(
        geometry)
    assert geometry["shape"] == [2, 2] and geometry["grid"] == spec["grid"]
    model = designs["model"]
    assert "tables" not in geometry_spec(model) and geometry_spec(model)["window_gates"]
