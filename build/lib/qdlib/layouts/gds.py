"""GDSII gate layouts (``kind: gds``): the file a lithography uses, read with gdstk.

A small YAML legend (``config/gds_legend_schema.yaml``) says which polygons are which gate:

- ``layer`` (and optionally ``datatype``): every polygon of the top cell, flattened through
  its references, on that layer (and datatype);
- ``cell``: the polygons of that cell wherever the top cell places it (references, arrays,
  rotations and magnifications applied), optionally only those on ``layer`` / ``datatype``;
- ``label``: the polygons under every text label of that text: on the label's layer (or on
  ``layer``), those that contain the label's position.

Polygons the legend names no gate for are ignored (a layout has other layers: ohmics, mesa,
markers). Coordinates are converted from the file's unit (``lib.unit``, in metres) to nm, and
the layout's origin is placed at ``origin_nm`` of the simulation frame.

Each gate's polygons are merged (overlapping pieces of one gate are one conductor) and
rasterised with the coverage functions of the ``shapes`` designs (:mod:`qdlib.layouts.gates`):
axis-aligned rectangles exactly, other outlines (a disc is a polygon here) by supersampling.
Gates of different names that overlap or touch are refused, as is a gate outside the grid
(unless ``crop_to_grid``, which cuts the layout at the box, as an image is cut).

Every refusal is a :class:`LayoutError` naming the file, the gate and the legend entry, with
the config key to fix (``gds`` or ``legend``) and how.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gdstk
import numpy as np

from qdlib.layouts.gates import (
    ROLES,
    Footprint,
    GateDesign,
    LateralGrid,
    check_inside,
    check_separate,
    coverage_outline,
)
from qdlib.layouts.shapes import dot_centres

MERGE_PRECISION_NM = 1e-6
"""Vertex rounding (nm) of the merge of a gate's polygons (gdstk's boolean ``precision``)."""


class LayoutError(ValueError):
    """A layout or legend that gives no gate design.

    Attributes
    ----------
    problem
        What is wrong, naming the file and the gate.
    key
        The design's config key where the fix goes: ``"gds"`` (the layout) or ``"legend"``.
    fix
        How to fix it.
    """

    def __init__(self, problem: str, *, key: str, fix: str) -> None:
        super().__init__(f"{problem}; fix: {fix}")
        self.problem, self.key, self.fix = problem, key, fix


@dataclass(frozen=True, eq=False)
class Layout:
    """A GDSII library read with its geometry in nm.

    Attributes
    ----------
    library
        The gdstk library, converted to nm (``library.unit == 1e-9``).
    source
        The file's name, for messages.
    unit_m
        The file's own user unit (m), for messages.
    """

    library: gdstk.Library
    source: str
    unit_m: float


def read_layout(path: str | Path) -> Layout:
    """Read a GDSII file, converting its geometry to nm.

    Raises
    ------
    LayoutError
        For a missing or unreadable file (key ``gds``).
    """
    path = Path(path)
    if not path.is_file():
        raise LayoutError(f"GDSII layout {str(path)!r} not found", key="gds",
                          fix="give the path of an existing .gds file")
    try:
        unit_m, _ = gdstk.gds_units(str(path))
        library = gdstk.read_gds(str(path), unit=1e-9)
    except (OSError, RuntimeError) as err:
        raise LayoutError(
            f"{path.name} is not a readable GDSII file ({err})", key="gds",
            fix="give a GDSII stream file (.gds), as a layout editor writes it",
        ) from None
    return Layout(library=library, source=path.name, unit_m=float(unit_m))


# --------------------------------------------------------------------------- selection


def _layer_tag(layer: int, datatype: int | None) -> str:
    return f"layer {layer}" + ("" if datatype is None else f" / datatype {datatype}")


def _present(polygons: Sequence[gdstk.Polygon]) -> str:
    pairs = sorted({(p.layer, p.datatype) for p in polygons})
    return ", ".join(f"{la}/{dt}" for la, dt in pairs) or "none"


def _top_cell(layout: Layout, legend: Mapping[str, Any]) -> gdstk.Cell:
    cells = {cell.name: cell for cell in layout.library.cells}
    name = legend.get("top_cell")
    if name is not None:
        if name not in cells:
            raise LayoutError(
                f"{layout.source} has no cell named {name!r} (top_cell); its cells are "
                f"{sorted(cells)}", key="legend", fix="name a cell of the layout in top_cell",
            )
        return cells[name]
    tops = layout.library.top_level()
    if len(tops) != 1:
        raise LayoutError(
            f"{layout.source} has {len(tops)} top-level cells "
            f"{sorted(c.name for c in tops)}: which one is the device?", key="legend",
            fix="name it in the legend's top_cell",
        )
    return tops[0]


def _placed(cell: gdstk.Cell, name: str) -> list[gdstk.Polygon] | None:
    """Polygons of every placement of cell ``name`` below ``cell``, in ``cell``'s frame;
    ``None`` when ``cell`` never places it."""
    out: list[gdstk.Polygon] | None = None
    for ref in cell.references:
        child = ref.cell
        if isinstance(child, str):
            continue  # a reference to a cell the file does not hold
        if child.name == name:
            polygons = ref.get_polygons()
        else:
            inner = _placed(child, name)
            if inner is None:
                continue
            holder = gdstk.Cell(f"{child.name}:{name}")
            holder.add(*inner)
            placement = gdstk.Reference(
                holder, ref.origin, ref.rotation, ref.magnification, ref.x_reflection
            )
            placement.repetition = ref.repetition
            polygons = placement.get_polygons()
        out = (out or []) + polygons
    return out


def _on_layer(polygons: list[gdstk.Polygon], spec: Mapping[str, Any]) -> list[gdstk.Polygon]:
    layer, datatype = spec.get("layer"), spec.get("datatype")
    return [
        p for p in polygons
        if (layer is None or p.layer == layer) and (datatype is None or p.datatype == datatype)
    ]


def _select(
    layout: Layout, top: gdstk.Cell, name: str, spec: Mapping[str, Any],
    flat: list[gdstk.Polygon], labels: list[gdstk.Label],
) -> tuple[list[np.ndarray], str]:
    """The polygons (layout frame, nm) of legend gate ``name`` and what selected them."""
    where = f"{layout.source}, cell {top.name!r}"
    if spec.get("cell") is not None:
        cell = spec["cell"]
        cells = sorted(c.name for c in layout.library.cells)
        if cell not in cells:
            raise LayoutError(
                f"legend gate {name!r}: {layout.source} has no cell named {cell!r}; its cells "
                f"are {cells}", key="legend", fix="name a cell of the layout (or use layer)",
            )
        if cell == top.name:
            raise LayoutError(
                f"legend gate {name!r}: cell {cell!r} is the top cell itself, not a gate in it",
                key="legend", fix="name the cell that holds this gate's polygons",
            )
        placed = _placed(top, cell)
        if placed is None:
            raise LayoutError(
                f"legend gate {name!r}: cell {cell!r} is not placed in {where}",
                key="legend", fix="name a cell that the top cell references (or set top_cell)",
            )
        chosen = _on_layer(placed, spec)
        what = f"cell {cell!r}"
        if spec.get("layer") is not None:
            what += f", {_layer_tag(spec['layer'], spec.get('datatype'))}"
        if not chosen:
            raise LayoutError(
                f"legend gate {name!r}: {what} has no polygons in {where}; the cell's "
                f"layer/datatype pairs are {_present(placed)}", key="legend",
                fix="give a layer (and datatype) that the cell uses, or leave them out",
            )
    elif spec.get("label") is not None:
        text = spec["label"]
        found = [lb for lb in labels if lb.text == text]
        if not found:
            texts = sorted({lb.text for lb in labels})
            raise LayoutError(
                f"legend gate {name!r}: no label {text!r} in {where}; its labels are "
                f"{texts if len(texts) <= 20 else [*texts[:20], '...']}", key="legend",
                fix="give the text of a label in the layout (or use layer or cell)",
            )
        chosen, seen = [], set()
        for lb in found:
            layer = spec.get("layer", lb.layer)
            under = [
                (k, p) for k, p in enumerate(flat)
                if p.layer == layer and spec.get("datatype") in (None, p.datatype)
                and p.contain(lb.origin)
            ]
            if not under:
                raise LayoutError(
                    f"legend gate {name!r}: label {text!r} at ({lb.origin[0]:g}, "
                    f"{lb.origin[1]:g}) nm of the layout lies on no polygon of layer {layer} "
                    f"in {where}", key="gds",
                    fix="place the label inside the gate's metal, or give its layer in the legend",
                )
            chosen += [p for k, p in under if k not in seen]
            seen |= {k for k, _ in under}
        what = f"label {text!r}"
    else:
        layer, datatype = spec["layer"], spec.get("datatype")
        chosen = _on_layer(flat, spec)
        what = _layer_tag(layer, datatype)
        if not chosen:
            raise LayoutError(
                f"legend gate {name!r}: {what} has no polygons in {where}; its layer/datatype "
                f"pairs are {_present(flat)}", key="legend",
                fix="give the layer (and datatype) the gate is drawn on",
            )
    return [np.asarray(p.points, dtype=float) for p in chosen], what


@dataclass(frozen=True)
class LayoutGate:
    """One legend gate: its merged outlines in the simulation frame (nm)."""

    name: str
    role: str
    outlines: tuple[np.ndarray, ...]
    selected_by: str


def layout_gates(layout: Layout, legend: Mapping[str, Any]) -> list[LayoutGate]:
    """Every legend gate's merged outlines, placed at ``origin_nm``, in legend order.

    Raises
    ------
    LayoutError
        For an unknown top cell, cell or label, a layer without polygons, a bad role, or a
        gate whose polygons enclose no area.
    """
    gates = legend.get("gates") or {}
    if not gates:
        raise LayoutError(f"the legend of {layout.source} lists no gates", key="legend",
                          fix="give one entry per gate under gates")
    top = _top_cell(layout, legend)
    flat = top.get_polygons()
    labels = top.get_labels()
    origin = np.asarray(legend.get("origin_nm", (0.0, 0.0)), dtype=float)
    out = []
    for name, spec in gates.items():
        role = spec.get("role")
        if role not in ROLES:
            raise LayoutError(f"legend gate {name!r}: role {role!r} is not one of {ROLES}",
                              key="legend", fix="give the gate a role")
        if not any(spec.get(k) is not None for k in ("layer", "cell", "label")):
            raise LayoutError(f"legend gate {name!r} names no polygons", key="legend",
                              fix="give the gate a layer (and datatype), a cell or a label")
        polygons, what = _select(layout, top, str(name), spec, flat, labels)
        merged = gdstk.boolean(
            [gdstk.Polygon(p) for p in polygons], [], "or", precision=MERGE_PRECISION_NM
        )
        if not merged:
            raise LayoutError(
                f"legend gate {name!r}: the polygons of {what} in {layout.source} enclose no "
                "area", key="gds", fix="draw the gate with an area",
            )
        outlines = tuple(np.asarray(p.points, dtype=float) + origin for p in merged)
        out.append(LayoutGate(str(name), str(role), outlines, what))
    return out


# --------------------------------------------------------------------------- design


def gds_design(
    grid: LateralGrid, layout: Layout, legend: Mapping[str, Any], *, n_sub: int = 8
) -> GateDesign:
    """Gate design from a GDSII layout and its legend (see the module docstring).

    Dot centres are the legend's ``dot_centres_nm`` (simulation frame), else the plunger
    centroids.

    Raises
    ------
    LayoutError
        Naming the file, the gate and the fix: the selection errors of
        :func:`layout_gates`, gates of different names that overlap or touch, a layout
        outside the grid (or a gate reaching beyond it, unless ``crop_to_grid``), a gate that
        covers no node by half, bad dot centres.
    """
    gates = layout_gates(layout, legend)
    box = (grid.x_nm[0], grid.x_nm[-1], grid.y_nm[0], grid.y_nm[-1])
    pieces = [np.vstack(g.outlines) for g in gates]
    lo, hi = np.min([p.min(axis=0) for p in pieces], axis=0), np.max(
        [p.max(axis=0) for p in pieces], axis=0
    )
    if hi[0] <= box[0] or lo[0] >= box[1] or hi[1] <= box[2] or lo[1] >= box[3]:
        raise LayoutError(
            f"the gates of {layout.source} span x in [{lo[0]:g}, {hi[0]:g}] and y in "
            f"[{lo[1]:g}, {hi[1]:g}] nm of the simulation frame (file unit "
            f"{layout.unit_m:g} m, origin_nm {list(legend.get('origin_nm', [0.0, 0.0]))}): "
            f"outside the grid, x in [{box[0]:g}, {box[1]:g}] and y in [{box[2]:g}, "
            f"{box[3]:g}] nm",
            key="legend",
            fix="set origin_nm to where the layout's (0, 0) lies in the simulation frame "
            "(the grid is centred on grid.centre_nm)",
        )
    crop = bool(legend.get("crop_to_grid", False))
    if crop:
        gates = [_cropped(g, box, layout) for g in gates]
    if not crop:
        try:
            check_inside(grid, [Footprint(g.name, vertices=v) for g in gates for v in g.outlines])
        except ValueError as err:
            raise LayoutError(
                f"{layout.source}: {err}".removesuffix(
                    "; move the gate inside or enlarge grid.size_nm"
                ),
                key="legend",
                fix="move the layout with the legend's origin_nm, enlarge grid.size_nm, or "
                "set crop_to_grid: true to cut the layout at the box",
            ) from None
    outlines = {g.name: [Footprint(g.name, vertices=v) for v in g.outlines] for g in gates}
    for i, a in enumerate(gates):
        for b in gates[i + 1 :]:
            try:
                check_separate(outlines[a.name] + outlines[b.name])
            except ValueError:
                raise LayoutError(
                    f"{layout.source}: gates {a.name!r} ({a.selected_by}) and {b.name!r} "
                    f"({b.selected_by}) overlap or touch: gates must be separate conductors "
                    "with a gap between them", key="gds",
                    fix="separate them in the layout, or map their polygons to one gate",
                ) from None
    coverage = np.asarray(
        [sum(coverage_outline(grid, v, n_sub=n_sub) for v in g.outlines) for g in gates]
    )
    names = tuple(g.name for g in gates)
    roles = tuple(g.role for g in gates)
    try:
        centres = dot_centres(grid, coverage, roles, legend.get("dot_centres_nm"))
    except ValueError as err:
        raise LayoutError(f"{layout.source}: {err}", key="legend",
                          fix="give at most one dot centre per plunger, or none") from None
    try:
        return GateDesign(
            names=names, roles=roles, coverage=coverage, dot_centres_nm=centres, grid=grid
        )
    except ValueError as err:
        raise LayoutError(
            f"{layout.source}: {err}", key="legend",
            fix="draw the gate inside the grid at a size it resolves (or refine the grid)",
        ) from None


def _cropped(gate: LayoutGate, box: tuple[float, ...], layout: Layout) -> LayoutGate:
    """The gate without its outlines that lie wholly outside the box."""
    kept = tuple(
        v for v in gate.outlines
        if v[:, 0].max() > box[0] and v[:, 0].min() < box[1]
        and v[:, 1].max() > box[2] and v[:, 1].min() < box[3]
    )
    if not kept:
        raise LayoutError(
            f"legend gate {gate.name!r} ({gate.selected_by}) of {layout.source} lies outside "
            f"the grid, x in [{box[0]:g}, {box[1]:g}] and y in [{box[2]:g}, {box[3]:g}] nm",
            key="legend", fix="remove the gate from the legend, or move the layout (origin_nm)",
        )
    return LayoutGate(gate.name, gate.role, kept, gate.selected_by)
