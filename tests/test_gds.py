"""GDSII designs (``kind: gds``): the shipped layout of the model design against the
parametric model (coverage, unit potentials), the three ways a legend names gates, units and
origin, and each bad layout or legend giving its error, through the API and the config."""

from __future__ import annotations

import copy
import importlib.util
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gdstk
import numpy as np
import pytest
import yaml
from test_config_checks import TEST, run_snakemake

from qdlib import io
from qdlib.config import PROJECT_ROOT, ConfigError, validate
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.layouts.design import build_design
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.gds import LayoutError, gds_design, read_layout
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.layouts.shapes import model_design

GDS = PROJECT_ROOT / "config" / "designs" / "model.gds"
LEGEND_PATH = PROJECT_ROOT / "config" / "designs" / "model_gds.yaml"
LEGEND = io.read_yaml(LEGEND_PATH)
SMALL = LateralGrid.from_size(10.0, (400.0, 300.0))  # config/test.yaml's grid
RTOL = 1e-8  # the Poisson solver's tolerance (config default poisson.rtol)


def _tool() -> Any:
    path = PROJECT_ROOT / "tools" / "make_gds.py"
    spec = importlib.util.spec_from_file_location("make_gds", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MAKE_GDS = _tool()


def _design(grid: LateralGrid = SMALL, legend: dict | None = None, path: Path = GDS):
    return gds_design(grid, read_layout(path), LEGEND if legend is None else legend)


def _write(tmp: Path, lib: gdstk.Library, name: str = "layout.gds") -> Path:
    path = tmp / name
    lib.write_gds(path, max_points=8190)
    return path


def _model_library() -> gdstk.Library:
    return MAKE_GDS.library()[0]


def _um(*xy: float) -> tuple[float, ...]:
    """nm of the simulation frame -> um of the model layout (its origin at (-300, -200) nm)."""
    return tuple((v + c) * 1e-3 for v, c in zip(xy, MAKE_GDS.DEVICE_CENTRE_NM, strict=True))


# ---------------------------------------------------------------- the shipped model layout


def test_the_tool_writes_the_shipped_files(tmp_path, monkeypatch):
    monkeypatch.setattr(MAKE_GDS, "OUT", tmp_path)
    MAKE_GDS.main()
    assert (tmp_path / "model.gds").read_bytes() == GDS.read_bytes()
    assert (tmp_path / "model_gds.yaml").read_text() == LEGEND_PATH.read_text()


@pytest.mark.parametrize(
    ("spacing", "size"),
    [(10.0, (400.0, 300.0)), (5.0, (600.0, 400.0)), (7.0, (420.0, 280.0)), (2.5, (300.0, 200.0))],
    ids=["test grid", "default grid", "7 nm", "2.5 nm"],
)
def test_layout_has_the_coverage_of_the_model_design(spacing, size):
    grid = LateralGrid.from_size(spacing, size)
    layout, model = _design(grid), model_design(grid)
    assert layout.names == model.names and layout.roles == model.roles
    np.testing.assert_allclose(layout.dot_centres_nm, model.dot_centres_nm, atol=1e-12)
    # Discs are 720-gons here: the same coverage within 1e-3 at every node.
    assert np.abs(layout.coverage - model.coverage).max() <= 1e-3


def test_cells_and_labels_select_what_layers_select():
    by_layer = _design().coverage
    for key in ("cell", "label"):
        legend = copy.deepcopy(LEGEND)
        for name, spec in legend["gates"].items():
            spec.pop("layer")
            spec[key] = name
        assert np.array_equal(_design(legend=legend).coverage, by_layer), key


def test_a_cell_is_found_through_nested_rotated_and_repeated_references(tmp_path):
    lib = gdstk.Library(unit=1e-9, precision=1e-12)
    gate = lib.new_cell("G")
    gate.add(gdstk.rectangle((0.0, 0.0), (10.0, 20.0), layer=7))
    gate.add(gdstk.ellipse((5.0, 40.0), 8.0, tolerance=1e-3, layer=7))
    sub = lib.new_cell("SUB")
    sub.add(gdstk.Reference(gate, (30.0, 0.0), magnification=1.5))
    top = lib.new_cell("TOP")
    top.add(gdstk.Reference(sub, (-20.0, 10.0), rotation=np.pi / 2, x_reflection=True,
                            columns=2, rows=1, spacing=(-90.0, 0.0)))
    path = _write(tmp_path, lib)
    by = {}
    for key, value in (("cell", "G"), ("layer", 7)):
        legend = {"gates": {"X": {"role": "plunger", key: value}}}
        by[key] = gds_design(LateralGrid.from_size(5.0, (300.0, 200.0)), read_layout(path),
                             legend).coverage
    assert by["cell"].max() > 0.99 and np.array_equal(by["cell"], by["layer"])


@pytest.fixture(scope="module")
def small_stack(paper_layers):
    return Heterostructure(paper_layers(60.0), "gates", 70.0).grid(5.0)


def test_layout_has_the_unit_potentials_of_the_model_design(small_stack):
    start = time.perf_counter()
    layout, model = (
        unit_potentials(PoissonProblem(d, small_stack), rtol=RTOL)["phi"].values
        for d in (_design(), model_design(SMALL))
    )
    seconds = time.perf_counter() - start
    diff = np.abs(layout - model).max() / np.abs(model).max()
    assert diff <= 10 * RTOL, (diff, seconds)


# ---------------------------------------------------------------- units, origin, merging


def test_the_file_unit_is_converted_and_the_origin_placed(tmp_path):
    # The same device in a file of unit 1 nm, its centre at the layout's origin.
    lib = gdstk.Library(unit=1e-9, precision=1e-12)
    top = lib.new_cell("NM")
    polygons = _model_library()["MODEL"].get_polygons()  # um
    for polygon in polygons:
        points = polygon.points * 1e3 - np.asarray(MAKE_GDS.DEVICE_CENTRE_NM)
        top.add(gdstk.Polygon(points, layer=polygon.layer))
    assert len(polygons) == 5
    legend = {**LEGEND, "top_cell": "NM", "origin_nm": [0.0, 0.0]}
    nm_file = _design(legend=legend, path=_write(tmp_path, lib))
    assert np.abs(nm_file.coverage - _design().coverage).max() <= 1e-12
    # Moving the origin by one node moves the gates by one node.
    moved = _design(legend={**LEGEND, "origin_nm": [-290.0, -200.0]})
    assert np.abs(moved.coverage[:, :, 1:] - _design().coverage[:, :, :-1]).max() <= 1e-12


def test_overlapping_polygons_of_one_gate_are_one_conductor(tmp_path):
    # A lead on P0's layer overlapping its disc, as a plunger is drawn in a real layout.
    grid = LateralGrid.from_size(5.0, (600.0, 400.0))
    lib = _model_library()
    lead = gdstk.rectangle((-0.005, 0.0), (0.005, 0.15), layer=2)  # in P0's cell: about its centre
    disc = lib["P0"].polygons[0]
    lib["P0"].add(lead)
    design = _design(grid, path=_write(tmp_path, lib))
    p0 = design.coverage[design.index("P0")]
    assert p0.max() <= 1 + 1e-12
    # Its area is the union's, not the sum of the parts' (1e6: um^2 -> nm^2).
    union = sum(p.area() for p in gdstk.boolean(disc, lead, "or")) * 1e6
    parts = (disc.area() + lead.area()) * 1e6
    area = np.sum(p0) * grid.spacing_nm**2  # every node of P0 is an interior one
    assert abs(area - union) < 0.002 * union and parts - union > 0.05 * union


def test_crop_to_grid_cuts_the_layout_at_the_box(tmp_path):
    lib = _model_library()
    lib["B1"].add(gdstk.rectangle((-0.0075, 0.0), (0.0075, 0.5), layer=3))  # a lead out to y=500
    path = _write(tmp_path, lib)
    with pytest.raises(LayoutError, match=r"gate 'B1' reaches beyond the grid.*crop_to_grid"):
        _design(path=path)
    cropped = _design(legend={**LEGEND, "crop_to_grid": True}, path=path)
    b1 = cropped.coverage[cropped.index("B1")]
    assert np.all(b1[SMALL.y_nm > 60, SMALL.x_nm.size // 2] == 1.0)  # the lead, to the edge


# ---------------------------------------------------------------- bad layouts and legends


def _gate(name: str, **spec: Any) -> Callable[[dict], None]:
    def edit(legend: dict) -> None:
        legend["gates"][name] = {"role": legend["gates"][name]["role"], **spec}

    return edit


def _add(cell: str, polygon: Callable[[], gdstk.Polygon]) -> Callable[[gdstk.Library], None]:
    def edit(lib: gdstk.Library) -> None:
        lib[cell].add(polygon())

    return edit


# (case, layout edit, legend edit, config key, words of the message)
BAD = [
    ("missing layer", None, _gate("P1", layer=9), "legend",
     r"legend gate 'P1': layer 9 has no polygons in layout\.gds.*pairs are 1/0, 2/0"),
    ("missing datatype", None, _gate("P1", layer=4, datatype=3), "legend",
     r"layer 4 / datatype 3 has no polygons"),
    ("unknown cell", None, _gate("P1", cell="PLUNGER"), "legend",
     r"no cell named 'PLUNGER'; its cells are \['B0', 'B1', 'B2', 'MODEL', 'P0', 'P1'\]"),
    ("unknown top cell", None, lambda leg: leg.update(top_cell="CHIP"), "legend",
     r"no cell named 'CHIP' \(top_cell\)"),
    ("cell not placed", lambda lib: lib.new_cell("SPARE"), _gate("P1", cell="SPARE"), "legend",
     r"cell 'SPARE' is not placed in layout\.gds, cell 'MODEL'"),
    ("unknown label", None, _gate("P1", label="plunger 1"), "legend",
     r"no label 'plunger 1'.*labels are \['B0', 'B1', 'B2', 'P0', 'P1'\]"),
    ("label off the metal", _add("MODEL", lambda: gdstk.Label("X", _um(0.0, 100.0), layer=3)),
     _gate("B1", label="X"), "gds", r"label 'X' at \(300, 300\) nm .* on no polygon of layer 3"),
    ("overlapping gates",
     _add("MODEL", lambda: gdstk.rectangle(_um(-20.0, -10.0), _um(5.0, 10.0), layer=3)), None,
     "gds", r"gates 'P0' \(layer 2\) and 'B1' \(layer 3\) overlap or touch"),
    ("touching gates",
     _add("MODEL", lambda: gdstk.rectangle(_um(7.5, 50.0), _um(20.0, 70.0), layer=4)),
     None, "gds", r"gates 'B1' \(layer 3\) and 'P1' \(layer 4\) overlap or touch"),
    ("a polygon claimed twice", None, _gate("B2", layer=3), "gds",
     r"gates 'B1' \(layer 3\) and 'B2' \(layer 3\) overlap"),
    ("layout outside the grid", None, lambda leg: leg.update(origin_nm=[1000.0, 0.0]),
     "legend", r"span x in \[1187\.5, 1412\.5\].*file unit 1e-06 m.*outside the grid"),
    ("gate beyond the grid edge", None, lambda leg: leg.update(origin_nm=[-200.0, -200.0]),
     "legend", r"gate 'B2' reaches beyond the grid"),
    ("more dot centres than plungers", None,
     lambda leg: leg.update(dot_centres_nm=[[0, 0], [1, 0], [2, 0]]), "legend",
     r"3 dot centres"),
]


def _bad_files(tmp: Path, layout_edit, legend_edit) -> tuple[Path, dict]:
    lib = _model_library()
    if layout_edit is not None:
        layout_edit(lib)
    legend = copy.deepcopy(LEGEND)
    if legend_edit is not None:
        legend_edit(legend)
    return _write(tmp, lib), legend


@pytest.mark.parametrize(("layout_edit", "legend_edit", "key", "words"),
                         [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_layouts_give_clear_errors(tmp_path, layout_edit, legend_edit, key, words):
    path, legend = _bad_files(tmp_path, layout_edit, legend_edit)
    with pytest.raises(LayoutError, match=words) as info:
        _design(legend=legend, path=path)
    assert info.value.key == key and info.value.fix and "; fix: " in str(info.value)


def test_unreadable_and_missing_files(tmp_path):
    (tmp_path / "bad.gds").write_text("not a layout")
    with pytest.raises(LayoutError, match=r"bad\.gds is not a readable GDSII file"):
        read_layout(tmp_path / "bad.gds")
    with pytest.raises(LayoutError, match=r"not found"):
        read_layout(tmp_path / "none.gds")
    two_tops = _model_library()
    two_tops.new_cell("OTHER")
    with pytest.raises(LayoutError, match=r"2 top-level cells \['MODEL', 'OTHER'\].*top_cell"):
        _design(legend={k: v for k, v in LEGEND.items() if k != "top_cell"},
                path=_write(tmp_path, two_tops))


# ---------------------------------------------------------------- through the config


def _config(tmp: Path, layout_edit=None, legend_edit=None) -> dict:
    """test.yaml with the gds design ``g`` (files in ``tmp`` when edited)."""
    config = copy.deepcopy(TEST)
    spec = {"kind": "gds", "gds": "config/designs/model.gds",
            "legend": "config/designs/model_gds.yaml"}
    if layout_edit is not None or legend_edit is not None:
        path, legend = _bad_files(tmp, layout_edit, legend_edit)
        (tmp / "legend.yaml").write_text(yaml.safe_dump(legend, sort_keys=False))
        spec |= {"gds": str(path), "legend": str(tmp / "legend.yaml")}
    config["designs"]["g"] = spec
    return config


def test_the_shipped_layout_is_a_valid_design():
    config = validate(_config(Path()))
    design = build_design(config["designs"]["g"], config["grid"], layout=read_layout(GDS),
                          legend=LEGEND)
    assert np.abs(design.coverage - model_design(SMALL).coverage).max() <= 1e-3


@pytest.mark.parametrize(("layout_edit", "legend_edit", "key", "words"),
                         [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_config_checks_refuse_bad_layouts_at_their_key(tmp_path, layout_edit, legend_edit, key,
                                                      words):
    with pytest.raises(ConfigError) as info:
        validate(_config(tmp_path, layout_edit, legend_edit))
    line = next(m for m in str(info.value).splitlines() if "designs.g" in m)
    assert line.startswith(f"config error at 'designs.g.{key}': "), line
    assert re.search(words, line) and "; fix: " in line, line


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (_gate("P0"), "a gate needs a layer, a cell or a label"),
        (_gate("P0", cell="P0", label="P0"), "by a cell or by a label, not both"),
        (_gate("P0", datatype=0), "'layer' is a dependency of 'datatype'"),
        (_gate("P0", layer=-1), "gates.P0.layer"),
        (lambda leg: leg.update(origin="centre"), "origin"),
    ],
    ids=["no selector", "cell and label", "datatype without layer", "negative layer", "typo"],
)
def test_bad_legend_names_the_legend_and_its_key(tmp_path, edit, words):
    with pytest.raises(ConfigError) as info:
        validate(_config(tmp_path, None, edit))
    message = str(info.value)
    assert "config error at 'designs.g.legend': legend " in message and "legend.yaml" in message
    assert words in message, message


def test_missing_files_name_their_key():
    for key in ("gds", "legend"):
        config = _config(Path())
        config["designs"]["g"][key] = "nope"
        with pytest.raises(ConfigError, match=rf"config error at 'designs\.g\.{key}': file 'nope'"):
            validate(config)


@pytest.mark.workflow
def test_snakemake_plans_a_gds_design_with_its_files(tmp_path):
    run = run_snakemake(_config(tmp_path), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    block = run.stdout[run.stdout.index("output: results/test/g/design.nc") - 400 :]
    assert "config/designs/model.gds" in block and "config/designs/model_gds.yaml" in block


@pytest.mark.workflow
def test_the_workflow_solves_the_gds_design_as_the_model(tmp_path):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(_config(tmp_path)))
    targets = [f"results/test/{d}/unit_potentials.nc" for d in ("g", "model")]
    run = subprocess.run(
        [sys.executable, "-m", "snakemake", *targets, "--cores", "1", "--snakefile",
         str(PROJECT_ROOT / "Snakefile"), "--directory", str(tmp_path), "--configfile",
         str(tmp_path / "config.yaml")],
        capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)},
        timeout=600, check=False,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    layout, model = (io.load(tmp_path / t) for t in targets)
    rtol = TEST.get("poisson", {}).get("rtol", RTOL)
    diff = np.abs(layout["phi"].values - model["phi"].values).max()
    assert diff <= 10 * rtol * np.abs(model["phi"].values).max()
    designs = [io.load(tmp_path / f"results/test/{d}/design.nc") for d in ("g", "model")]
    assert float(designs[0]["nominal_pitch"]) == pytest.approx(105.0)
    assert np.abs(designs[0]["coverage"].values - designs[1]["coverage"].values).max() <= 1e-3


@pytest.mark.workflow
def test_snakemake_refuses_a_bad_layout_before_any_job(tmp_path):
    case = next(c for c in BAD if c[0] == "overlapping gates")
    config = _config(tmp_path, case[1], None)
    run = run_snakemake(config, tmp_path)
    assert run.returncode != 0
    assert "config error at 'designs.g.gds'" in run.stdout + run.stderr
    assert not (tmp_path / "results").exists()
