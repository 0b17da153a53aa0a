"""The design stage: gates, heterostructure and grid from config, as one Dataset.

``results/{design}/design.nc`` holds everything the Poisson stage needs (gate coverage on the
lateral grid, the vertical grid with its permittivities, the gate layer and 2DEG planes) and
what later stages and figures read (gate roles, dot centres, the layer table).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from qdlib.gates import GateDesign, LateralGrid, image_design, model_design, shapes_design
from qdlib.heterostructure import Heterostructure, StackGrid


def lateral_grid(grid_cfg: dict[str, Any]) -> LateralGrid:
    """Lateral grid from a ``grid`` config block."""
    return LateralGrid.from_size(
        float(grid_cfg["spacing_nm"]), grid_cfg["size_nm"], grid_cfg.get("centre_nm", (0.0, 0.0))
    )


def build_design(
    spec: dict[str, Any],
    default_grid: dict[str, Any],
    *,
    image: np.ndarray | None = None,
    legend: dict[str, Any] | None = None,
) -> GateDesign:
    """Gate design from one entry of the ``designs`` config block.

    ``image`` (RGB array) and ``legend`` (parsed YAML) are required for ``kind: image``; the
    caller reads them (no I/O here).
    """
    grid = lateral_grid(spec.get("grid") or default_grid)
    kind = spec["kind"]
    if kind == "model":
        return model_design(
            grid,
            n_dots=int(spec["n_dots"]),
            pitch_nm=float(spec["pitch_nm"]),
            plunger_diameter_nm=float(spec["plunger_diameter_nm"]),
            barrier_width_nm=float(spec["barrier_width_nm"]),
            barrier_length_nm=float(spec["barrier_length_nm"]),
        )
    if kind == "shapes":
        return shapes_design(grid, spec["gates"], dot_centres_nm=spec.get("dot_centres_nm"))
    if kind == "image":
        if image is None or legend is None:
            raise ValueError("an image design needs the image array and its legend")
        return image_design(grid, image, legend)
    raise ValueError(f"design kind {kind!r} is not model, shapes or image")


def design_dataset(design: GateDesign, stack: Heterostructure, stack_grid: StackGrid) -> xr.Dataset:
    """Everything about a design as a Dataset (see the module docstring)."""
    grid = design.grid
    layers = stack.layers
    z_mid = 0.5 * (stack_grid.z_nm[1:] + stack_grid.z_nm[:-1])
    return xr.Dataset(
        {
            "coverage": (
                ("gate", "y", "x"),
                design.coverage,
                {"units": "1", "long_name": "fraction of each node's cell covered by the gate"},
            ),
            "role": (
                ("gate",),
                np.array(design.roles, dtype=object),
                {"units": "1", "long_name": "gate role"},
            ),
            "dot_centre_nm": (
                ("dot", "xy"),
                design.dot_centres_nm,
                {"units": "nm", "long_name": "nominal dot centre"},
            ),
            "eps_r": (
                ("z_mid",),
                stack_grid.eps_segment,
                {"units": "1", "long_name": "relative permittivity of each vertical grid segment"},
            ),
            "layer_top_nm": (
                ("layer",),
                stack.interfaces_nm[:-1],
                {"units": "nm", "long_name": "depth of the top of the layer"},
            ),
            "layer_thickness_nm": (
                ("layer",),
                [la.thickness_nm for la in layers],
                {"units": "nm", "long_name": "layer thickness"},
            ),
            "layer_eps_r": (
                ("layer",),
                [la.eps_r for la in layers],
                {"units": "1", "long_name": "layer relative permittivity"},
            ),
        },
        coords={
            "gate": ("gate", list(design.names), {"units": "1", "long_name": "gate name"}),
            "y": ("y", grid.y_nm, {"units": "nm", "long_name": "lateral position y"}),
            "x": ("x", grid.x_nm, {"units": "nm", "long_name": "lateral position x"}),
            "z": (
                "z",
                stack_grid.z_nm,
                {"units": "nm", "long_name": "depth below the top of the stack"},
            ),
            "z_mid": (
                "z_mid",
                z_mid,
                {"units": "nm", "long_name": "depth of the vertical segment midpoints"},
            ),
            "dot": (
                "dot",
                np.arange(len(design.dot_centres_nm)),
                {"units": "1", "long_name": "dot index along x"},
            ),
            "xy": ("xy", ["x", "y"], {"units": "1", "long_name": "component"}),
            "layer": (
                "layer",
                [la.name for la in layers],
                {"units": "1", "long_name": "layer name, top to bottom"},
            ),
        },
        attrs={
            "gate_layer": stack.gate_layer,
            "gate_k_top": int(stack_grid.gate_k[0]),
            "gate_k_bottom": int(stack_grid.gate_k[1]),
            "k_2deg": int(stack_grid.k_2deg),
            "two_deg_depth_nm": float(stack.two_deg_depth_nm),
        },
    )


def from_dataset(ds: xr.Dataset) -> tuple[GateDesign, StackGrid]:
    """Rebuild the gate design and vertical grid stored by :func:`design_dataset`."""
    grid = LateralGrid(x_nm=ds["x"].values.astype(float), y_nm=ds["y"].values.astype(float))
    design = GateDesign(
        names=tuple(str(g) for g in ds["gate"].values),
        roles=tuple(str(r) for r in ds["role"].values),
        coverage=ds["coverage"].values,
        dot_centres_nm=ds["dot_centre_nm"].values.reshape(-1, 2),
        grid=grid,
    )
    stack_grid = StackGrid(
        z_nm=ds["z"].values.astype(float),
        eps_segment=ds["eps_r"].values.astype(float),
        gate_k=(int(ds.attrs["gate_k_top"]), int(ds.attrs["gate_k_bottom"])),
        k_2deg=int(ds.attrs["k_2deg"]),
    )
    return design, stack_grid


def window_spec(spec: dict[str, Any], gate_names: list[str]) -> tuple[list[str], dict[str, float]]:
    """The two-dot window gates and the fixed voltages of the other gates of a design.

    ``spec["window_gates"]`` defaults to the first five gates; gates that are neither in the
    window nor in ``spec["fixed_voltages_V"]`` are held at 0 V.

    Raises
    ------
    KeyError
        For a window or fixed gate that the design does not have.
    """
    window = list(spec.get("window_gates") or gate_names[:5])
    fixed_cfg = dict(spec.get("fixed_voltages_V") or {})
    unknown = sorted((set(window) | set(fixed_cfg)) - set(gate_names))
    if unknown:
        raise KeyError(f"no gate named {unknown} in this design; gates are {gate_names}")
    if len(window) != 5:
        raise ValueError(f"the window needs 5 gates (B P B P B), got {window}")
    fixed = {g: float(fixed_cfg.get(g, 0.0)) for g in gate_names if g not in window}
    return window, fixed


def derived_designs(name: str, spec: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Extra model designs a base design's tables need, by name.

    ``{name}-v{k}``: the geometry variants of ``tables.variants`` (k from 1);
    ``{name}-a{k}``: the design re-solved at ``tables.validation_pitches_nm[k]`` (k from 0),
    except at the nominal pitch, which is the design itself.
    """
    tables = spec.get("tables") or {}
    if spec["kind"] != "model":
        if tables.get("variants") or tables.get("validation_pitches_nm"):
            raise ValueError(
                f"design {name!r}: tables.variants and validation_pitches_nm "
                "need a model design (its gates are re-placed)"
            )
        return {}
    base = {k: v for k, v in spec.items() if k != "tables"}
    out = {}
    for k, variant in enumerate(tables.get("variants") or [], start=1):
        out[f"{name}-v{k}"] = {**base, **variant}
    for k, pitch in enumerate(tables.get("validation_pitches_nm") or []):
        if float(pitch) != float(spec["pitch_nm"]):
            out[f"{name}-a{k}"] = {**base, "pitch_nm": float(pitch)}
    return out
