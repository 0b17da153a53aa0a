"""Semantic config checks: every broken config of issue 13, and the ones found since.

Each case is a shipped config with one change; the error must name the exact key path (and
say how to fix it). The CLI and ``snakemake -n`` are run on a few of them: both refuse, naming
the same key, and Snakemake runs no job.
"""

from __future__ import annotations

import copy
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from sklearn.exceptions import NotFittedError

from qdlib.cli import main
from qdlib.config import PROJECT_ROOT, ConfigError, load, overlay, run_studies, validate
from qdlib.io import read_yaml
from qdlib.states.svm import VoltageFilter

TEST = read_yaml(PROJECT_ROOT / "config" / "test.yaml")
LEGEND = PROJECT_ROOT / "config" / "designs" / "experimental.yaml"
IMAGE = PROJECT_ROOT / "config" / "designs" / "experimental.png"


def _rect(name: str, x0: float, x1: float, y: float = 60.0) -> dict[str, Any]:
    return {"name": name, "role": "barrier", "shape": "rectangle", "x_nm": [x0, x1],
            "y_nm": [-y, y]}


def _disc(name: str, x: float, d: float = 70.0) -> dict[str, Any]:
    return {"name": name, "role": "plunger", "shape": "disc", "centre_nm": [x, 0.0],
            "diameter_nm": d}


# The model design of test.yaml drawn as shapes.
SHAPES = {
    "kind": "shapes",
    "gates": [
        _rect("B0", -112.5, -97.5), _disc("P0", -52.5), _rect("B1", -7.5, 7.5),
        _disc("P1", 52.5), _rect("B2", 97.5, 112.5),
    ],
}


def _set(path: str, value: Any) -> Callable[[dict], None]:
    """An edit setting the dotted ``path`` (created if missing) to ``value``."""

    def edit(config: dict) -> None:
        *parents, last = path.split(".")
        node = config
        for key in parents:
            node = node.setdefault(key, {})
        node[last] = copy.deepcopy(value)

    return edit


def _shapes(edit: Callable[[dict], None]) -> Callable[[dict], None]:
    """Add the shapes design ``s`` to the config, then apply ``edit`` to it."""

    def apply(config: dict) -> None:
        config["designs"]["s"] = copy.deepcopy(SHAPES)
        edit(config["designs"]["s"])

    return apply


def _legend(tmp: Path, edit: Callable[[dict], None]) -> Callable[[dict], None]:
    """Point the experimental design at an edited copy of its legend (in ``tmp``)."""

    def apply(config: dict) -> None:
        legend = read_yaml(LEGEND)
        edit(legend)
        path = tmp / "legend.yaml"
        path.write_text(yaml.safe_dump(legend))
        config["designs"]["experimental"] |= {"legend": str(path), "image": str(IMAGE)}

    return apply


def _gate(index: int, **changes: Any) -> Callable[[dict], None]:
    def edit(spec: dict) -> None:
        spec["gates"][index] |= changes

    return edit


def _errors(edit: Callable[[dict], None], base: dict = TEST) -> str:
    config = copy.deepcopy(base)
    edit(config)
    with pytest.raises(ConfigError) as info:
        validate(config)
    return str(info.value)


def _named(message: str, key: str) -> bool:
    return f"config error at '{key}'" in message


# Issue 13: (case, edit, key named). Legend edits need a folder, so they are built per test.
CASES = [
    # passed both checkers, failed in a job
    ("swapped voltage bounds", _set("trainset.bounds_V", [2, -2]), "trainset.bounds_V"),
    ("empty voltage box", _set("trainset.bounds_V", [1, 1]), "trainset.bounds_V"),
    ("swapped pitch bounds", _set("bo.pitch_bounds_nm", [115, 95]), "bo.pitch_bounds_nm"),
    (
        "unknown window gate",
        _set("designs.model.window_gates", ["B0", "P0", "B1", "P1", "X9"]),
        "designs.model.window_gates",
    ),
    (
        "unknown fixed gate",
        _set("designs.experimental.fixed_voltages_V", {"X9": 1.0}),
        "designs.experimental.fixed_voltages_V",
    ),
    ("one-dot model", _set("designs.model.n_dots", 1), "designs.model.n_dots"),
    ("grid not a multiple of h", _set("grid.size_nm", [405.0, 300.0]), "grid.size_nm"),
    ("gate_layer not a layer", _set("heterostructure.gate_layer", "metal"),
     "heterostructure.gate_layer"),
    ("2DEG off the nodes", _set("heterostructure.two_deg_depth_nm", 72.5),
     "heterostructure.two_deg_depth_nm"),
    ("carrier slab below the box", _set("hubbard.well_width_nm", 500.0),
     "hubbard.well_width_nm"),
    # accepted silently
    ("tolerance above 1", _set("bo.tolerance", 1.5), "bo.tolerance"),
    ("more shards than samples", _set("trainset.n_shards", 4000), "trainset.n_shards"),
    ("more start-up trials than trials", _set("bo.n_startup_trials", 20), "bo.n_startup_trials"),
    (
        "self-intersecting polygon",
        _shapes(_gate(2, shape="polygon", vertices_nm=[[-7, -60], [7, 60], [7, -60], [-7, 60]])),
        "designs.s.gates.2",
    ),
    ("gates touching at an edge", _shapes(_gate(2, x_nm=[-17.5, 7.5])), "designs.s.gates"),
    ("gate partly off the grid", _shapes(_gate(4, x_nm=[97.5, 212.5])), "designs.s.gates.4"),
    (
        "more dot centres than plungers",
        _shapes(_set("dot_centres_nm", [[-52.5, 0], [0, 0], [52.5, 0]])),
        "designs.s.dot_centres_nm",
    ),
    ("negative disc diameter", _shapes(_gate(1, diameter_nm=-70.0)),
     "designs.s.gates.1.diameter_nm"),
    # the two checkers disagreed
    ("study naming a missing design", _set("bo.studies.tiny.design", "nope"),
     "bo.studies.tiny.design"),
    ("chain on an image design", _set("chains.chain3.svm_design", "experimental"),
     "chains.chain3.svm_design"),
    # found since
    ("repeated study seed", _set("bo.studies.tiny.seeds", [0, 0]), "bo.studies.tiny.seeds"),
    ("repeated window gate", _set("designs.model.window_gates", ["B0", "P0", "B0", "P1", "B2"]),
     "designs.model.window_gates"),
    ("window roles not B P B P B",
     _set("designs.model.window_gates", ["P0", "B0", "B1", "P1", "B2"]),
     "designs.model.window_gates"),
    ("fixed gate in the window", _set("designs.experimental.fixed_voltages_V", {"B0": -1.0}),
     "designs.experimental.fixed_voltages_V"),
    ("table voltage of an unknown gate",
     _set("designs.model.tables.voltages_V", {"B0": -2, "P0": 1, "B1": 0.7, "P1": 1, "X9": 0}),
     "designs.model.tables.voltages_V"),
    ("unknown barrier gate", _set("designs.model.tables.barrier_gate", "B7"),
     "designs.model.tables.barrier_gate"),
    ("barrier table without pitches", _set("designs.model.tables.barrier_pitches_nm", []),
     "designs.model.tables.barrier_pitches_nm"),
    ("variant whose gates touch", _set("designs.model.tables.variants", [
        {"plunger_diameter_nm": 100.0}]), "designs.model.tables.variants.0"),
    ("validation pitch whose gates touch",
     _set("designs.model.tables.validation_pitches_nm", [60.0]),
     "designs.model.tables.validation_pitches_nm.0"),
    ("table pitch beyond the pitch stack",
     _set("designs.model.tables.pitches_nm", [95.0, 105.0, 125.0]),
     "designs.model.tables.pitches_nm.2"),
    ("validation pitch on a solved pitch",
     _set("designs.model.tables.validation_pitches_nm", [100.0, 115.0]),
     "designs.model.tables.validation_pitches_nm.1"),
    ("variants of an image design", _set("designs.experimental.tables.variants", [
        {"plunger_diameter_nm": 60.0}]), "designs.experimental.tables"),
    ("model gates touching", _set("designs.model.pitch_nm", 80.0), "designs.model.pitch_nm"),
    ("design grid not a multiple of h",
     _set("designs.model.grid", {"spacing_nm": 10.0, "size_nm": [405.0, 300.0]}),
     "designs.model.grid.size_nm"),
    ("chain too long for the grid", _set("chains.chain3.n_dots", 4), "chains.chain3.n_dots"),
    ("chain pitch too wide for the grid", _set("chains.chain3.pitch_nm", 140.0),
     "chains.chain3.n_dots"),
    ("chain gates touching at its pitch", _set("chains.chain3.pitch_nm", 80.0),
     "chains.chain3.pitch_nm"),
    ("chain named like a design", _set("chains.model", TEST["chains"]["chain3"]),
     "chains.model"),
    ("chain tolerance of 1", _set("chains.chain3.tolerance", 1.0), "chains.chain3.tolerance"),
    ("chain steps below the start-up", _set("bo.n_startup_trials", 9), "chains.chain3.n_trials"),
    ("chain polish without Newton", _set("bo.refine", None), "chains.chain3.polish_trials"),
    ("study trials below the start-up", _set("bo.n_startup_trials", 11),
     "bo.studies.tiny.n_trials"),
    ("missing image", _set("designs.experimental.image", "nope.png"),
     "designs.experimental.image"),
    ("image smaller than the grid", _set("grid.size_nm", [800.0, 300.0]),
     "designs.experimental.image"),
    ("derived design name taken", _set("designs.model-v1", {"kind": "model"}),
     "designs.model-v1"),
    # targets on the whole model (issue 11)
    ("U tolerance without a U target", _set("bo.studies.tiny.U_tolerance", 0.02),
     "bo.studies.tiny.U_tolerance"),
    ("detuning target below the plunger correction",
     _set("bo.studies.tiny.detuning_tolerance_meV", 0.0005),
     "bo.studies.tiny.detuning_tolerance_meV"),
    ("study tolerance of 1", _set("bo.studies.tiny.tolerance", 1.0), "bo.studies.tiny.tolerance"),
    (
        "Richardson patch holding no gate",
        lambda config: (_shapes(_set("dot_centres_nm", [[-52.5, 130.0], [52.5, 130.0]]))(config),
                        _set("poisson.richardson_margin_nm", 10.0)(config)),
        "poisson.richardson_margin_nm",
    ),
]


@pytest.mark.parametrize(("edit", "key"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_config_names_the_key_and_the_fix(edit, key):
    message = _errors(edit)
    assert _named(message, key), message
    line = next(m for m in message.splitlines() if _named(m, key))
    assert "; fix: " in line


@pytest.mark.parametrize(
    ("change", "word"),
    [
        (lambda legend: legend.update(dot_centre_nm=legend.pop("dot_centres_nm")),
         "dot_centre_nm"),
        (lambda legend: legend.update(pixel_size_nm="2nm"), "pixel_size_nm"),
        (lambda legend: legend["gates"]["P0"].update(colour="red"), "gates.P0.colour"),
        (lambda legend: legend["gates"]["P0"].update(role="drain"), "gates.P0.role"),
        (lambda legend: legend.update(mode="threshold"), "seed_px"),
        (lambda legend: legend.update(dot_centres_nm=[[0, 0], [1, 0], [2, 0]]), "3 dot centres"),
    ],
    ids=["legend typo", "pixel size with a unit", "bad colour", "bad role",
         "threshold without seeds", "more centres than plungers"],
)
def test_bad_legend_names_the_legend_and_its_key(tmp_path, change, word):
    message = _errors(_legend(tmp_path, change))
    assert _named(message, "designs.experimental.legend"), message
    assert word in message and "legend.yaml" in message


def test_every_error_is_reported_at_once():
    def two(config: dict) -> None:
        _set("trainset.bounds_V", [2, -2])(config)
        _set("bo.studies.tiny.design", "nope")(config)

    message = _errors(two)
    assert _named(message, "trainset.bounds_V") and _named(message, "bo.studies.tiny.design")


def test_default_config_passes_and_its_startup_rule_holds():
    config = load(PROJECT_ROOT / "config" / "config.yaml")
    assert config["bo"]["n_startup_trials"] <= config["bo"]["n_trials"]
    message = _errors(_set("bo.n_startup_trials", 500), base=read_yaml(
        PROJECT_ROOT / "config" / "config.yaml"))
    assert message.count("config error at 'bo.n_startup_trials'") == 1
    assert _named(message, "bo.studies.experimental.n_trials")


# ------------------------------------------------------------------ YAML and the CLI


def test_repeated_key_names_the_key_and_file(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("seed: 1\ntrainset:\n  n_samples: 100\n  n_samples: 200\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml.*\n.*\n.*found the key 'n_samples' twice"):
        load(path)


def test_empty_file_is_an_error(tmp_path, capsys):
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing yet\n")
    with pytest.raises(ConfigError, match=r"empty\.yaml is empty"):
        load(path)
    assert main(["validate", str(path)]) == 2
    assert "is empty" in capsys.readouterr().err


def test_exponent_without_a_point_is_a_float(tmp_path):
    path = tmp_path / "rtol.yaml"
    path.write_text("poisson: {rtol: 1e-6}\n")
    assert load(path)["poisson"]["rtol"] == 1e-6
    message = _errors(_set("poisson.rtol", "1e-6"))
    assert _named(message, "poisson.rtol") and "no quotes" in message


@pytest.mark.workflow
def test_snakemake_reads_an_exponent_without_a_point_as_qdlib_does(tmp_path):
    """Snakemake's own YAML 1.1 loader takes 1e-6 for a string; the Snakefile rereads the file
    with qdlib's reader, so both tools accept it (and use the float)."""
    path = tmp_path / "config.yaml"
    path.write_text("poisson: {rtol: 1e-6}\nbo: {n_trials: 50}\n")
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    run = subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "--cores", "1", "--snakefile",
         str(PROJECT_ROOT / "Snakefile"), "--directory", str(tmp_path), "--configfile",
         str(path), "--config", "seed=4"],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert main(["validate", str(path)]) == 0


def test_predict_before_fit_says_fit_first():
    for method in (VoltageFilter().predict, VoltageFilter().decision_function):
        with pytest.raises(NotFittedError, match="not fitted yet"):
            method(np.zeros((2, 5)))


# ------------------------------------------------------------------ both checkers agree


def run_snakemake(config: dict, folder: Path) -> subprocess.CompletedProcess:
    """``snakemake -n`` of the worktree's Snakefile on ``config``, run in ``folder``."""
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "--cores", "1",
         "--snakefile", str(PROJECT_ROOT / "Snakefile"), "--directory", str(folder),
         "--configfile", str(path)],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )


AGREE = {
    "unknown window gate": CASES[3],
    "swapped pitch bounds": CASES[2],
    "gate partly off the grid": CASES[14],
    "study naming a missing design": CASES[17],
}


@pytest.mark.workflow
@pytest.mark.parametrize("case", AGREE.values(), ids=list(AGREE))
def test_cli_and_snakemake_refuse_the_same_key(case, tmp_path, capsys):
    _, edit, key = case
    config = copy.deepcopy(TEST)
    edit(config)
    (tmp_path / "cli.yaml").write_text(yaml.safe_dump(config))
    assert main(["validate", str(tmp_path / "cli.yaml")]) == 2
    assert _named(capsys.readouterr().err, key)
    run = run_snakemake(config, tmp_path)
    assert run.returncode != 0
    assert re.search(re.escape(f"config error at '{key}'"), run.stdout + run.stderr), run.stderr
    assert not (tmp_path / "results").exists()


# ------------------------------------------------------------------ partial configs, run folders


def test_overlay_merges_settings_and_replaces_named_maps():
    base = {"bo": {"n_trials": 200, "tolerance": 0.01, "studies": {"a": {"x": 1}}},
            "designs": {"model": {"kind": "model"}}, "grid": {"size_nm": [1, 2]}}
    user = {"bo": {"n_trials": 5, "studies": {"b": {"x": 2}}}, "grid": {"size_nm": [3]}}
    merged = overlay(base, user)
    assert merged["bo"] == {"n_trials": 5, "tolerance": 0.01, "studies": {"b": {"x": 2}}}
    assert merged["designs"] == {"model": {"kind": "model"}}  # not given: the default's
    assert merged["grid"]["size_nm"] == [3]  # lists replace
    assert base["bo"]["studies"] == {"a": {"x": 1}}  # inputs untouched


def test_a_partial_config_is_the_default_run_changed_there(tmp_path):
    path = tmp_path / "seed.yaml"
    path.write_text("seed: 3\nbo: {n_trials: 50}\n")
    config = load(path)
    default = load()
    assert config["seed"] == 3 and config["bo"]["n_trials"] == 50
    assert config["bo"]["tolerance"] == default["bo"]["tolerance"]
    for key in ("designs", "chains"):
        assert config[key] == default[key]
    assert config["bo"]["studies"] == default["bo"]["studies"]


def test_a_config_giving_designs_and_studies_inherits_none_of_the_defaults():
    config = load(PROJECT_ROOT / "config" / "test.yaml")
    assert list(config["bo"]["studies"]) == ["tiny", "tinyRandom", "plaq"]
    assert list(config["designs"]) == ["model", "plaquette", "experimental"]
    assert list(config["chains"]) == ["chain3"]


@pytest.mark.workflow
def test_snakemake_plans_the_default_run_for_a_partial_config_in_its_own_folder(tmp_path):
    run = run_snakemake({"seed": 3}, tmp_path)  # config.yaml: the run is named "config"
    assert run.returncode == 0, run.stderr[-3000:]
    for target in ("results/config/model/bo/model-penalty-s9.nc",
                   "results/config/chain3/chain_bo.nc", "results/config/figures/fig8.png"):
        assert target in run.stdout, target
    outputs = {f for line in re.findall(r"output: (.+)", run.stdout) for f in line.split(", ")}
    assert all(f.startswith("results/config/") for f in outputs), sorted(outputs)[:5]
    assert "modelTPE" not in run.stdout and "modelRandom" not in run.stdout  # baselines
    assert "poisson_convergence" not in run.stdout


@pytest.mark.workflow
def test_make_baselines_adds_the_studies_and_the_poisson_convergence(tmp_path):
    run = run_snakemake({"run": {"baselines": True}}, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    for target in ("results/model/bo/modelTPE-penalty-s0.nc",
                   "results/model/poisson_convergence.nc"):
        assert target in run.stdout, target


def test_the_baselines_are_made_only_when_the_run_asks_for_them():
    default = load()
    baselines = {name for name, s in default["bo"]["studies"].items() if s["baseline"]}
    assert baselines == {"modelTPE", "modelRandom"}
    assert set(run_studies(default)) == set(default["bo"]["studies"]) - baselines
    asked = load(PROJECT_ROOT / "config" / "baselines.yaml")
    assert asked["run"]["baselines"] and asked["bo"] == default["bo"]
    assert run_studies(asked) == default["bo"]["studies"]


@pytest.mark.workflow
def test_a_named_run_writes_its_own_folders(tmp_path):
    run = run_snakemake({**TEST, "run": {"name": "trial1"}}, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    outputs = {f for line in re.findall(r"output: (.+)", run.stdout) for f in line.split(", ")}
    logs = set(re.findall(r"log: (\S+)", run.stdout))
    assert "results/trial1/model/bo/tiny-penalty-s0.nc" in outputs
    assert all(f.startswith("results/trial1/") for f in outputs), outputs
    assert logs and all(f.startswith("logs/trial1/") for f in logs), logs


def test_a_bad_run_name_names_the_key():
    assert "'run.name'" in _errors(_set("run.name", "../elsewhere"))
