"""The design stage: gates, heterostructure and grid from config, as one Dataset.

``results/{design}/design.nc`` holds everything the Poisson stage needs (gate coverage on the
lateral grid and, with ``poisson.lateral_refine > 1``, on the finer Poisson grid as
``poisson_coverage``; the vertical grid with its permittivities, the gate layer and 2DEG planes) and
what later stages and figures read (gate roles, dot centres, the layer table), and the
design's resolved record (:class:`DesignRecord`: tuned window, fixed voltages, nominal
pitch), worked out once from the config here and read by every later stage.

Derived designs are named here too (:func:`derived_designs`, :func:`chain_design`,
:func:`validation_designs`, :func:`pitch_designs`), so the workflow and the scripts share one
naming.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from qdlib.io import Variable, build_dataset, read_image, read_yaml
from qdlib.layouts.arrays import array_design
from qdlib.layouts.gates import GateDesign, LateralGrid, subgrid_stride
from qdlib.layouts.gds import Layout, gds_design, read_layout
from qdlib.layouts.heterostructure import Heterostructure, StackGrid
from qdlib.layouts.image import image_design
from qdlib.layouts.pitches import PitchPlan
from qdlib.layouts.shapes import model_design, shapes_design


def lateral_grid(grid_cfg: dict[str, Any], refine: int = 1) -> LateralGrid:
    """Lateral grid from a ``grid`` config block, its spacing divided by ``refine`` (the
    Poisson grid of ``poisson.lateral_refine``: the same box, every ``refine``-th node one of
    the grid's)."""
    if isinstance(refine, bool) or int(refine) != refine or refine < 1:
        raise ValueError(f"refine must be an integer >= 1, got {refine!r}")
    return LateralGrid.from_size(
        float(grid_cfg["spacing_nm"]) / int(refine),
        grid_cfg["size_nm"],
        grid_cfg.get("centre_nm", (0.0, 0.0)),
    )


def read_design_files(spec: Mapping[str, Any], paths: Mapping[str, str]) -> dict[str, Any]:
    """The ``image``, ``legend`` and ``layout`` arguments of :func:`build_design` for a design of
    ``spec``'s kind, read from ``paths`` (keys ``image``, ``gds``, ``legend``: the workflow's
    inputs of that design); empty for kinds that need no file."""
    files: dict[str, Any] = {}
    if spec["kind"] == "image":
        files["image"] = read_image(paths["image"])
    if spec["kind"] == "gds":
        files["layout"] = read_layout(paths["gds"])
    if spec["kind"] in ("image", "gds"):
        files["legend"] = read_yaml(paths["legend"])
    return files


def build_design(
    spec: dict[str, Any],
    default_grid: dict[str, Any],
    *,
    image: np.ndarray | None = None,
    legend: dict[str, Any] | None = None,
    layout: Layout | None = None,
    refine: int = 1,
) -> GateDesign:
    """Gate design from one entry of the ``designs`` config block.

    ``image`` (RGB array) and ``legend`` (parsed YAML) are required for ``kind: image``,
    ``layout`` (:func:`qdlib.layouts.gds.read_layout`) and ``legend`` for ``kind: gds``; the caller
    reads them (no I/O here). ``refine > 1`` rasterises the gates on the Poisson grid
    (:func:`lateral_grid`).
    """
    grid = lateral_grid(spec.get("grid") or default_grid, refine)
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
    if kind == "array":
        return array_design(
            grid,
            shape=tuple(spec["shape"]),
            pitch_nm=float(spec["pitch_nm"]),
            pitch_y_nm=None if spec["pitch_y_nm"] is None else float(spec["pitch_y_nm"]),
            plunger_diameter_nm=float(spec["plunger_diameter_nm"]),
            barrier_width_nm=float(spec["barrier_width_nm"]),
            barrier_length_nm=float(spec["barrier_length_nm"]),
            screen_diameter_nm=(
                None if spec["screen_diameter_nm"] is None else float(spec["screen_diameter_nm"])
            ),
        )
    if kind == "shapes":
        return shapes_design(grid, spec["gates"], dot_centres_nm=spec.get("dot_centres_nm"))
    if kind == "image":
        if image is None or legend is None:
            raise ValueError("an image design needs the image array and its legend")
        return image_design(grid, image, legend)
    if kind == "gds":
        if layout is None or legend is None:
            raise ValueError("a gds design needs the layout and its legend")
        return gds_design(grid, layout, legend)
    raise ValueError(f"design kind {kind!r} is not model, array, shapes, image or gds")


def runs_window(spec: Mapping[str, Any]) -> bool:
    """Whether the two-dot window pipeline (training set, SVM, studies) applies to a design:
    its dots lie in a row along x, as the labels, the translation in pitch and the chains
    assume. Every kind does but a 2D array or a column of dots, which is only solved
    (design, unit potentials, its lattice table, studies on the lattice: :func:`on_lattice`)."""
    return spec["kind"] != "array" or int(spec["shape"][0]) == 1


EVALUATION_KEYS = ("tables", "lattice_table", "hubbard")
"""Keys of a design's entry that say what to compute on it, not what it is."""


def geometry_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A design's entry without :data:`EVALUATION_KEYS`: what its design record and unit
    potentials depend on (editing a table does not re-solve Poisson)."""
    return {k: v for k, v in spec.items() if k not in EVALUATION_KEYS}


def on_lattice(spec: Mapping[str, Any]) -> bool:
    """Whether a design's studies tune it on its lattice (every plunger and bond barrier, no
    SVM, :func:`qdlib.tuning.studies.tune_lattice`): the designs :func:`runs_window` leaves
    out."""
    return not runs_window(spec)


@dataclass(frozen=True, eq=False)
class DesignRecord:
    """What the workflow resolves about a design once (stored in ``design.nc``).

    Attributes
    ----------
    gates
        Every gate, in the design's order.
    window_gates
        The tuned gates, in the order of the optimiser's (and the SVM's) voltage vector.
    fixed_voltages_V
        Voltage of every gate outside the window (V).
    nominal_pitch_nm
        The pitch as drawn (nm): ``pitch_nm`` of a model design, else the distance of the
        first two dot centres (an array's first bond); NaN for a design with fewer than two
        dots.
    """

    gates: tuple[str, ...]
    window_gates: tuple[str, ...]
    fixed_voltages_V: Mapping[str, float]
    nominal_pitch_nm: float

    def voltages(self, window_V: Mapping[str, float]) -> dict[str, float]:
        """Every gate's voltage: the fixed ones, overridden by ``window_V`` (V)."""
        return {**self.fixed_voltages_V, **window_V}


def resolve_record(spec: Mapping[str, Any], design: GateDesign) -> DesignRecord:
    """The record of a built design (window and fixed voltages from :func:`window_spec`)."""
    window, fixed = window_spec(spec, list(design.names))
    centres = np.asarray(design.dot_centres_nm, dtype=float).reshape(-1, 2)
    if spec["kind"] == "model":
        pitch = float(spec["pitch_nm"])
    elif len(centres) >= 2:
        pitch = float(np.linalg.norm(centres[1] - centres[0]))
    else:
        pitch = float("nan")
    return DesignRecord(
        gates=tuple(design.names),
        window_gates=tuple(window),
        fixed_voltages_V=fixed,
        nominal_pitch_nm=pitch,
    )


def design_record(ds: xr.Dataset) -> DesignRecord:
    """The :class:`DesignRecord` stored in a ``design.nc`` Dataset."""
    fixed = ds["fixed_voltage"]
    return DesignRecord(
        gates=tuple(str(g) for g in ds["gate"].values),
        window_gates=tuple(str(g) for g in ds["window_gate"].values),
        fixed_voltages_V={
            str(g): float(v) for g, v in zip(fixed["gate"].values, fixed.values, strict=True)
            if not np.isnan(v)
        },
        nominal_pitch_nm=float(ds["nominal_pitch"]),
    )


_DESIGN_VARIABLES = {
    "window_gate": Variable(("window",), "1", "tuned gate, in the optimiser's order"),
    "fixed_voltage": Variable(("gate",), "V", "voltage of a gate outside the window (NaN: tuned)"),
    "nominal_pitch": Variable((), "nm", "dot pitch as drawn"),
    "coverage": Variable(
        ("gate", "y", "x"), "1", "fraction of each node's cell covered by the gate"
    ),
    "poisson_coverage": Variable(
        ("gate", "y_poisson", "x_poisson"), "1", "coverage on the finer Poisson grid"
    ),
    "y_poisson": Variable(("y_poisson",), "nm", "lateral position y of the Poisson grid"),
    "x_poisson": Variable(("x_poisson",), "nm", "lateral position x of the Poisson grid"),
    "role": Variable(("gate",), "1", "gate role"),
    "dot_centre_nm": Variable(("dot", "xy"), "nm", "nominal dot centre"),
    "eps_r": Variable(("z_mid",), "1", "relative permittivity of each vertical grid segment"),
    "layer_top_nm": Variable(("layer",), "nm", "depth of the top of the layer"),
    "layer_thickness_nm": Variable(("layer",), "nm", "layer thickness"),
    "layer_eps_r": Variable(("layer",), "1", "layer relative permittivity"),
    "gate": Variable(("gate",), "1", "gate name"),
    "y": Variable(("y",), "nm", "lateral position y"),
    "x": Variable(("x",), "nm", "lateral position x"),
    "z": Variable(("z",), "nm", "depth below the top of the stack"),
    "z_mid": Variable(("z_mid",), "nm", "depth of the vertical segment midpoints"),
    "dot": Variable(("dot",), "1", "dot index: along x, row by row in an array"),
    "xy": Variable(("xy",), "1", "component"),
    "window": Variable(("window",), "1", "position in the tuned window"),
    "layer": Variable(("layer",), "1", "layer name, top to bottom"),
}
"""The variables of :func:`design_dataset`; each named like its dimension is a coordinate."""


def design_dataset(
    design: GateDesign,
    stack: Heterostructure,
    stack_grid: StackGrid,
    record: DesignRecord,
    poisson_design: GateDesign | None = None,
) -> xr.Dataset:
    """Everything about a design as a Dataset (see the module docstring).

    ``poisson_design`` is the same design rasterised on a finer Poisson grid
    (:func:`build_design` with ``refine``); its grid must hold every node of ``design``'s.
    """
    layers = stack.layers
    fixed = [record.fixed_voltages_V.get(g, np.nan) for g in design.names]
    data = {
        "window_gate": np.array(record.window_gates, dtype=object),
        "fixed_voltage": np.array(fixed, dtype=float),
        "nominal_pitch": record.nominal_pitch_nm,
        "coverage": design.coverage,
        "role": np.array(design.roles, dtype=object),
        "dot_centre_nm": design.dot_centres_nm,
        "eps_r": stack_grid.eps_segment,
        "layer_top_nm": stack.interfaces_nm[:-1],
        "layer_thickness_nm": [la.thickness_nm for la in layers],
        "layer_eps_r": [la.eps_r for la in layers],
        "gate": list(design.names),
        "y": design.grid.y_nm,
        "x": design.grid.x_nm,
        "z": stack_grid.z_nm,
        "z_mid": 0.5 * (stack_grid.z_nm[1:] + stack_grid.z_nm[:-1]),
        "dot": np.arange(len(design.dot_centres_nm)),
        "xy": ["x", "y"],
        "window": np.arange(len(record.window_gates)),
        "layer": [la.name for la in layers],
    }
    if poisson_design is not None:
        if poisson_design.names != design.names:
            raise ValueError("the Poisson-grid design has other gates than the design")
        subgrid_stride(poisson_design.grid, design.grid)
        data |= {
            "poisson_coverage": poisson_design.coverage,
            "y_poisson": poisson_design.grid.y_nm,
            "x_poisson": poisson_design.grid.x_nm,
        }
    attrs = {
        "gate_layer": stack.gate_layer,
        "gate_k_top": int(stack_grid.gate_k[0]),
        "gate_k_bottom": int(stack_grid.gate_k[1]),
        "k_2deg": int(stack_grid.k_2deg),
        "two_deg_depth_nm": float(stack.two_deg_depth_nm),
    }
    return build_dataset(_DESIGN_VARIABLES, data, attrs=attrs)


def from_dataset(ds: xr.Dataset, *, poisson: bool = False) -> tuple[GateDesign, StackGrid]:
    """Rebuild the gate design and vertical grid stored by :func:`design_dataset`:
    rasterised on the design's lateral grid, or with ``poisson=True`` on the Poisson grid
    (the same unless ``poisson.lateral_refine > 1``)."""
    fine = poisson and "poisson_coverage" in ds
    x, y, coverage = (
        ("x_poisson", "y_poisson", "poisson_coverage") if fine else ("x", "y", "coverage")
    )
    grid = LateralGrid(x_nm=ds[x].values.astype(float), y_nm=ds[y].values.astype(float))
    design = GateDesign(
        names=tuple(str(g) for g in ds["gate"].values),
        roles=tuple(str(r) for r in ds["role"].values),
        coverage=ds[coverage].values,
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


def derived_designs(
    name: str, spec: Mapping[str, Any], bo: Mapping[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Extra model designs a base design's tables and studies need, by name.

    ``{name}-v{k}``: the geometry variants of ``tables.variants`` (k from 1);
    ``{name}-a{k}``: the design re-solved at ``tables.validation_pitches_nm[k]`` (k from 0),
    except at the nominal pitch, which is the design itself (:func:`validation_designs`);
    ``{name}-p{k}``: the knots of its pitch stack (:func:`pitch_designs`, with ``bo``).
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
    out = {variant: {**base, **change} for variant, change in variant_designs(name, spec).items()}
    for pitch, design in (validation_designs(name, spec) | pitch_designs(name, spec, bo)).items():
        if design != name:
            out[design] = {**base, "pitch_nm": pitch}
    return out


def pitch_designs(
    name: str, spec: Mapping[str, Any], bo: Mapping[str, Any] | None
) -> dict[float, str]:
    """Knot of the pitch stack (nm) -> the design solved with its gates re-placed there.

    ``{name}-p{k}`` for the ``k``-th knot of the run's :class:`~qdlib.layouts.pitches.PitchPlan`
    (:meth:`~qdlib.layouts.pitches.PitchPlan.knots`: over ``bo.pitch_bounds_nm``,
    ``bo.pitch_spacing_nm`` apart), ``name`` itself at the nominal pitch. Empty where no stack
    realises the pitch: no ``bo``, ``bo.pitch_method: translation``, a design that is not a
    model one (qdlib cannot re-place drawn gates), or a box that holds no pitch but the
    nominal.
    """
    if bo is None:
        return {}
    nominal = float(spec.get("pitch_nm", np.nan))
    knots = PitchPlan.from_config(bo).knots(spec["kind"], nominal)
    return {a: name if a == nominal else f"{name}-p{k}" for k, a in enumerate(knots)}


def variant_designs(name: str, spec: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``{name}-v{k}`` (k from 1) -> the changed geometry of ``tables.variants[k - 1]``."""
    variants = (spec.get("tables") or {}).get("variants") or []
    return {f"{name}-v{k}": dict(change) for k, change in enumerate(variants, start=1)}


def validation_designs(name: str, spec: Mapping[str, Any]) -> dict[float, str]:
    """Validation pitch (nm) -> the design solved with its gates re-placed there.

    ``{name}-a{k}`` for ``tables.validation_pitches_nm[k]``; ``name`` itself at the nominal
    pitch.
    """
    pitches = (spec.get("tables") or {}).get("validation_pitches_nm") or []
    return {
        float(a): name if float(a) == float(spec["pitch_nm"]) else f"{name}-a{k}"
        for k, a in enumerate(pitches)
    }


def chain_design(
    svm_spec: Mapping[str, Any], n_dots: int, pitch_nm: float | None = None
) -> dict[str, Any]:
    """The N-dot chain of a model design: its gate sizes with ``n_dots`` dots, every gate
    tuned, the gates placed at ``pitch_nm`` (None: the model design's drawn pitch)."""
    dropped = ("tables", "window_gates", "fixed_voltages_V")
    out = {k: v for k, v in svm_spec.items() if k not in dropped} | {"n_dots": int(n_dots)}
    if pitch_nm is not None:
        out["pitch_nm"] = float(pitch_nm)
    return out


def all_designs(config: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Every design with a Poisson solve, by name: the configured ones, their derived
    designs (:func:`derived_designs`) and one per chain (:func:`chain_design`).

    Raises ``ValueError`` for a chain named like a design or whose ``svm_design`` is not a
    model design of ``designs``.
    """
    designs = dict(config["designs"])
    out = dict(designs)
    for name, spec in designs.items():
        out.update(derived_designs(name, spec, config.get("bo")))
    for name, chain in config.get("chains", {}).items():
        if name in out:
            raise ValueError(f"chain {name!r} has the name of a design")
        base = designs.get(chain["svm_design"])
        if base is None or base["kind"] != "model":
            raise ValueError(
                f"at 'chains.{name}.svm_design': {chain['svm_design']!r} is not a model "
                "design of 'designs'"
            )
        out[name] = chain_design(base, chain["n_dots"], chain.get("pitch_nm"))
    return out
