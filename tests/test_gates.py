"""Gate designs: exact coverage, the three design kinds and their bad-input errors."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from qdlib import io
from qdlib.config import PROJECT_ROOT
from qdlib.layouts.gates import (
    Footprint,
    LateralGrid,
    check_inside,
    check_separate,
    coverage_disc,
    coverage_outline,
    coverage_polygon,
    coverage_rectangle,
    coverage_region,
)
from qdlib.layouts.image import image_design
from qdlib.layouts.shapes import model_design, model_gate_names, shapes_design

GRID = LateralGrid.from_size(5.0, (300.0, 200.0))


def cell_areas(grid: LateralGrid) -> np.ndarray:
    wx = np.full(grid.x_nm.size, grid.spacing_nm)
    wx[[0, -1]] /= 2
    wy = np.full(grid.y_nm.size, grid.spacing_nm)
    wy[[0, -1]] /= 2
    return wy[:, None] * wx[None, :]


def test_rectangle_coverage_is_exact_for_any_edge_position():
    x, y = (-41.3, 17.9), (-12.2, 33.3)
    cov = coverage_rectangle(GRID, x, y)
    assert_allclose(np.sum(cov * cell_areas(GRID)), (x[1] - x[0]) * (y[1] - y[0]), rtol=1e-12)
    assert cov.min() >= 0 and cov.max() <= 1
    # A rectangle past the box edge keeps only its part inside the box.
    cov = coverage_rectangle(GRID, (100.0, 400.0), (-10.0, 10.0))
    assert_allclose(np.sum(cov * cell_areas(GRID)), 50.0 * 20.0, rtol=1e-12)


def test_disc_and_polygon_areas_match_geometry():
    cov = coverage_disc(GRID, (12.0, -7.0), 70.0, n_sub=16)
    assert_allclose(np.sum(cov * cell_areas(GRID)), np.pi * 35.0**2, rtol=2e-3)
    tri = [(-50.0, -40.0), (60.0, -40.0), (0.0, 55.0)]
    cov = coverage_polygon(GRID, tri, n_sub=16)
    assert_allclose(np.sum(cov * cell_areas(GRID)), 0.5 * 110.0 * 95.0, rtol=2e-3)


def test_model_design_layout():
    wide = LateralGrid.from_size(5.0, (400.0, 200.0))
    design = model_design(wide, n_dots=3, pitch_nm=100.0)
    assert design.names == model_gate_names(3) == ("B0", "P0", "B1", "P1", "B2", "P2", "B3")
    assert design.roles == ("barrier", "plunger") * 3 + ("barrier",)
    assert_allclose(design.dot_centres_nm, [[-100.0, 0.0], [0.0, 0.0], [100.0, 0.0]])
    # Barrier B1 sits midway between P0 and P1 (x = -50) with the configured width.
    b1 = design.coverage[design.index("B1")]
    cols = np.flatnonzero(b1.max(axis=0) > 0)
    assert_allclose(wide.x_nm[cols].mean(), -50.0)
    # On the narrower grid the outer barriers (x = +-150 +- 7.5 nm) would be cut off.
    with pytest.raises(ValueError, match="gate 'B0' reaches beyond the grid"):
        model_design(GRID, n_dots=3, pitch_nm=100.0)


def test_model_design_rejects_gates_that_would_touch():
    with pytest.raises(ValueError, match="leaves no gap"):
        model_design(GRID, pitch_nm=80.0, plunger_diameter_nm=70.0, barrier_width_nm=15.0)


def test_unknown_gate_name_is_a_clear_error():
    with pytest.raises(KeyError, match="no gate named 'P7'"):
        model_design(GRID).index("P7")


def test_shapes_design_and_its_errors():
    gates = [
        dict(name="P0", role="plunger", shape="disc", centre_nm=[-40.0, 0.0], diameter_nm=50.0),
        dict(name="B0", role="barrier", shape="rectangle", x_nm=[-5.0, 5.0], y_nm=[-60, 60]),
        dict(
            name="S",
            role="screening",
            shape="polygon",
            vertices_nm=[[40, -20], [90, -20], [90, 20], [40, 20]],
        ),
    ]
    design = shapes_design(GRID, gates)
    assert design.names == ("P0", "B0", "S")
    assert_allclose(design.dot_centres_nm, [[-40.0, 0.0]], atol=0.5)
    with pytest.raises(ValueError, match="shape 'star'"):
        shapes_design(GRID, [dict(name="X", role="plunger", shape="star")])
    with pytest.raises(ValueError, match="overlap"):
        shapes_design(GRID, [gates[0], dict(gates[1], x_nm=[-50.0, -30.0])])
    with pytest.raises(ValueError, match="covers no grid node"):
        shapes_design(GRID, [dict(gates[1], x_nm=[0.1, 2.0])])  # narrower than h / 2
    with pytest.raises(ValueError, match="role 'drain'"):
        shapes_design(GRID, [dict(gates[0], role="drain")])


RECT = dict(name="B0", role="barrier", shape="rectangle", x_nm=[-5.0, 5.0], y_nm=[-60, 60])
DISC = dict(name="P0", role="plunger", shape="disc", centre_nm=[-40.0, 0.0], diameter_nm=50.0)


@pytest.mark.parametrize(
    ("gates", "message"),
    [
        ([dict(DISC, diameter_nm=-50.0)], "gate 'P0': disc diameter_nm = -50.0 must be > 0"),
        ([dict(DISC, diameter_nm=0.0)], "gate 'P0': disc diameter_nm = 0.0 must be > 0"),
        ([dict(RECT, x_nm=[5.0, -5.0])], r"gate 'B0': rectangle x_nm = \[5.0, -5.0\]"),
        ([dict(RECT, y_nm=[3.0, 3.0])], "gate 'B0': rectangle y_nm"),
        (
            [dict(RECT, shape="polygon", vertices_nm=[[0, 0], [40, 40], [40, 0], [0, 40]])],
            "gate 'B0': the polygon intersects itself: edges 0 and 2",
        ),
        (
            [dict(RECT, shape="polygon", vertices_nm=[[0, 0], [40, 0], [80, 0]])],
            "encloses no area",
        ),
        (
            [dict(RECT, shape="polygon", vertices_nm=[[0, 0], [40, 0], [0, 40], [0, 0]])],
            "vertex 0 repeats vertex 3",
        ),
        # Sharing the edge x = -5: no node is covered twice, but it is one conductor.
        ([RECT, dict(RECT, name="B1", x_nm=[-30.0, -5.0])], "gates 'B0' and 'B1' touch"),
        ([RECT, dict(DISC, centre_nm=[-30.0, 0.0])], "gates 'B0' and 'P0' touch"),
        ([DISC, dict(DISC, name="P1", centre_nm=[10.0, 0.0])], "gates 'P0' and 'P1' touch"),
    ],
)
def test_shapes_design_refuses_bad_geometry(gates, message):
    with pytest.raises(ValueError, match=message):
        shapes_design(GRID, gates)


def test_check_inside_names_the_gate_beyond_the_grid():
    # shapes_design allows it (a box edge may be a mirror plane); configs call check_inside.
    for gate in (dict(RECT, y_nm=[-60, 140]), dict(DISC, centre_nm=[-140.0, 0.0])):
        shapes_design(GRID, [gate])
        with pytest.raises(ValueError, match=f"gate '{gate['name']}' reaches beyond the grid"):
            check_inside(GRID, [Footprint.of_shape(gate)])


def test_touching_check_keeps_gates_a_hair_apart():
    apart = dict(RECT, name="B1", x_nm=[-30.0, -5.001])
    assert shapes_design(GRID, [RECT, apart]).names == ("B0", "B1")


def test_dot_centres_at_most_one_per_plunger():
    two = [[-40.0, 0.0], [40.0, 0.0]]
    with pytest.raises(ValueError, match=r"2 dot centres .* for 1 plungers"):
        shapes_design(GRID, [DISC, RECT], dot_centres_nm=two)
    with pytest.raises(ValueError, match="0 dot centres"):
        shapes_design(GRID, [DISC, RECT], dot_centres_nm=[])
    legend = {**LEGEND, "dot_centres_nm": [[0, 0], [10, 0]]}
    with pytest.raises(ValueError, match=r"2 dot centres .* for 1 plungers"):
        image_design(LateralGrid.from_size(5.0, (200.0, 150.0)), _image(), legend)


def test_coverage_functions_refuse_what_shapes_refuse():
    with pytest.raises(ValueError, match=r"diameter_nm = -70\.0 must be > 0"):
        coverage_disc(GRID, (0.0, 0.0), -70.0)
    with pytest.raises(ValueError, match="low < high"):
        coverage_rectangle(GRID, (10.0, -10.0), (0.0, 5.0))
    with pytest.raises(ValueError, match="intersects itself"):
        coverage_polygon(GRID, [(0, 0), (40, 40), (40, 0), (0, 40)])


def test_bounded_supersampling_is_the_whole_grid_sampling():
    def inside(x, y):
        return (x - 12.0) ** 2 + (y + 7.0) ** 2 < 35.0**2

    whole = coverage_region(GRID, inside)
    assert np.array_equal(coverage_region(GRID, inside, bounds=(-23.0, 47.0, -42.0, 28.0)), whole)
    assert np.array_equal(coverage_disc(GRID, (12.0, -7.0), 70.0), whole)
    # A region reaching past the box is sampled inside it only.
    edge = coverage_disc(GRID, (150.0, 0.0), 40.0)
    assert edge[:, -1].max() > 0.5 and np.all(edge[:, : GRID.x_nm.size - 6] == 0)


def test_outlines_are_exact_rectangles_or_supersampled_polygons():
    square = np.array([[-41.3, -12.2], [17.9, -12.2], [17.9, 33.3], [-41.3, 33.3]])
    assert np.array_equal(
        coverage_outline(GRID, square), coverage_rectangle(GRID, (-41.3, 17.9), (-12.2, 33.3))
    )
    tri = [(-50.0, -40.0), (60.0, -40.0), (0.0, 55.0)]
    assert np.array_equal(coverage_outline(GRID, np.array(tri)), coverage_polygon(GRID, tri))
    # A square ring drawn as one keyhole outline (a polygon with a hole, as gdstk writes it).
    ring = np.array([[-40, -40], [40, -40], [40, 40], [0, 40], [0, 20], [20, 20], [20, -20],
                     [-20, -20], [-20, 20], [0, 20], [0, 40], [-40, 40]], dtype=float)
    cov = coverage_outline(GRID, ring)
    assert_allclose(np.sum(cov * cell_areas(GRID)), 80.0**2 - 40.0**2, rtol=1e-12)
    assert cov[GRID.y_nm.size // 2, GRID.x_nm.size // 2] == 0


def test_pieces_of_one_gate_are_not_checked_against_each_other():
    pieces = [Footprint.of_shape(dict(RECT, x_nm=[x, x + 10.0])) for x in (0.0, 10.0)]
    check_separate(pieces)  # the same name: one conductor drawn in two pieces
    with pytest.raises(ValueError, match="touch or overlap"):
        check_separate([pieces[0], Footprint("other", vertices=pieces[1].vertices)])


# ---------------------------------------------------------------- image designs


def _image(rows: int = 40, cols: int = 60) -> np.ndarray:
    img = np.zeros((rows, cols, 3), dtype=np.uint8)
    img[10:30, 5:20] = (255, 0, 0)  # gate "R"
    img[10:30, 30:40] = (0, 0, 255)  # gate "B"
    return img


LEGEND = {
    "mode": "colour",
    "pixel_size_nm": 5.0,
    "background": "#000000",
    "gates": {
        "R": {"colour": "#ff0000", "role": "plunger"},
        "B": {"colour": [0, 0, 255], "role": "barrier"},
    },
}


def test_colour_image_design_places_gates_where_the_pixels_are():
    grid = LateralGrid.from_size(5.0, (300.0, 200.0))
    design = image_design(grid, _image(), LEGEND)
    assert design.names == ("R", "B")
    # Gate R: cols 5..19 -> x in [-150 + 25, -150 + 100]; rows 10..29 -> y in [-50, 50].
    cov = design.coverage[0]
    area = np.sum(cov * cell_areas(grid))
    assert_allclose(area, 15 * 20 * 25.0, rtol=1e-12)
    assert_allclose(design.dot_centres_nm, [[-87.5, 0.0]])


def _grey() -> np.ndarray:
    """The same layout as a greyscale micrograph: bright metal on a dark surface."""
    grey = np.where(_image().sum(axis=2, keepdims=True) > 0, 230, 20).astype(np.uint8)
    return np.repeat(grey, 3, axis=2)


def test_threshold_image_design_matches_colour_mode():
    grid = LateralGrid.from_size(5.0, (300.0, 200.0))
    grey = _grey()
    legend = {
        "mode": "threshold",
        "threshold": 128,
        "pixel_size_nm": 5.0,
        "gates": {
            "R": {"seed_px": [15, 10], "role": "plunger"},
            "B": {"seed_px": [15, 35], "role": "barrier"},
        },
    }
    a = image_design(grid, grey, legend).coverage
    b = image_design(grid, _image(), LEGEND).coverage
    assert_allclose(a, b, rtol=0, atol=0)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda img, leg: img.__setitem__((0, 0), (9, 9, 9)), "colours not in the legend"),
        (lambda img, leg: img.__setitem__((slice(10, 30), slice(30, 40)), 0), "has no pixels"),
        (lambda img, leg: img.__setitem__((slice(10, 30), slice(20, 30)), (255, 0, 0)), "touch"),
        (lambda img, leg: leg["gates"]["R"].__setitem__("colour", "red"), "is not '#rrggbb'"),
        (lambda img, leg: leg.__setitem__("mode", "sketch"), "mode 'sketch'"),
        (lambda img, leg: leg.__setitem__("pixel_size_nm", 2.0), "covers x in"),
        (lambda img, leg: leg["gates"]["R"].__setitem__("role", "lead"), "role 'lead'"),
    ],
)
def test_bad_colour_images_give_clear_errors(edit, message):
    import copy

    img, legend = _image(), copy.deepcopy(LEGEND)
    edit(img, legend)
    with pytest.raises(ValueError, match=message):
        image_design(LateralGrid.from_size(5.0, (300.0, 200.0)), img, legend)


def test_bad_threshold_legends_give_clear_errors():
    grid = LateralGrid.from_size(5.0, (300.0, 200.0))
    base = {"mode": "threshold", "pixel_size_nm": 5.0}
    with pytest.raises(ValueError, match="on background"):
        image_design(
            grid, _grey(), {**base, "gates": {"R": {"seed_px": [0, 0], "role": "plunger"}}}
        )
    with pytest.raises(ValueError, match="no seed"):
        image_design(
            grid, _grey(), {**base, "gates": {"R": {"seed_px": [15, 10], "role": "plunger"}}}
        )
    with pytest.raises(ValueError, match="one connected metal region"):
        image_design(
            grid,
            _grey(),
            {
                **base,
                "gates": {
                    "R": {"seed_px": [15, 10], "role": "plunger"},
                    "R2": {"seed_px": [16, 11], "role": "plunger"},
                    "B": {"seed_px": [15, 35], "role": "barrier"},
                },
            },
        )


def test_unreadable_and_missing_images(tmp_path):
    bad = tmp_path / "gates.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="not a readable image"):
        io.read_image(bad)
    with pytest.raises(FileNotFoundError, match="gate image not found"):
        io.read_image(tmp_path / "missing.png")


def test_shipped_experimental_design():
    img = io.read_image(PROJECT_ROOT / "config/designs/experimental.png")
    legend = io.read_yaml(PROJECT_ROOT / "config/designs/experimental.yaml")
    design = image_design(LateralGrid.from_size(5.0, (600.0, 400.0)), img, legend)
    roles = list(design.roles)
    assert (roles.count("plunger"), roles.count("barrier"), roles.count("accumulation")) == (
        2,
        5,
        4,
    )
    assert_allclose(design.dot_centres_nm, [[-52.0, 0.0], [52.0, 0.0]])
