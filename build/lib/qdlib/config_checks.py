"""Semantic checks of a schema-valid config: the rules that span keys, gate names or files.

The schema checks every key on its own. :func:`check` builds what the workflow will build from
the config -- the lateral grids, the layer stack and its vertical grid, every design's gates
(the image or GDSII layout and the legend of an image or gds design are read), the designs
derived for the tables, the chains' designs, the training-set shards and the BO search space --
with the workflow's own constructors, solving nothing, and turns each constructor's
``ValueError`` into an :class:`Issue` at the key that caused it. Only rules that no
constructor checks (a study naming a missing design, a fixed gate that is also in the window,
...) are written out here.

:func:`qdlib.config.validate` runs these checks after the schema, so ``qdlib validate``,
``qdlib tune`` and the Snakefile (before any job) refuse the same configs.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from qdlib import io
from qdlib.electrostatics.potential import voltage_vector
from qdlib.electrostatics.richardson import Patch
from qdlib.layouts import gds
from qdlib.layouts.arrays import array_bonds, tuned_gates
from qdlib.layouts.design import (
    build_design,
    chain_design,
    derived_designs,
    lateral_grid,
    on_lattice,
    pitch_designs,
    window_spec,
)
from qdlib.layouts.gates import Footprint, GateDesign, check_inside
from qdlib.layouts.heterostructure import Heterostructure, carrier_slab
from qdlib.layouts.image import image_design
from qdlib.states.trainset import sample_voltages, shard_rows
from qdlib.tables.lattice import swept_barriers
from qdlib.tuning.space import SearchSpace

T = TypeVar("T")

WINDOW_ROLES = ("barrier", "plunger", "barrier", "plunger", "barrier")
"""Roles of the two-dot window: the training set, the warm start and BO read it as B P B P B."""

_CHECKED_ERRORS = (ValueError, KeyError, FileNotFoundError)


@dataclass(frozen=True)
class Issue:
    """One semantic error: the dotted key path, what is wrong, and how to fix it."""

    path: str
    problem: str
    fix: str

    def __str__(self) -> str:
        return f"config error at '{self.path}': {self.problem}; fix: {self.fix}"


def check(config: Mapping[str, Any]) -> list[Issue]:
    """Every semantic issue of a schema-valid ``config`` (defaults filled in).

    Relative image, layout and legend paths are looked up in the working directory, then the
    project.
    """
    issues: list[Issue] = []
    _check_stack(config["heterostructure"], config["hubbard"], issues)
    grid_ok = _attempt(
        issues, "grid.size_nm", "make each size a whole multiple (>= 2) of grid.spacing_nm",
        lateral_grid, config["grid"],
    ) is not None
    bounds_ok = _check_trainset(config["trainset"], issues)
    pitch_ok = (
        _attempt(
            issues, "bo.pitch_bounds_nm",
            "give [low, high] with 0 < low <= high (low = high: a fixed pitch)",
            SearchSpace.box, ["G"], pitch_bounds_nm=config["bo"]["pitch_bounds_nm"],
        )
        is not None
    )
    box = (config["trainset"]["bounds_V"], config["bo"]["pitch_bounds_nm"])
    designs: dict[str, GateDesign] = {}
    for name, spec in config["designs"].items():
        if not (grid_ok or spec.get("grid")):
            continue  # its grid is reported above
        design = _check_design(name, spec, config, issues)
        if design is not None:
            designs[name] = design
            _check_window(name, spec, design, box if bounds_ok and pitch_ok else None, issues)
            _check_patch(name, design, config["poisson"], issues)
            if spec.get("lattice_table"):
                _check_lattice_table(f"designs.{name}.lattice_table", spec, design, issues)
    _check_derived(config, designs, config["bo"] if pitch_ok else None, issues)
    _check_studies(config, issues)
    _check_chains(config, designs, issues)
    return issues


# --------------------------------------------------------------------------- helpers


def _message(err: Exception) -> str:
    # str(KeyError) wraps the message in quotes.
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


def _attempt(
    issues: list[Issue], path: str, fix: str, build: Callable[..., T], *args: Any, **kwargs: Any
) -> T | None:
    """``build(*args, **kwargs)``, or ``None`` with its error recorded at ``path``."""
    try:
        return build(*args, **kwargs)
    except _CHECKED_ERRORS as err:
        issues.append(Issue(path, _message(err), fix))
        return None


def _named_key(message: str, base: str, keys: Mapping[str, str], default: str) -> str:
    """``base.key`` for the first ``keys`` pattern in a constructor's message, else ``default``.

    The constructors name the argument they refuse, so their message tells which key it was.
    """
    for key, pattern in keys.items():
        if re.search(pattern, message):
            return f"{base}.{key}"
    return f"{base}.{default}" if default else base


# --------------------------------------------------------------------------- global blocks


def _check_stack(
    cfg: Mapping[str, Any], hubbard: Mapping[str, Any], issues: list[Issue]
) -> None:
    """The layer stack and its vertical grid, as the design job builds them, and the
    carrier's slab below the 2DEG that the screened U of every card needs."""
    try:
        stack = Heterostructure.from_config(cfg).grid(float(cfg["dz_nm"]))
    except ValueError as err:
        message = str(err)
        path = _named_key(
            message,
            "heterostructure",
            {"gate_layer": r"gate_layer", "two_deg_depth_nm": r"two_deg_depth_nm|2DEG"},
            "layers",
        )
        fixes = {
            "heterostructure.gate_layer": "name one of the layers in gate_layer",
            "heterostructure.two_deg_depth_nm": (
                "put the 2DEG inside the stack, below the gate layer and on a grid node: a "
                "layer interface, or a depth that dz_nm divides within its layer"
            ),
            "heterostructure.layers": "give every layer a unique name",
        }
        issues.append(Issue(path, message, fixes[path]))
        return
    if float(hubbard["well_width_nm"]) > 0:
        _attempt(
            issues, "hubbard.well_width_nm",
            "keep the carrier's slab [2DEG, 2DEG + well_width_nm] inside the layer below the "
            "2DEG (a thinner well or a thicker layer)",
            carrier_slab, stack, float(hubbard["well_width_nm"]),
        )


def _check_trainset(cfg: Mapping[str, Any], issues: list[Issue]) -> bool:
    """Shards and voltage box of the training set; whether the box is valid."""
    _attempt(
        issues, "trainset.n_shards",
        f"use at most trainset.n_samples = {cfg['n_samples']} shards (no shard may be empty)",
        shard_rows, cfg["n_samples"], 0, cfg["n_shards"],
    )
    box = _attempt(
        issues, "trainset.bounds_V", "give [low, high] with low < high (V)",
        sample_voltages, 1, [cfg["bounds_V"]], seed=0,
    )
    return box is not None


# --------------------------------------------------------------------------- designs


def _check_design(
    name: str,
    spec: Mapping[str, Any],
    config: Mapping[str, Any],
    issues: list[Issue],
) -> GateDesign | None:
    """The design's gates, built as the design job builds them (nothing is solved)."""
    base = f"designs.{name}"
    grid_path = f"{base}.grid" if spec.get("grid") else "grid"
    grid_cfg = spec.get("grid") or config["grid"]
    if spec.get("grid") and _attempt(
        issues, f"{grid_path}.size_nm", "make each size a whole multiple (>= 2) of spacing_nm",
        lateral_grid, grid_cfg,
    ) is None:
        return None
    if spec["kind"] in FILE_DESIGNS:
        return _check_file_design(base, spec, grid_cfg, issues)
    try:
        design = build_design(spec, grid_cfg)
        if spec["kind"] == "shapes":
            check_inside(design.grid, [Footprint.of_shape(g) for g in spec["gates"]])
    except ValueError as err:
        issues.append(_design_issue(base, spec, grid_path, str(err)))
        return None
    return design


def _design_issue(base: str, spec: Mapping[str, Any], grid_path: str, message: str) -> Issue:
    """Key a model or shapes constructor error: the gate it names, else the design."""
    if spec["kind"] == "model":
        if re.search(r"beyond the grid", message):
            return Issue(
                f"{grid_path}.size_nm", message,
                "enlarge the grid (or shrink the model) so that every gate lies inside it",
            )
        path = _named_key(message, base, {"pitch_nm": r"pitch_nm"}, "")
        return Issue(path, message, "change the model's sizes so that its gates are separate")
    if spec["kind"] == "array":
        return _array_issue(base, grid_path, message)
    if re.search(r"dot_centres_nm|dot centres", message):
        return Issue(
            f"{base}.dot_centres_nm", message, "give one centre per plunger (or fewer), or none"
        )
    gates = [str(g["name"]) for g in spec["gates"]]
    named = re.match(r"gate '([^']+)'", message)
    if named and gates.count(named.group(1)) == 1:
        path = f"{base}.gates.{gates.index(named.group(1))}"
    else:
        path = f"{base}.gates"
    return Issue(path, message, "fix the shape so that every gate is a separate conductor")


def _array_issue(base: str, grid_path: str, message: str) -> Issue:
    """Key an array constructor error (:func:`qdlib.layouts.arrays.array_footprints`)."""
    if re.search(r"beyond the grid", message):
        where = "its grid.size_nm" if grid_path != "grid" else (
            "grid.size_nm (every design's), or give the design its own grid")
        return Issue(f"{grid_path}.size_nm", message,
                     f"enlarge {where} (or shrink the array) so that every gate lies inside")
    if re.search(r"at least two dots", message):
        return Issue(f"{base}.shape", message, "give [rows, cols] with two or more dots")
    if re.search(r"'S\d+_\d+'", message):
        return Issue(f"{base}.screen_diameter_nm", message,
                     "choose a smaller screen, clear of the plungers and bars, or null")
    if re.search(r"touch or overlap", message):
        return Issue(f"{base}.barrier_length_nm", message,
                     "keep barrier_length_nm + barrier_width_nm below the pitch, so that the "
                     "bars of neighbouring rows and columns stay apart")
    path = _named_key(message, base, {"pitch_y_nm": r"pitch_y_nm", "pitch_nm": r"pitch_nm"}, "")
    return Issue(path, message, "raise the pitch, or shrink plunger_diameter_nm or "
                 "barrier_width_nm, so that a gap is left between a plunger and its bars")


def _check_file_design(
    base: str,
    spec: Mapping[str, Any],
    grid_cfg: Mapping[str, Any],
    issues: list[Issue],
) -> GateDesign | None:
    """Find the design's files (image or layout, and legend), then build its gates
    (:func:`_image_gates`, :func:`_gds_gates`)."""
    from qdlib.config import resolve_path

    keys, build = FILE_DESIGNS[spec["kind"]]
    paths = []
    for key in keys:
        paths.append(
            _attempt(
                issues, f"{base}.{key}",
                "give a path relative to the working directory or the qdlib folder",
                resolve_path, spec[key],
            )
        )
    if None in paths:
        return None
    stamps = tuple(p.stat().st_mtime_ns for p in paths)
    grid_key = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in grid_cfg.items())
    result = build(*paths, stamps, grid_key)
    if isinstance(result, GateDesign):
        return result
    key, message, fix = result
    issues.append(Issue(f"{base}.{key}", message, fix))
    return None


def _read_legend(legend_path: Path, schema_path: Path) -> dict | tuple[str, str, str]:
    """The legend, checked against its schema, or ``("legend", message, fix)``."""
    from qdlib.config import ConfigError, validate_legend

    try:
        legend = io.read_yaml(legend_path)
        validate_legend(legend, source=legend_path, schema_path=schema_path)
    except ConfigError as err:
        # The legend's own schema error already says how to fix it.
        message, _, fix = str(err).rpartition("; fix: ")
        return ("legend", message, fix)
    except (ValueError, FileNotFoundError) as err:
        return ("legend", str(err), "fix the YAML")
    return legend


# Validation runs once per workflow or CLI call, but tests and the fuzzer run it hundreds of
# times on the same files: the image design is the slow part (~0.5 s), so keep the last few,
# keyed by path, modification time and grid.
@lru_cache(maxsize=8)
def _image_gates(
    image_path: Path, legend_path: Path, stamps: tuple[int, int], grid_key: tuple
) -> GateDesign | tuple[str, str, str]:
    """Read the legend (checking its schema) and image, and build the image design.

    Returns the design, or ``(key, message, fix)`` with the key under the design.
    """
    from qdlib.config import LEGEND_SCHEMA_PATH

    legend = _read_legend(legend_path, LEGEND_SCHEMA_PATH)
    if isinstance(legend, tuple):
        return legend
    try:
        image = io.read_image(image_path)
    except (ValueError, FileNotFoundError) as err:
        return ("image", str(err), "give an RGB PNG image")
    try:
        return image_design(lateral_grid(dict(grid_key)), image, legend)
    except ValueError as err:
        message = str(err)
        key = _named_key(message, "", {"image": r"^gate image", "legend": r"legend|dot centre"},
                         "image")
        return (key[1:], f"{legend_path.name}: {message}", "fix the image or its legend")


@lru_cache(maxsize=8)
def _gds_gates(
    gds_path: Path, legend_path: Path, stamps: tuple[int, int], grid_key: tuple
) -> GateDesign | tuple[str, str, str]:
    """Read the legend (checking its schema) and the GDSII layout, and build the gds design.

    Returns the design, or ``(key, message, fix)`` with the key under the design: ``gds`` for
    the layout, ``legend`` for the legend (:attr:`qdlib.layouts.gds.LayoutError.key`).
    """
    from qdlib.config import GDS_LEGEND_SCHEMA_PATH

    legend = _read_legend(legend_path, GDS_LEGEND_SCHEMA_PATH)
    if isinstance(legend, tuple):
        return legend
    try:
        return gds.gds_design(lateral_grid(dict(grid_key)), gds.read_layout(gds_path), legend)
    except gds.LayoutError as err:
        where = "" if err.key == "gds" else f"{legend_path.name}: "
        return (err.key, where + err.problem, err.fix)


FILE_DESIGNS: dict[str, tuple[tuple[str, str], Callable[..., Any]]] = {
    "image": (("image", "legend"), _image_gates),
    "gds": (("gds", "legend"), _gds_gates),
}
"""Design kinds read from files: their file keys (the drawing, then its legend) and builder."""


def _check_patch(
    name: str, design: GateDesign, poisson: Mapping[str, Any], issues: list[Issue]
) -> None:
    """The Richardson patch of ``poisson.richardson_margin_nm`` around the design's dots: a
    grid of 3 or more nodes a side, holding at least one gate."""
    margin = poisson["richardson_margin_nm"]
    if not poisson["richardson"] or margin is None:
        return
    path, fix = "poisson.richardson_margin_nm", (
        "raise it (it must reach the gates around the dots; null solves the whole box)")
    patch = _attempt(issues, path, "give the design dot centres, or set it to null",
                     Patch.around, design.dot_centres_nm, design.grid, float(margin))
    if patch is None:
        return
    iy, ix = patch.index(design.grid)
    if min(iy.size, ix.size) < 3:
        issues.append(Issue(path, f"the patch around the dots of design {name!r} holds "
                                  f"{ix.size} x {iy.size} nodes, fewer than 3 a side", fix))
    elif not np.any(design.coverage[:, iy][:, :, ix] >= 0.5):
        issues.append(Issue(path, f"no gate of design {name!r} lies in the patch x "
                                  f"{patch.x_nm}, y {patch.y_nm} nm", fix))


def _check_window(
    name: str,
    spec: Mapping[str, Any],
    design: GateDesign,
    box: tuple[Any, Any] | None,
    issues: list[Issue],
) -> None:
    """Window gates, fixed voltages, dot count and tables against the design's gate list.

    ``box`` is ``(trainset.bounds_V, bo.pitch_bounds_nm)`` when both are valid.
    """
    base = f"designs.{name}"
    names = list(design.names)
    window_fix = "list five gates of the design, roles B P B P B, in window_gates"
    window_only = {"window_gates": spec.get("window_gates")}
    window = _attempt(issues, f"{base}.window_gates", window_fix, window_spec, window_only, names)
    if window is None:
        return
    window = window[0]
    fixed = _attempt(
        issues, f"{base}.fixed_voltages_V", "name only gates of the design",
        window_spec, spec, names,
    )
    roles = tuple(design.roles[names.index(g)] for g in window)
    if roles != WINDOW_ROLES:
        issues.append(
            Issue(f"{base}.window_gates", f"the window {window} has roles {list(roles)}, "
                  f"not {list(WINDOW_ROLES)}", window_fix)
        )
    both = sorted(set(window) & set(spec.get("fixed_voltages_V") or {}))
    if both:
        issues.append(
            Issue(f"{base}.fixed_voltages_V", f"gates {both} are in the window, which BO and "
                  "the training set vary", "remove them from fixed_voltages_V")
        )
    if box is not None:
        _attempt(
            issues, f"{base}.window_gates", window_fix,
            SearchSpace.box, window, voltage_bounds_V=box[0], pitch_bounds_nm=box[1],
        )
    if len(design.dot_centres_nm) < 2:
        issues.append(
            Issue(
                f"{base}.legend" if spec["kind"] in FILE_DESIGNS else f"{base}.dot_centres_nm",
                f"the design has {len(design.dot_centres_nm)} dot centre(s); the two-dot "
                "window needs 2", "give (at least) two dot centres, one per window plunger",
            )
        )
    if spec.get("tables") and fixed is not None:
        _check_tables(f"{base}.tables", spec["tables"], names, fixed[1], issues)


def _check_lattice_table(
    base: str, spec: Mapping[str, Any], design: GateDesign, issues: list[Issue]
) -> None:
    """Gate names of an array's lattice table: a voltage for every gate, barriers swept."""
    table, names = spec["lattice_table"], list(design.names)
    _attempt(
        issues, f"{base}.voltages_V", "give a voltage to every gate of the array, and only to "
        "its gates", voltage_vector, names, table["voltages_V"],
    )
    swept = swept_barriers(spec)
    unknown = sorted(set(swept) - set(names))
    not_bars = [g for g in swept if g in names and design.roles[names.index(g)] != "barrier"]
    if unknown or not_bars:
        problem = (f"no gate named {unknown}; gates are {names}" if unknown
                   else f"gates {not_bars} are not barriers")
        issues.append(
            Issue(f"{base}.barrier_gates", problem,
                  "name barrier gates of the array, or null for every bond's barrier")
        )


def _check_tables(
    base: str,
    tables: Mapping[str, Any],
    names: list[str],
    fixed: Mapping[str, float],
    issues: list[Issue],
) -> None:
    """Gate names and sizes of a design's Hubbard tables."""
    # The table jobs hold the gates outside the window at their fixed voltages.
    _attempt(
        issues, f"{base}.voltages_V", "give a voltage to every window gate and only to gates "
        "of the design", voltage_vector, names, {**fixed, **tables["voltages_V"]},
    )
    if not (tables["barrier_V"] or tables["convergence_barrier_V"]):
        return
    if tables["barrier_gate"] not in names:
        issues.append(
            Issue(f"{base}.barrier_gate", f"no gate named {tables['barrier_gate']!r}; gates "
                  f"are {names}", "name a gate of the design")
        )
    if tables["barrier_V"] and not tables["barrier_pitches_nm"]:
        issues.append(
            Issue(f"{base}.barrier_pitches_nm", "the barrier table (barrier_V) needs pitches",
                  "list pitches (nm), or leave barrier_V empty to skip the table")
        )


def _check_derived(
    config: Mapping[str, Any],
    designs: Mapping[str, GateDesign],
    bo: Mapping[str, Any] | None,
    issues: list[Issue],
) -> None:
    """The geometry variants and re-spaced copies the tables and pitch stacks of the built
    designs re-solve (``bo``: ``None`` when its pitch bounds are reported already)."""
    for name in designs:
        spec = config["designs"][name]
        base = f"designs.{name}"
        derived = _attempt(
            issues, f"{base}.tables", "remove variants and validation_pitches_nm, or use a "
            "model design", derived_designs, name, spec, bo,
        )
        if bo is not None:
            _check_stack_pitches(name, spec, bo, issues)
        for derived_name, derived_spec in (derived or {}).items():
            kind, k = derived_name[len(name) + 1], int(derived_name[len(name) + 2 :])
            path = {
                "v": f"{base}.tables.variants.{k - 1}",
                "a": f"{base}.tables.validation_pitches_nm.{k}",
                "p": "bo.pitch_bounds_nm",
            }[kind]
            if derived_name in config["designs"]:
                issues.append(
                    Issue(f"designs.{derived_name}", f"the name is taken by the design {path} "
                          "derives for the tables", "rename the design")
                )
            _attempt(
                issues, path, "choose sizes whose gates stay separate and inside the grid",
                build_design, derived_spec, config["grid"],
            )


def _check_stack_pitches(
    name: str, spec: Mapping[str, Any], bo: Mapping[str, Any], issues: list[Issue]
) -> None:
    """With gates re-placed at the pitch, a model design's table pitches lie within its stack
    (there is no extrapolation), and its validation pitches between knots (a knot is its own
    solve: nothing would be validated)."""
    try:
        knots = sorted(pitch_designs(name, spec, bo))
    except ValueError:
        return  # the bounds are reported with bo.pitch_bounds_nm
    if not knots:
        return
    tables = spec.get("tables") or {}
    base = f"designs.{name}.tables"
    for key in ("pitches_nm", "barrier_pitches_nm", "validation_pitches_nm"):
        for k, a in enumerate(tables.get(key) or []):
            if not knots[0] <= float(a) <= knots[-1]:
                issues.append(
                    Issue(f"{base}.{key}.{k}", f"pitch {a} nm lies outside the pitches solved "
                          f"with re-placed gates, [{knots[0]:g}, {knots[-1]:g}] nm "
                          "(bo.pitch_bounds_nm)", "choose a pitch within bo.pitch_bounds_nm, "
                          "or widen them")
                )
            elif key == "validation_pitches_nm" and float(a) in knots:
                issues.append(
                    Issue(f"{base}.{key}.{k}", f"pitch {a} nm is a solved pitch of the stack "
                          f"({', '.join(f'{p:g}' for p in knots)} nm), where the spline is the "
                          "solve itself", "choose validation pitches between the solved ones")
                )


# --------------------------------------------------------------------------- BO


def _check_startup(path: str, n_trials: int, what: str, config: Mapping[str, Any],
                   issues: list[Issue]) -> None:
    """Trials (``what`` = ``n_trials``) must leave the model-based sampler some to run."""
    n_startup = config["bo"]["n_startup_trials"]
    if n_startup > n_trials:
        issues.append(
            Issue(path, f"{what} = {n_trials} trials is fewer than bo.n_startup_trials = "
                  f"{n_startup}: the model-based sampler would never run",
                  "raise the trials above bo.n_startup_trials, or lower the latter")
        )


def _check_studies(config: Mapping[str, Any], issues: list[Issue]) -> None:
    """Each study's design, its trials against the start-up (also bo.n_trials'), and its
    targets against the loss and the plunger correction."""
    cfg = config["bo"]
    _check_startup("bo.n_startup_trials", cfg["n_trials"], "bo.n_trials", config, issues)
    for name, study in cfg["studies"].items():
        base = f"bo.studies.{name}"
        if study["design"] not in config["designs"]:
            issues.append(
                Issue(f"{base}.design", f"no design named {study['design']!r}; designs are "
                      f"{list(config['designs'])}", "name a design of 'designs'")
            )
        elif on_lattice(config["designs"][study["design"]]):
            _check_lattice_study(base, study, config, issues)
        if study["sampler"] != "random" and study["n_trials"] is not None:
            _check_startup(f"{base}.n_trials", study["n_trials"], f"{base}.n_trials", config,
                           issues)
        if study["U_tolerance"] is not None and study["U_target_meV"] is None:
            issues.append(
                Issue(f"{base}.U_tolerance", "a U tolerance without a U target",
                      "give U_target_meV too, or drop U_tolerance")
            )
        if study["U_tolerance"] is not None and cfg["loss"] == "paper":
            issues.append(
                Issue(f"{base}.U_tolerance", "bo.loss 'paper' has no U term to reach it",
                      "use bo.loss: hubbard, or drop U_tolerance")
            )
        if study["target_model"] == "effective" and config["manybody"] is None:
            issues.append(
                Issue(f"{base}.target_model", "targets on the effective model need the "
                      "many-body certificate, and manybody is null",
                      "set the manybody block (or {} for its defaults), or target_model: card")
            )
        _check_detuning(base, study, config, issues)


def _check_lattice_study(
    base: str, study: Mapping[str, Any], config: Mapping[str, Any], issues: list[Issue]
) -> None:
    """A study of a 2D array (or a column) starts from its lattice table and scores every
    bond (:func:`qdlib.tuning.studies.tune_lattice`)."""
    design = study["design"]
    spec = config["designs"][design]
    table = spec.get("lattice_table")
    if study["target_model"] == "effective":
        # Imported here: the certificate loads pyscf, which other configs' checks need not.
        from qdlib.hubbard.certificate import MAX_SITES

        n_dots = int(np.prod(spec["shape"]))
        if n_dots > MAX_SITES:
            issues.append(
                Issue(f"{base}.target_model", f"design {design!r} has {n_dots} dots; the "
                      f"many-body certificate covers arrays of up to {MAX_SITES}",
                      "use target_model: card")
            )
    if not table:
        issues.append(
            Issue(f"{base}.design", f"design {design!r} is a 2D array (or a column), tuned on "
                  "its lattice from the valid rows of its lattice table, and has none",
                  f"give designs.{design} a lattice_table whose barrier sweep holds a valid "
                  "model near the target")
        )
    else:
        at = f"designs.{design}.lattice_table"
        bonds = {bond.barrier for bond in array_bonds(spec["shape"])}
        others = sorted(set(table.get("barrier_gates") or ()) - bonds)
        if others:
            issues.append(
                Issue(f"{at}.barrier_gates", f"{others} are no bond barriers, fixed in study "
                      f"{base}: its start points would not be the table's rows",
                      f"sweep bond barriers only ({sorted(bonds)}), or null for all")
            )
        low, high = config["trainset"]["bounds_V"]
        tuned = set(tuned_gates(spec["shape"]))
        outside = [v for v in table["barrier_V"] if not low <= v <= high] + [
            f"{g}: {v}" for g, v in table["voltages_V"].items()
            if g in tuned and not low <= v <= high]
        if outside:
            issues.append(
                Issue(at, f"{outside} V lie outside the study's voltage box [{low}, {high}] V "
                      f"(trainset.bounds_V), which its start points must lie in",
                      "keep the tuned gates' voltages in the box, or widen trainset.bounds_V")
            )
    if config["bo"]["warm_start_trials"] < 1:
        issues.append(
            Issue("bo.warm_start_trials", f"0 start points for {base}: an array's study "
                  "starts from its lattice table's rows (without an SVM, uniform draws hold "
                  "no valid model)", "set bo.warm_start_trials >= 1")
        )
    if config["bo"]["equalise_tol_meV"] is None:
        issues.append(
            Issue("bo.equalise_tol_meV", f"{base} tunes an array, whose on-site energies "
                  "are equalised in every trial", "set bo.equalise_tol_meV (e.g. 0.001)")
        )
    if config["bo"]["loss"] == "paper":
        issues.append(
            Issue(f"{base}.design", "bo.loss 'paper' scores one bond; a study of an array "
                  "scores every bond of its lattice", "use bo.loss: hubbard")
        )


def _check_detuning(
    base: str, entry: Mapping[str, Any], config: Mapping[str, Any], issues: list[Issue]
) -> None:
    """A study's or chain's detuning target must lie above where the plunger correction
    stops."""
    detuning, equalise = entry["detuning_tolerance_meV"], config["bo"]["equalise_tol_meV"]
    if detuning is not None and equalise is not None and equalise >= detuning:
        issues.append(
            Issue(f"{base}.detuning_tolerance_meV", f"{detuning} meV is not above "
                  f"bo.equalise_tol_meV = {equalise} meV, the detuning the plunger "
                  "correction stops at", "lower bo.equalise_tol_meV below it")
        )


def _check_chains(
    config: Mapping[str, Any], designs: Mapping[str, GateDesign], issues: list[Issue]
) -> None:
    """Chain names, their SVM design and the N-dot model design each chain solves."""
    taken = set(config["designs"])
    for name, spec in config["designs"].items():
        try:
            taken |= set(derived_designs(name, spec, config["bo"]))
        except ValueError:
            pass  # reported by _check_derived
    for name, chain in config["chains"].items():
        base = f"chains.{name}"
        _check_detuning(base, chain, config, issues)
        if name in taken:
            issues.append(
                Issue(base, f"a design is named {name!r} too; both would write results/{name}/",
                      "rename the chain")
            )
        svm_spec = config["designs"].get(chain["svm_design"])
        if svm_spec is None or svm_spec["kind"] != "model":
            models = [n for n, s in config["designs"].items() if s["kind"] == "model"]
            issues.append(
                Issue(f"{base}.svm_design", f"{chain['svm_design']!r} is not a model design; "
                      f"model designs are {models}", "name a model design of 'designs'")
            )
        elif chain["svm_design"] in designs:
            try:
                build_design(chain_design(svm_spec, chain["n_dots"], chain["pitch_nm"]),
                             config["grid"])
            except _CHECKED_ERRORS as err:
                message = _message(err)
                if re.search(r"pitch_nm", message) and chain["pitch_nm"] is not None:
                    issues.append(Issue(f"{base}.pitch_nm", message,
                                        "choose a pitch that leaves gaps between the gates"))
                else:
                    issues.append(Issue(f"{base}.n_dots", message, "choose fewer dots (or a "
                                        "smaller pitch_nm), or enlarge the grid"))
        _check_startup(f"{base}.n_trials", chain["n_trials"], f"{base}.n_trials (per step)",
                       config, issues)
        if chain["polish_trials"] and config["bo"]["refine"] is None:
            issues.append(
                Issue(f"{base}.polish_trials", "the polish is a Newton refinement and "
                      "bo.refine is null", "set polish_trials: 0, or enable bo.refine")
            )

