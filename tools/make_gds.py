"""Write config/designs/model.gds and its legend model_gds.yaml: the model design as a layout.

The gates are those of ``kind: model`` with the schema's defaults (two dots, pitch 105 nm,
plunger discs of 70 nm, barriers 15 x 120 nm), drawn with the outlines of
:func:`qdlib.layouts.shapes.model_footprints`; each disc is a polygon of ``DISC_VERTICES`` vertices
on the circle. The file is laid out as a designer's would be:

- user unit 1 um, database unit 1 pm (``precision``): a 1 nm database unit would move the
  disc vertices by up to 0.5 nm;
- one cell per gate (named like the gate, drawn about its own centre, on its own layer
  ``LAYERS[name]``, datatype 0, with a text label of its name), placed by references in the
  top cell ``MODEL``;
- the layout's origin at the lower-left corner of a 600 x 400 nm frame, so the device centre
  is at ``(300, 200)`` nm of the layout and the legend's ``origin_nm`` is ``[-300, -200]``.

The legend maps gates by layer; tests read the same file through cells and labels. The file
is byte-for-byte reproducible (fixed timestamp). Run from the project root:

    python tools/make_gds.py
"""

from __future__ import annotations

import datetime
from pathlib import Path

import gdstk
import numpy as np

from qdlib.config import load_schema
from qdlib.layouts.shapes import model_footprints

UNIT_M, PRECISION_M = 1e-6, 1e-12
DISC_VERTICES = 720
DEVICE_CENTRE_NM = (300.0, 200.0)
TOP = "MODEL"
LAYERS = {"B0": 1, "P0": 2, "B1": 3, "P1": 4, "B2": 5}
GEOMETRY = ("n_dots", "pitch_nm", "plunger_diameter_nm", "barrier_width_nm", "barrier_length_nm")
TIMESTAMP = datetime.datetime(2026, 12, 15)
OUT = Path("config/designs")


def model_defaults() -> dict[str, float]:
    """The geometry of ``kind: model`` when the config gives none (the schema's defaults)."""
    props = load_schema()["$defs"]["model_design"]["properties"]
    return {key: props[key]["default"] for key in GEOMETRY}


def library() -> tuple[gdstk.Library, dict[str, str]]:
    """The layout and each gate's role."""
    outlines, roles = model_footprints(**model_defaults())
    lib = gdstk.Library("QDLIB_MODEL", unit=UNIT_M, precision=PRECISION_M)
    top = lib.new_cell(TOP)
    nm = 1e-9 / UNIT_M  # one nm in user units
    for fp in outlines:
        if fp.vertices is None:
            centre = fp.centre
            angle = 2 * np.pi * np.arange(DISC_VERTICES) / DISC_VERTICES
            local = fp.radius * np.column_stack([np.cos(angle), np.sin(angle)])
        else:
            centre = fp.vertices.mean(axis=0)
            local = fp.vertices - centre
        cell = lib.new_cell(fp.name)
        cell.add(gdstk.Polygon(local * nm, layer=LAYERS[fp.name]))
        cell.add(gdstk.Label(fp.name, (0.0, 0.0), layer=LAYERS[fp.name]))
        top.add(gdstk.Reference(cell, (np.asarray(DEVICE_CENTRE_NM) + centre) * nm))
    return lib, {fp.name: role for fp, role in zip(outlines, roles, strict=True)}


def legend_text(roles: dict[str, str]) -> str:
    defaults = model_defaults()
    pitch = defaults["pitch_nm"]
    dots = [(j - (defaults["n_dots"] - 1) / 2) * pitch for j in range(defaults["n_dots"])]
    lines = [
        "# Legend of model.gds: the model design (kind: model, schema defaults) as a GDSII",
        "# layout, written with this file by tools/make_gds.py. One layer per gate; the file",
        "# also has one cell and one text label per gate, named like the gate.",
        f"top_cell: {TOP}                # the cell holding the device",
        f"origin_nm: [{-DEVICE_CENTRE_NM[0]}, {-DEVICE_CENTRE_NM[1]}]   # where the layout's "
        "(0, 0) lies in the simulation frame (nm)",
        "dot_centres_nm: [" + ", ".join(f"[{x}, 0.0]" for x in dots) + "]",
        "gates:                        # name: polygons (layer [, datatype], cell or label), role",
    ]
    lines += [f"  {name}: {{layer: {LAYERS[name]}, role: {role}}}" for name, role in roles.items()]
    return "\n".join(lines) + "\n"


def main() -> None:
    lib, roles = library()
    gds = OUT / "model.gds"
    lib.write_gds(gds, max_points=8190, timestamp=TIMESTAMP)
    (OUT / "model_gds.yaml").write_text(legend_text(roles))
    print(f"wrote {gds} ({gds.stat().st_size} bytes) and {OUT / 'model_gds.yaml'}")


if __name__ == "__main__":
    main()
