"""Parametric 2D arrays of gate-defined dots (``kind: array``): a rows x columns lattice.

Dot ``(r, c)`` sits at ``x = (c - (C-1)/2) a_x``, ``y = ((R-1)/2 - r) a_y`` (row 0 on top),
under a plunger disc; dots are numbered row by row, ``j = r C + c``. Barrier bars lie midway
between neighbours and close the array beyond its outer dots, along each axis that holds more
than one dot:

- ``BH{r}_{c}`` (``c = 0 .. C``), rows of two or more dots: a bar ``barrier_width_nm`` wide
  along x and ``barrier_length_nm`` long along y at ``x = (c - C/2) a_x`` of row ``r``; for
  ``0 < c < C`` it is the barrier of the bond ``(r, c-1) - (r, c)``, ``c = 0`` and ``C`` close
  the row;
- ``BV{r}_{c}`` (``r = 0 .. R``), columns of two or more dots: the same bar turned by 90
  degrees, at ``y = (R/2 - r) a_y`` of column ``c``; for ``0 < r < R`` the barrier of the bond
  ``(r-1, c) - (r, c)``;
- ``S{r}_{c}`` (optional, ``screen_diameter_nm``): a screening disc at the centre of the
  cell of dots ``(r, c), (r, c+1), (r+1, c), (r+1, c+1)``.

Gates are ordered row by row as ``BH{r}_0 P{r}_0 BH{r}_1 ... P{r}_{C-1} BH{r}_C``, then the
``BV`` bars row by row, then the screens; a column (``C = 1``) interleaves its ``BV`` bars and
plungers the same way. The first five gates are thus a two-dot window ``B P B P B`` on the
first bond. With the model's sizes a ``[1, N]`` array is the ``model`` chain
(:func:`qdlib.layouts.shapes.model_design`) gate for gate, its gates only named differently
(``BH0_k`` for ``Bk``, ``P0_k`` for ``Pk``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qdlib.layouts.gates import Footprint, GateDesign, LateralGrid, check_inside, check_separate
from qdlib.layouts.shapes import footprint_coverage


@dataclass(frozen=True)
class ArrayBond:
    """A nearest-neighbour bond: its two dots (row-by-row indices) and its barrier gate."""

    dots: tuple[int, int]
    barrier: str


def plunger_name(row: int, col: int) -> str:
    """``P{row}_{col}``."""
    return f"P{row}_{col}"


def array_bonds(shape: Sequence[int]) -> tuple[ArrayBond, ...]:
    """Nearest-neighbour bonds of a ``(rows, cols)`` array: along the rows first (row by
    row), then along the columns."""
    rows, cols = _shape(shape)
    along_rows = [
        ArrayBond((r * cols + c - 1, r * cols + c), f"BH{r}_{c}")
        for r in range(rows) for c in range(1, cols)
    ]
    along_cols = [
        ArrayBond(((r - 1) * cols + c, r * cols + c), f"BV{r}_{c}")
        for r in range(1, rows) for c in range(cols)
    ]
    return (*along_rows, *along_cols)


def tuned_gates(shape: Sequence[int]) -> tuple[str, ...]:
    """What a study of the array tunes: every plunger (row by row), then every bond's barrier
    (:func:`array_bonds`' order); the closing bars and screens stay fixed."""
    rows, cols = _shape(shape)
    plungers = [plunger_name(r, c) for r in range(rows) for c in range(cols)]
    return (*plungers, *(bond.barrier for bond in array_bonds(shape)))


def diagonal_pairs(shape: Sequence[int]) -> tuple[tuple[int, int], ...]:
    """Next-nearest (diagonal) dot pairs of a ``(rows, cols)`` array, row by row: both
    diagonals of every cell of four dots."""
    rows, cols = _shape(shape)
    pairs = []
    for r in range(rows - 1):
        for c in range(cols - 1):
            j = r * cols + c
            pairs += [(j, j + cols + 1), (j + 1, j + cols)]
    return tuple(pairs)


def array_footprints(
    *,
    shape: Sequence[int] = (1, 2),
    pitch_nm: float = 105.0,
    pitch_y_nm: float | None = None,
    plunger_diameter_nm: float = 70.0,
    barrier_width_nm: float = 15.0,
    barrier_length_nm: float = 120.0,
    screen_diameter_nm: float | None = None,
) -> tuple[list[Footprint], tuple[str, ...], np.ndarray]:
    """Outlines and roles of the array's gates (module docstring's order) and its dot
    centres ``(R C, 2)`` (nm). ``pitch_y_nm`` defaults to ``pitch_nm`` (a square lattice).

    Raises
    ------
    ValueError
        For fewer than two dots, a size <= 0, a pitch that leaves no gap between a plunger and
        its barriers, or bars that touch (:func:`qdlib.layouts.gates.check_separate`).
    """
    rows, cols = _shape(shape)
    a_x = float(pitch_nm)
    a_y = a_x if pitch_y_nm is None else float(pitch_y_nm)
    sizes = {"pitch_nm": a_x, "pitch_y_nm": a_y, "plunger_diameter_nm": plunger_diameter_nm,
             "barrier_width_nm": barrier_width_nm, "barrier_length_nm": barrier_length_nm}
    if screen_diameter_nm is not None:
        sizes["screen_diameter_nm"] = screen_diameter_nm
    for key, value in sizes.items():
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{key} = {value} must be > 0")
    y_key = "pitch_nm" if pitch_y_nm is None else "pitch_y_nm"  # the key that set a_y
    for key, a, n in (("pitch_nm", a_x, cols), (y_key, a_y, rows)):
        if n > 1 and a / 2 - plunger_diameter_nm / 2 - barrier_width_nm / 2 <= 0:
            raise ValueError(
                f"{key} = {a} leaves no gap between a plunger of diameter "
                f"{plunger_diameter_nm} nm and a barrier of width {barrier_width_nm} nm"
            )
    xs = (np.arange(cols) - (cols - 1) / 2) * a_x
    ys = ((rows - 1) / 2 - np.arange(rows)) * a_y
    half_w, half_l = barrier_width_nm / 2, barrier_length_nm / 2
    outlines: list[Footprint] = []
    roles: list[str] = []

    def add(name: str, role: str, **shape_spec) -> None:
        outlines.append(Footprint.of_shape({"name": name, **shape_spec}))
        roles.append(role)

    def plunger(r: int, c: int) -> None:
        add(plunger_name(r, c), "plunger", shape="disc", centre_nm=(xs[c], ys[r]),
            diameter_nm=plunger_diameter_nm)

    def bar_h(r: int, c: int) -> None:  # between columns c - 1 and c, long along y
        x = (c - cols / 2) * a_x
        add(f"BH{r}_{c}", "barrier", shape="rectangle", x_nm=(x - half_w, x + half_w),
            y_nm=(ys[r] - half_l, ys[r] + half_l))

    def bar_v(r: int, c: int) -> None:  # between rows r - 1 and r, long along x
        y = (rows / 2 - r) * a_y
        add(f"BV{r}_{c}", "barrier", shape="rectangle", x_nm=(xs[c] - half_l, xs[c] + half_l),
            y_nm=(y - half_w, y + half_w))

    if cols == 1:  # a column: a chain along y, bars and plungers interleaved
        for r in range(rows):
            bar_v(r, 0)
            plunger(r, 0)
        bar_v(rows, 0)
    else:
        for r in range(rows):
            for c in range(cols):
                bar_h(r, c)
                plunger(r, c)
            bar_h(r, cols)
        if rows > 1:
            for r in range(rows + 1):
                for c in range(cols):
                    bar_v(r, c)
    if screen_diameter_nm is not None:
        for r in range(rows - 1):
            for c in range(cols - 1):
                add(f"S{r}_{c}", "screening", shape="disc",
                    centre_nm=((xs[c] + xs[c + 1]) / 2, (ys[r] + ys[r + 1]) / 2),
                    diameter_nm=screen_diameter_nm)
    check_separate(outlines)
    centres = np.array([(x, y) for y in ys for x in xs], dtype=float)
    return outlines, tuple(roles), centres


def array_design(grid: LateralGrid, *, n_sub: int = 8, **sizes) -> GateDesign:
    """The array of :func:`array_footprints` (same keywords) rasterised on ``grid``.

    Raises
    ------
    ValueError
        As :func:`array_footprints`, and for a gate beyond the grid
        (:func:`qdlib.layouts.gates.check_inside`).
    """
    outlines, roles, centres = array_footprints(**sizes)
    check_inside(grid, outlines)
    return GateDesign(
        names=tuple(fp.name for fp in outlines),
        roles=roles,
        coverage=footprint_coverage(grid, outlines, n_sub=n_sub),
        dot_centres_nm=centres,
        grid=grid,
    )


def _shape(shape: Sequence[int]) -> tuple[int, int]:
    if len(shape) != 2:
        raise ValueError(f"shape must be [rows, cols], got {list(shape)}")
    rows, cols = (int(n) for n in shape)
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise ValueError(f"shape = {list(shape)} must hold at least two dots, rows and cols >= 1")
    return rows, cols
