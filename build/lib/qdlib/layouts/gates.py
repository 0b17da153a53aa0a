"""Gate designs: named gate footprints rasterised onto the lateral grid, and dot centres.

Five kinds of design give the same :class:`GateDesign`:

- ``model``: the parametric linear chain of N dots (N plunger discs, N + 1 barrier bars),
  gates named ``B0 P0 B1 P1 ... P{N-1} B{N}``;
- ``array``: the parametric rows x columns lattice of :mod:`qdlib.layouts.arrays`, built from the
  footprints and coverage functions here;
- ``shapes``: rectangles, discs and polygons listed in nm;
- ``image``: a lithography image plus a legend, either colour-coded (one colour a gate) or
  greyscale, thresholded into connected components named by seed points;
- ``gds``: a GDSII layout plus a legend (:mod:`qdlib.layouts.gds`), its polygons rasterised by the
  functions here.

Rasterisation. A gate is stored as its *coverage* ``c`` in [0, 1] at every node: the fraction
of the node's dual cell ``[x - h/2, x + h/2] x [y - h/2, y + h/2]`` (clipped to the box) that
the gate covers. Coverage keeps the sub-cell position of every edge, which the Poisson solver
uses (see :mod:`qdlib.electrostatics.poisson`); a plain inside/outside mask of the nodes would move
edges by up to ``h/2``, an O(h) error of 5-25 % on paper-like grids. Rectangles and pixel images are
integrated exactly; discs and polygons by ``n_sub x n_sub`` supersampling of each cell.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.path import Path as PolygonPath

ROLES = ("plunger", "barrier", "accumulation", "screening")


@dataclass(frozen=True)
class LateralGrid:
    """Uniform lateral grid of nodes, spacing ``spacing_nm`` in x and y.

    Attributes
    ----------
    x_nm, y_nm
        Node coordinates (nm), increasing, uniformly spaced.
    """

    x_nm: np.ndarray
    y_nm: np.ndarray

    def __post_init__(self) -> None:
        for name, axis in (("x", self.x_nm), ("y", self.y_nm)):
            if axis.ndim != 1 or axis.size < 3:
                raise ValueError(f"lateral grid axis {name} needs at least 3 nodes")
            steps = np.diff(axis)
            if not np.allclose(steps, steps[0], rtol=1e-9, atol=0) or steps[0] <= 0:
                raise ValueError(f"lateral grid axis {name} must be uniform and increasing")
        if not np.isclose(self.x_nm[1] - self.x_nm[0], self.y_nm[1] - self.y_nm[0], rtol=1e-9):
            raise ValueError("lateral grid must have the same spacing in x and y")

    @property
    def spacing_nm(self) -> float:
        return float(self.x_nm[1] - self.x_nm[0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (self.y_nm.size, self.x_nm.size)

    @classmethod
    def from_size(
        cls, spacing_nm: float, size_nm: Sequence[float], centre_nm: Sequence[float] = (0.0, 0.0)
    ) -> LateralGrid:
        """Grid of ``size_nm = (Lx, Ly)``, centred; ``L / spacing`` must be whole."""
        axes = []
        for name, length, centre in zip("xy", size_nm, centre_nm, strict=True):
            n_cells = length / spacing_nm
            if not np.isclose(n_cells, round(n_cells), rtol=0, atol=1e-9) or n_cells < 2:
                raise ValueError(
                    f"grid size along {name} ({length} nm) must be a whole number (>= 2) of "
                    f"spacing_nm = {spacing_nm} nm"
                )
            n = round(n_cells)
            axes.append(centre - length / 2 + spacing_nm * np.arange(n + 1))
        return cls(x_nm=axes[0], y_nm=axes[1])

    def dual_intervals(self, axis: str) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper edges of each node's dual cell along ``axis``, clipped to the box."""
        nodes = self.x_nm if axis == "x" else self.y_nm
        h = self.spacing_nm
        return (np.maximum(nodes - h / 2, nodes[0]), np.minimum(nodes + h / 2, nodes[-1]))


def subgrid_stride(fine: LateralGrid, coarse: LateralGrid) -> int:
    """``r`` such that ``coarse``'s nodes are every ``r``-th node of ``fine`` (same box).

    Raises ``ValueError`` when they are not.
    """
    r = round(coarse.spacing_nm / fine.spacing_nm)
    for f, c in ((fine.x_nm, coarse.x_nm), (fine.y_nm, coarse.y_nm)):
        if r < 1 or f[::r].shape != c.shape or not np.allclose(f[::r], c, rtol=0, atol=1e-6):
            raise ValueError(
                f"the grid of spacing {fine.spacing_nm} nm does not hold every node of the "
                f"grid of spacing {coarse.spacing_nm} nm"
            )
    return int(r)


@dataclass(frozen=True)
class GateDesign:
    """Named gates on a lateral grid.

    Attributes
    ----------
    names
        Gate names, in the design's canonical order.
    roles
        One of :data:`ROLES` per gate.
    coverage
        ``(n_gates, ny, nx)`` fraction of each node's dual cell covered by each gate.
    dot_centres_nm
        ``(n_dots, 2)`` nominal (x, y) dot centres: ordered along x, or row by row for an
        array (:mod:`qdlib.layouts.arrays`).
    grid
        The lateral grid.
    """

    names: tuple[str, ...]
    roles: tuple[str, ...]
    coverage: np.ndarray
    dot_centres_nm: np.ndarray
    grid: LateralGrid

    def __post_init__(self) -> None:
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"gate names must be unique, got {list(self.names)}")
        if len(self.roles) != len(self.names):
            raise ValueError("one role per gate is required")
        for name, role in zip(self.names, self.roles, strict=True):
            if role not in ROLES:
                raise ValueError(f"gate {name!r}: role {role!r} is not one of {ROLES}")
        if self.coverage.shape != (len(self.names), *self.grid.shape):
            raise ValueError("coverage must have shape (n_gates, ny, nx)")
        for name, cov in zip(self.names, self.coverage, strict=True):
            if cov.max() < 0.5:
                raise ValueError(
                    f"gate {name!r} covers no grid node by half or more (it is missing from the "
                    f"grid or narrower than spacing_nm = {self.grid.spacing_nm} nm): refine "
                    "the grid or move the gate inside it"
                )
        overlap = np.sum(self.coverage, axis=0)
        if overlap.max() > 1 + 1e-9:
            j, i = np.unravel_index(np.argmax(overlap), overlap.shape)
            both = [n for n, c in zip(self.names, self.coverage[:, j, i], strict=True) if c > 0]
            raise ValueError(
                f"gates {both} overlap near (x, y) = ({self.grid.x_nm[i]:.1f}, "
                f"{self.grid.y_nm[j]:.1f}) nm: gates must be separate conductors"
            )

    def index(self, name: str) -> int:
        """Position of gate ``name``; a clear error for an unknown name."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no gate named {name!r}; gates are {list(self.names)}") from None


# --------------------------------------------------------------------------- coverage


def _interval_overlap(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Overlap lengths of intervals ``[lo_i, hi_i]`` with ``[a_j, b_j]``: shape ``(i, j)``."""
    return np.clip(
        np.minimum(hi[:, None], b[None, :]) - np.maximum(lo[:, None], a[None, :]), 0.0, None
    )


def coverage_rectangle(
    grid: LateralGrid, x_nm: Sequence[float], y_nm: Sequence[float]
) -> np.ndarray:
    """Exact coverage of the axis-aligned rectangle ``x_nm[0] < x < x_nm[1]``, same for y."""
    for axis, (lo, hi) in (("x_nm", x_nm), ("y_nm", y_nm)):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"rectangle {axis} = {[lo, hi]} must be [low, high] with low < high")
    (x0, x1), (y0, y1) = x_nm, y_nm
    fx = _axis_fraction(grid, "x", np.array([x0]), np.array([x1]))[:, 0]
    fy = _axis_fraction(grid, "y", np.array([y0]), np.array([y1]))[:, 0]
    return fy[:, None] * fx[None, :]


def _axis_fraction(grid: LateralGrid, axis: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lo, hi = grid.dual_intervals(axis)
    return _interval_overlap(lo, hi, a, b) / (hi - lo)[:, None]


def coverage_region(
    grid: LateralGrid,
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray],
    *,
    n_sub: int = 8,
    bounds: Sequence[float] | None = None,
) -> np.ndarray:
    """Coverage of the region ``inside(x, y)`` by ``n_sub x n_sub`` midpoint supersampling.

    ``bounds = (x_min, x_max, y_min, y_max)``, when given, must contain the region: only the
    cells that reach into it are sampled (the same coverage, faster for small gates).
    """
    frac = (np.arange(n_sub) + 0.5) / n_sub
    sub, keep = [], []
    for k, axis in enumerate("xy"):
        lo, hi = grid.dual_intervals(axis)
        cells = (
            np.ones(lo.size, dtype=bool)
            if bounds is None
            else (hi >= bounds[2 * k]) & (lo <= bounds[2 * k + 1])
        )
        keep.append(cells)
        sub.append(lo[cells, None] + (hi - lo)[cells, None] * frac[None, :])
    xs, ys = sub  # (nx, n_sub), (ny, n_sub) of the sampled cells
    cov = np.zeros(grid.shape)
    if xs.size and ys.size:
        X = np.broadcast_to(xs[None, None, :, :], (ys.shape[0], n_sub, *xs.shape))
        Y = np.broadcast_to(ys[:, :, None, None], X.shape)
        cov[np.ix_(keep[1], keep[0])] = inside(X, Y).mean(axis=(1, 3))
    return cov


def coverage_disc(
    grid: LateralGrid, centre_nm: Sequence[float], diameter_nm: float, *, n_sub: int = 8
) -> np.ndarray:
    """Coverage of a disc (supersampled)."""
    if not (np.isfinite(diameter_nm) and diameter_nm > 0):
        raise ValueError(f"disc diameter_nm = {diameter_nm} must be > 0")
    cx, cy = centre_nm
    r2 = (diameter_nm / 2) ** 2
    r = diameter_nm / 2
    return coverage_region(
        grid, lambda x, y: (x - cx) ** 2 + (y - cy) ** 2 < r2, n_sub=n_sub,
        bounds=(cx - r, cx + r, cy - r, cy + r),
    )


def coverage_polygon(
    grid: LateralGrid, vertices_nm: Sequence[Sequence[float]], *, n_sub: int = 8
) -> np.ndarray:
    """Coverage of a simple polygon with vertices ``(x, y)`` in nm (supersampled)."""
    return coverage_outline(grid, _simple_polygon(vertices_nm), n_sub=n_sub)


def coverage_outline(grid: LateralGrid, vertices_nm: np.ndarray, *, n_sub: int = 8) -> np.ndarray:
    """Coverage of a closed outline ``(n, 2)`` in nm, not checked: exact for an axis-aligned
    rectangle, else supersampled like :func:`coverage_polygon` (points inside by the winding
    rule, so the keyhole outlines of polygons with holes are read right).

    For outlines that are already valid (the merged polygons of a layout): checking an
    outline of many vertices for self-intersection costs O(n^2).
    """
    verts = np.asarray(vertices_nm, dtype=float)
    x0, y0 = verts.min(axis=0)
    x1, y1 = verts.max(axis=0)
    if len(verts) == 4 and _axis_aligned(verts):
        return coverage_rectangle(grid, (x0, x1), (y0, y1))
    path = PolygonPath(verts)

    def inside(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        pts = np.column_stack([x.ravel(), y.ravel()])
        return path.contains_points(pts).reshape(x.shape)

    return coverage_region(grid, inside, n_sub=n_sub, bounds=(x0, x1, y0, y1))


def _axis_aligned(verts: np.ndarray) -> bool:
    """Whether every edge of the closed outline runs along x or along y."""
    step = np.roll(verts, -1, axis=0) - verts
    return bool(np.all((step[:, 0] == 0) | (step[:, 1] == 0)))


def coverage_pixels(
    grid: LateralGrid, mask: np.ndarray, *, pixel_nm: float, centre_nm: Sequence[float] = (0.0, 0.0)
) -> np.ndarray:
    """Exact coverage of a pixel mask (row 0 at the top, i.e. at the largest y).

    The image is ``cols x pixel_nm`` wide and ``rows x pixel_nm`` tall, centred on
    ``centre_nm``; each grid cell's coverage is the area-weighted mean of the pixels it
    overlaps, ``C = W_y M W_x^T``.
    """
    rows, cols = mask.shape
    x_left = centre_nm[0] - cols * pixel_nm / 2
    y_top = centre_nm[1] + rows * pixel_nm / 2
    col_edges = x_left + pixel_nm * np.arange(cols + 1)
    row_edges = y_top - pixel_nm * np.arange(rows + 1)
    Wx = _axis_fraction(grid, "x", col_edges[:-1], col_edges[1:])
    Wy = _axis_fraction(grid, "y", row_edges[1:], row_edges[:-1])
    return Wy @ mask.astype(float) @ Wx.T


# --------------------------------------------------------------------------- geometry

TOUCH_NM = 1e-6
"""Gates closer than this (nm) touch: they would be one conductor."""


def _simple_polygon(vertices_nm: Sequence[Sequence[float]]) -> np.ndarray:
    """``(n, 2)`` vertices of a simple polygon: distinct corners, an area, no crossing edges."""
    verts = np.asarray(vertices_nm, dtype=float)
    if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3 or not np.all(np.isfinite(verts)):
        raise ValueError("a polygon needs at least 3 finite vertices given as [x, y] pairs")
    n = len(verts)
    edges = [(verts[i], verts[(i + 1) % n]) for i in range(n)]
    for i, (a, b) in enumerate(edges):
        if np.hypot(*(b - a)) <= TOUCH_NM:
            raise ValueError(
                f"polygon vertex {(i + 1) % n} repeats vertex {i}: list each corner once "
                "(the polygon closes itself)"
            )
    for i in range(n):
        for j in range(i + 2, n - (i == 0)):
            if _segment_distance(*edges[i], *edges[j]) <= TOUCH_NM:
                raise ValueError(
                    f"the polygon intersects itself: edges {i} and {j} (from vertices {i} and "
                    f"{j}) cross or touch; order the vertices around the outline"
                )
    x, y = verts.T
    if abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2 <= TOUCH_NM**2:
        raise ValueError("the polygon encloses no area (its vertices are collinear)")
    return verts


def _orientation(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    u = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.hypot(*(p - a - u * ab)))


def _segment_distance(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> float:
    """Shortest distance between segments ``p1 p2`` and ``q1 q2`` (0 when they cross)."""
    d1, d2 = _orientation(q1, q2, p1), _orientation(q1, q2, p2)
    d3, d4 = _orientation(p1, p2, q1), _orientation(p1, p2, q2)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(
        _point_segment_distance(p1, q1, q2),
        _point_segment_distance(p2, q1, q2),
        _point_segment_distance(q1, p1, p2),
        _point_segment_distance(q2, p1, p2),
    )


@dataclass(frozen=True)
class Footprint:
    """A gate's outline in nm: a polygon (``vertices``) or a disc (``centre``, ``radius``)."""

    name: str
    vertices: np.ndarray | None = None
    centre: np.ndarray | None = None
    radius: float = 0.0

    @classmethod
    def of_shape(cls, gate: dict[str, Any]) -> Footprint:
        """Outline of a ``shapes`` design entry (its sizes checked by the coverage functions)."""
        shape, name = gate.get("shape"), str(gate.get("name"))
        if shape == "rectangle":
            (x0, x1), (y0, y1) = gate["x_nm"], gate["y_nm"]
            return cls(name, vertices=np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float))
        if shape == "disc":
            return cls(name, centre=np.asarray(gate["centre_nm"], float),
                       radius=float(gate["diameter_nm"]) / 2)
        return cls(name, vertices=np.asarray(gate["vertices_nm"], float))

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)``."""
        if self.vertices is not None:
            (x0, y0), (x1, y1) = self.vertices.min(axis=0), self.vertices.max(axis=0)
            return float(x0), float(x1), float(y0), float(y1)
        (cx, cy), r = self.centre, self.radius
        return cx - r, cx + r, cy - r, cy + r

    def distance(self, other: Footprint) -> float:
        """Gap to ``other`` in nm; 0 when they touch or overlap."""
        if self.vertices is None and other.vertices is None:
            return max(0.0, float(np.hypot(*(self.centre - other.centre))) - self.radius
                       - other.radius)
        if self.vertices is None:
            return other.distance(self)
        edges = list(zip(self.vertices, np.roll(self.vertices, -1, axis=0), strict=True))
        path = PolygonPath(self.vertices)
        if other.vertices is None:
            if path.contains_point(other.centre):
                return 0.0
            gap = min(_point_segment_distance(other.centre, a, b) for a, b in edges)
            return max(0.0, gap - other.radius)
        if path.contains_point(other.vertices[0]) or PolygonPath(other.vertices).contains_point(
            self.vertices[0]
        ):
            return 0.0
        others = list(zip(other.vertices, np.roll(other.vertices, -1, axis=0), strict=True))
        return min(_segment_distance(a, b, c, d) for a, b in edges for c, d in others)


def check_inside(grid: LateralGrid, footprints: Sequence[Footprint]) -> None:
    """Every gate inside the grid's box.

    Not part of :func:`qdlib.layouts.shapes.shapes_design`: a gate may cross a box edge that is a
    mirror plane of a symmetric problem (a Neumann wall). Designs of the workflow config must lie
    inside.

    Raises
    ------
    ValueError
        Naming the gate (``gate 'X' reaches beyond the grid ...``).
    """
    box = (grid.x_nm[0], grid.x_nm[-1], grid.y_nm[0], grid.y_nm[-1])
    for fp in footprints:
        x0, x1, y0, y1 = fp.bounds()
        if x0 < box[0] - TOUCH_NM or x1 > box[1] + TOUCH_NM or y0 < box[2] - TOUCH_NM or (
            y1 > box[3] + TOUCH_NM
        ):
            raise ValueError(
                f"gate {fp.name!r} reaches beyond the grid: it spans x in [{x0:g}, {x1:g}] and "
                f"y in [{y0:g}, {y1:g}] nm, the grid x in [{box[0]:g}, {box[1]:g}] and y in "
                f"[{box[2]:g}, {box[3]:g}] nm; move the gate inside or enlarge grid.size_nm"
            )


def check_separate(footprints: Sequence[Footprint]) -> None:
    """No two gates touching or overlapping (they would be one conductor).

    Footprints of the same name are pieces of one gate and are not compared.

    Raises
    ------
    ValueError
        Naming the two gates (``gates 'X' and 'Y' touch ...``).
    """
    boxes = [fp.bounds() for fp in footprints]
    for i, a in enumerate(footprints):
        for j in range(i + 1, len(footprints)):
            b, (ax0, ax1, ay0, ay1), (bx0, bx1, by0, by1) = footprints[j], boxes[i], boxes[j]
            if a.name == b.name:
                continue
            if max(bx0 - ax1, ax0 - bx1, by0 - ay1, ay0 - by1) > TOUCH_NM:
                continue  # their bounding boxes are apart
            if a.distance(b) <= TOUCH_NM:
                raise ValueError(
                    f"gates {a.name!r} and {b.name!r} touch or overlap: gates must be separate "
                    "conductors with a gap between them"
                )


# --------------------------------------------------------------------------- model design


# --------------------------------------------------------------------------- shapes design


# --------------------------------------------------------------------------- image design


