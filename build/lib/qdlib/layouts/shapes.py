"""Designs drawn from footprints: the model chain and the ``shapes`` kind.

:func:`model_design` is the paper's parametric chain of ``N`` plunger discs between ``N + 1``
barrier bars (gates ``B0 P0 B1 ... P{N-1} B{N}``); :func:`shapes_design` rasterises the
rectangles, discs and polygons of a config; :func:`dot_centres` places the dots under the
plungers. Footprints and coverage come from :mod:`qdlib.layouts.gates`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from qdlib.layouts.gates import (
    Footprint,
    GateDesign,
    LateralGrid,
    check_inside,
    check_separate,
    coverage_disc,
    coverage_polygon,
    coverage_rectangle,
)


def model_gate_names(n_dots: int) -> tuple[str, ...]:
    """``("B0", "P0", "B1", ..., "P{N-1}", "B{N}")``."""
    names: list[str] = []
    for k in range(n_dots):
        names += [f"B{k}", f"P{k}"]
    return (*names, f"B{n_dots}")


def model_footprints(
    *,
    n_dots: int = 2,
    pitch_nm: float = 105.0,
    plunger_diameter_nm: float = 70.0,
    barrier_width_nm: float = 15.0,
    barrier_length_nm: float = 120.0,
) -> tuple[list[Footprint], tuple[str, ...]]:
    """Outlines and roles of the parametric chain's gates, in the order of
    :func:`model_gate_names` (``tools/make_gds.py`` draws the same outlines into a layout).

    Raises
    ------
    ValueError
        For ``n_dots < 1`` or a pitch that leaves no gap between plungers and barriers.
    """
    if n_dots < 1:
        raise ValueError(f"n_dots must be >= 1, got {n_dots}")
    gap = pitch_nm / 2 - plunger_diameter_nm / 2 - barrier_width_nm / 2
    if gap <= 0:
        raise ValueError(
            f"pitch_nm = {pitch_nm} leaves no gap between a plunger of diameter "
            f"{plunger_diameter_nm} nm and a barrier of width {barrier_width_nm} nm"
        )
    dots_x = (np.arange(n_dots) - (n_dots - 1) / 2) * pitch_nm
    bars_x = (np.arange(n_dots + 1) - n_dots / 2) * pitch_nm
    half_w, half_l = barrier_width_nm / 2, barrier_length_nm / 2
    names = model_gate_names(n_dots)
    outlines, roles = [], []
    for k in range(n_dots + 1):
        outlines.append(
            Footprint.of_shape(
                {"name": names[2 * k], "shape": "rectangle",
                 "x_nm": (bars_x[k] - half_w, bars_x[k] + half_w), "y_nm": (-half_l, half_l)}
            )
        )
        roles.append("barrier")
        if k < n_dots:
            outlines.append(
                Footprint.of_shape(
                    {"name": names[2 * k + 1], "shape": "disc", "centre_nm": (dots_x[k], 0.0),
                     "diameter_nm": plunger_diameter_nm}
                )
            )
            roles.append("plunger")
    return outlines, tuple(roles)


def model_design(
    grid: LateralGrid,
    *,
    n_dots: int = 2,
    pitch_nm: float = 105.0,
    plunger_diameter_nm: float = 70.0,
    barrier_width_nm: float = 15.0,
    barrier_length_nm: float = 120.0,
    n_sub: int = 8,
) -> GateDesign:
    """Parametric linear chain: plunger discs at ``x_j = (j - (N-1)/2) a`` on ``y = 0`` and
    barrier bars (``barrier_width_nm`` along x, ``barrier_length_nm`` along y) midway between
    and outside them, at ``x = (k - N/2) a``."""
    outlines, roles = model_footprints(
        n_dots=n_dots,
        pitch_nm=pitch_nm,
        plunger_diameter_nm=plunger_diameter_nm,
        barrier_width_nm=barrier_width_nm,
        barrier_length_nm=barrier_length_nm,
    )
    # Its gates are separate by the gap check; a model cut by the box is never meant.
    check_inside(grid, outlines)
    dots_x = (np.arange(n_dots) - (n_dots - 1) / 2) * pitch_nm
    return GateDesign(
        names=tuple(fp.name for fp in outlines),
        roles=roles,
        coverage=footprint_coverage(grid, outlines, n_sub=n_sub),
        dot_centres_nm=np.column_stack([dots_x, np.zeros(n_dots)]),
        grid=grid,
    )


def footprint_coverage(
    grid: LateralGrid, outlines: Sequence[Footprint], *, n_sub: int = 8
) -> np.ndarray:
    """``(n_gates, ny, nx)`` coverage of discs and axis-aligned rectangles (the parametric
    designs' gates): rectangles exact, discs supersampled (:func:`coverage_disc`)."""
    cov = []
    for fp in outlines:
        if fp.vertices is None:
            cov.append(coverage_disc(grid, fp.centre, 2 * fp.radius, n_sub=n_sub))
        else:
            (x0, y0), (x1, y1) = fp.vertices.min(axis=0), fp.vertices.max(axis=0)
            cov.append(coverage_rectangle(grid, (x0, x1), (y0, y1)))
    return np.asarray(cov)


def shapes_design(
    grid: LateralGrid,
    gates: Sequence[dict[str, Any]],
    *,
    dot_centres_nm: Sequence[Sequence[float]] | None = None,
    n_sub: int = 8,
) -> GateDesign:
    """Gates listed as shapes (nm).

    Each entry has ``name``, ``role`` and ``shape``: ``rectangle`` with ``x_nm: [x0, x1]``
    and ``y_nm: [y0, y1]``; ``disc`` with ``centre_nm`` and ``diameter_nm``; or ``polygon``
    with ``vertices_nm: [[x, y], ...]``. Dot centres default to the plunger centroids; given,
    there are at most as many as plungers.

    Raises
    ------
    ValueError
        For a bad shape (a size <= 0, a self-intersecting polygon), gates that touch or overlap,
        or more dot centres than plungers. (A gate may cross the box edge; see
        :func:`check_inside`.)
    """
    if not gates:
        raise ValueError("a shapes design needs at least one gate")
    cov = []
    for gate in gates:
        shape = gate.get("shape")
        try:
            if shape == "rectangle":
                cov.append(coverage_rectangle(grid, gate["x_nm"], gate["y_nm"]))
            elif shape == "disc":
                cov.append(
                    coverage_disc(grid, gate["centre_nm"], gate["diameter_nm"], n_sub=n_sub)
                )
            elif shape == "polygon":
                cov.append(coverage_polygon(grid, gate["vertices_nm"], n_sub=n_sub))
            else:
                raise ValueError(f"shape {shape!r} is not rectangle, disc or polygon")
        except ValueError as err:
            raise ValueError(f"gate {gate.get('name')!r}: {err}") from None
    check_separate([Footprint.of_shape(g) for g in gates])
    coverage = np.asarray(cov)
    names = tuple(str(g["name"]) for g in gates)
    roles = tuple(str(g["role"]) for g in gates)
    centres = dot_centres(grid, coverage, roles, dot_centres_nm)
    return GateDesign(
        names=names, roles=roles, coverage=coverage, dot_centres_nm=centres, grid=grid
    )


def dot_centres(
    grid: LateralGrid,
    coverage: np.ndarray,
    roles: Sequence[str],
    given: Sequence[Sequence[float]] | None,
) -> np.ndarray:
    """``(n_dots, 2)`` dot centres ordered along x: ``given`` (one to as many as plungers),
    else the coverage centroid of each plunger."""
    n_plungers = sum(role == "plunger" for role in roles)
    if given is not None:
        centres = np.asarray(given, dtype=float).reshape(-1, 2)
        if not 1 <= len(centres) <= n_plungers:
            raise ValueError(
                f"{len(centres)} dot centres (dot_centres_nm) for {n_plungers} plungers: give "
                "one to as many centres as plungers, or none for the plunger centroids"
            )
    else:
        X, Y = np.meshgrid(grid.x_nm, grid.y_nm)
        centres = np.array(
            [
                [np.sum(c * X) / np.sum(c), np.sum(c * Y) / np.sum(c)]
                for c, role in zip(coverage, roles, strict=True)
                if role == "plunger"
            ]
        ).reshape(-1, 2)
    return centres[np.argsort(centres[:, 0], kind="stable")]
