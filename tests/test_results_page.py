"""The results page (qdlib.report.results_page) on tiny synthetic result files."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from qdlib import io
from qdlib.report import format as fm
from qdlib.report import results_page as rp
from qdlib.report import run_files

COMMIT = "0123456789abcdef0123456789abcdef01234567"


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _write_nc(path: Path, ds: xr.Dataset) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(path, engine=io.ENGINE)


def _card(t: float, *, meets: bool = True) -> dict:
    return {
        "voltages_V": {"B0": -0.8819816, "P0": 0.7452523, "B1": 0.1224092},
        "pitch_nm": [105.0],
        "pitch_method": "replaced",
        "t_meV": [t],
        "U_meV": [9.709386, 9.281185],
        "U_screened_meV": [9.889468, 9.426751],
        "J_meV": [0.0012345],
        "detuning_meV": 5.14253883920901e-09,
        "projection_weight": [0.9964500, 0.9123456],
        "meets_targets": meets,
    }


def _study(seed: int, trials_to_target, trials_used: int, t: float) -> dict:
    return {
        "study_name": f"tiny-constraint-s{seed}",
        "sampler": "gp",
        "mode": "constraint",
        "seed": seed,
        "trials_to_target": trials_to_target,
        "trials_used": trials_used,
        "trials_invalid": 1,
        "tolerance": 0.01,
        "card": _card(t, meets=trials_to_target is not None),
    }


BO_SUMMARY = [
    {
        "study": "tiny", "sampler": "gp", "mode": "constraint", "seeds": [0, 1], "reached": 1,
        "median_trials": 17, "trials": [17, None], "median_error": 0.006789,
        "min_error": 0.001, "max_error": 0.5, "median_U_error": None,
        "median_detuning_meV": 1e-6, "invalid": 2, "tolerance": 0.01,
    }
]

SVM_METRICS = {
    "label": "model", "accuracy": 0.98, "rejection_success": 0.9832214765100671,
    "acceptance_success": 0.5, "precision": 0.16666666666666666,
    "balanced_accuracy": 0.7416107382550335, "accepted_fraction": 0.02,
    "true_accepted_fraction": 0.006666666666666667, "C": 100.0, "gamma": 0.1,
    "n_train": 1200, "n_test": 300,
}


def _validation() -> xr.Dataset:
    methods = ["translation", "moved", "interpolated", "replaced"]
    t = np.full((4, 2, 2, 1), -1.0)
    t[3, 0, :, 0] = [-1.163, -0.2773]
    return xr.Dataset(
        {
            "t": (("realisation", "source", "pitch", "bond"), t),
            "t_rel_error": (
                ("compared", "pitch", "bond"),
                np.array([[[-0.30705964], [np.nan]], [[0.8595943], [-0.66459522]],
                          [[0.00315796], [0.02926132]]]),
            ),
        },
        coords={"realisation": methods, "source": ["lcho", "grid"], "pitch": [100.0, 108.7],
                "bond": [0], "compared": methods[:3]},
        attrs={"error_method": "lcho"},
    )


def _svm_vs_pitch() -> xr.Dataset:
    pitch = [95.0, 105.0]
    return xr.Dataset(
        {name: (("pitch",), values) for name, values in {
            "accuracy": [0.88, 0.96], "recall": [0.875, 0.9],
            "rejection_success": [0.8824, 1.0], "precision": [0.7778, 1.0],
            "accepted_fraction": [0.32, 0.4]}.items()},
        coords={"pitch": pitch},
    )


def _poisson_convergence() -> xr.Dataset:
    return xr.Dataset(
        {
            "t_reference": (("case",), [0.7312]),
            "t_rel_error": (("case", "setting"), [[0.0123, -0.0045]]),
            "t_patch_rel_error": (("case",), [0.00052]),
            "barrier_voltage": (("case",), [0.72]),
        },
        coords={"case": [0], "setting": ["default", "h/2"]},
    )


def _bench(path: Path, seconds: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"s\th:m:s\tmax_rss\n{seconds}\t0:00:01\t100.0\n")


@pytest.fixture
def run(tmp_path) -> tuple[Path, Path]:
    """A results and a benchmarks folder of a tiny run with every kind of file."""
    results, bench = tmp_path / "results", tmp_path / "benchmarks" / "out"
    _write_json(results / "bo_summary.json", BO_SUMMARY)
    _write_json(results / "model" / "bo" / "tiny-constraint-s0.json", _study(0, 17, 23, -0.123456))
    _write_json(results / "model" / "bo" / "tiny-constraint-s1.json", _study(1, None, 40, -0.2))
    _write_json(results / "chain3" / "chain_bo.json", {"card": None})
    _write_json(results / "model" / "svm_metrics.json", SVM_METRICS)
    _write_nc(results / "model" / "hubbard_validation.nc", _validation())
    _write_nc(results / "model" / "svm_vs_pitch.nc", _svm_vs_pitch())
    _write_nc(results / "model" / "poisson_convergence.nc", _poisson_convergence())
    _bench(bench / "model" / "design.tsv", 1.5)
    _bench(bench / "model" / "unit_potentials.tsv", 30.0)
    _bench(bench / "model" / "trainset_shard_0.tsv", 10.0)
    _bench(bench / "model" / "trainset_shard_1.tsv", 12.0)
    _bench(bench / "model" / "bo" / "tiny-constraint-s0.tsv", 100.0)
    _bench(bench / "model" / "bo" / "tiny-constraint-s1.tsv", 80.0)
    _bench(bench / "chain3" / "chain_bo.tsv", 7.0)
    _bench(bench / "figures" / "fig1.tsv", 3.0)
    return results, bench


def _page(results: Path, bench: Path, **kw) -> str:
    return rp.results_page(results, bench, commit=COMMIT, date="2026-12-25 10:00 UTC",
                           configs=["config/test.yaml"], run_name=None, **kw)


def _section(page: str, title: str) -> str:
    start = page.index(f"## {title}\n")
    end = page.find("\n## ", start + 1)
    return page[start:] if end < 0 else page[start:end]


def _row(text: str, first: str) -> list[str]:
    """Cells of the table line of ``text`` whose first cell is ``first``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if line.startswith("|") and cells[0] == first:
            return cells
    raise AssertionError(f"no row {first!r} in\n{text}")


def test_header_states_date_commit_config_and_run(run):
    page = _page(*run)
    head = page.split("\n## ")[0]
    assert head.startswith("# Results of the run\n")
    assert "- date: 2026-12-25 10:00 UTC" in head
    assert f"- code: git commit `{COMMIT}`" in head
    assert "- config: `config/test.yaml`" in head
    assert "run name: none" in head
    named = rp.header(commit=f"{COMMIT} (dirty: uncommitted changes)", date="d", configs=[],
                      run_name="trial7")
    assert f"`{COMMIT}` (dirty: uncommitted changes)" in named
    assert "- run name: `trial7`" in named and "config/config.yaml" in named
    assert "- code: git commit unknown" in rp.header(commit="unknown", date="d", configs=[],
                                                     run_name=None)


def test_study_table_shows_the_summary_and_the_seeds(run):
    section = _section(_page(*run), "BO studies")
    cells = _row(section, "tiny")
    assert cells[1:5] == ["model", "gp", "constraint", "1/2"]
    assert cells[5] == "17"  # median trials to target
    assert cells[6] == "17, —"  # per seed, seed 1 never reached
    assert cells[7] == "23, 40"  # trials used, from the per-seed JSON files
    assert cells[8] == "0.679 %"
    assert cells[9] == "—"  # no U target
    assert cells[10] == "2"


def test_card_table_shows_each_pick(run):
    section = _section(_page(*run), "Picks (simulator cards)")
    cells = _row(section, "tiny-constraint-s0")
    assert cells[1] == "model"
    assert cells[2] == "105 (replaced)"
    assert cells[3] == "-0.1235"
    assert cells[4] == "9.709, 9.281"
    assert cells[5] == "9.889, 9.427"
    assert cells[6] == "0.001234"
    assert cells[7] == "5.14e-09"
    assert cells[8] == "0.912"
    assert cells[9] == "yes"
    assert cells[10] == "B0 -0.882, P0 0.7453, B1 0.1224"
    assert _row(section, "tiny-constraint-s1")[9] == "no"
    assert _row(section, "chain3")[2] == "no accepted trial"


def test_svm_table(run):
    cells = _row(_section(_page(*run), "SVM filter"), "model")
    assert cells[1:7] == ["model", "98.0 %", "98.3 %", "50.0 %", "16.7 %", "74.2 %"]
    assert cells[7] == "0.667 % / 2.00 %"
    assert cells[8:] == ["100", "0.1", "1200 / 300"]


def test_validation_svm_pitch_and_poisson_tables(run):
    page = _page(*run)
    validation = _section(page, "Pitch validation")
    assert _row(validation, "pitch (nm)")[1:] == ["100", "108.7"]
    assert _row(validation, r"\|t\| replaced (meV)")[1:] == ["1.163", "0.2773"]
    assert _row(validation, "translation: t error")[1:] == ["-30.7 %", "—"]
    assert _row(validation, "interpolated: t error")[1:] == ["+0.316 %", "+2.93 %"]
    svm = _section(page, "SVM against the pitch")
    assert _row(svm, "model")[1:] == ["95", "88.0 %", "87.5 %", "88.2 %", "77.8 %", "32.0 %"]
    poisson = _section(page, "Poisson convergence")
    assert _row(poisson, "0") == ["0", "0.72", "0.7312", "+1.23 %", "-0.450 %", "+0.0520 %"]


def test_job_times_are_summed_per_kind(run):
    section = _section(_page(*run), "Job times")
    assert _row(section, "training-set shards")[1:] == ["2", "22 s", "12 s"]
    assert _row(section, "studies")[1:] == ["2", "3 min", "100 s"]
    assert _row(section, "chains")[1:3] == ["1", "7 s"]
    assert _row(section, "figures")[1:3] == ["1", "3 s"]
    assert _row(section, "**total**")[1:3] == ["8", "4.06 min"]  # 243.5 s


def test_missing_optional_files_omit_their_sections(tmp_path):
    results, bench = tmp_path / "results", tmp_path / "bench"
    _write_json(results / "model" / "svm_metrics.json", SVM_METRICS)
    page = _page(results, bench)
    assert "## SVM filter" in page
    for title in ("BO studies", "Picks", "Pitch validation", "SVM against the pitch",
                  "Poisson convergence", "Job times"):
        assert f"## {title}" not in page
    assert page.startswith("# Results of the run")


def test_files_of_other_designs_and_studies_are_left_out(run):
    results, bench = run
    # A study no longer in bo_summary.json and a design not in the run.
    _write_json(results / "model" / "bo" / "old-penalty-s0.json", _study(0, 3, 3, -0.5))
    _write_json(results / "gone" / "svm_metrics.json", SVM_METRICS)
    _bench(bench / "gone" / "design.tsv", 1000.0)
    page = _page(results, bench, names=["model", "chain3"])
    assert "old-penalty-s0" not in page
    assert "| gone |" not in page
    assert _row(_section(page, "Job times"), "design")[1:3] == ["1", "1.5 s"]


def test_numbers_keep_sensible_figures():
    assert fm.fmt(None) == fm.fmt(float("nan")) == fm.MISSING
    assert fm.fmt(105.0) == "105" and fm.fmt(-0.0400182538) == "-0.04002"
    assert fm.fmt(True) == "yes" and fm.fmt(np.int64(7)) == "7"
    assert fm.percent(1.0) == "100 %" and fm.percent(0.0021, signed=True) == "+0.210 %"
    assert fm.duration(3.651) == "3.65 s" and fm.duration(7300) == "2.03 h"
    assert run_files.benchmark_kind("model-p0/unit_potentials.tsv") == "Poisson (unit potentials)"
    assert run_files.benchmark_kind("plaquette/bo/plaq-constraint-s0.tsv") == "studies"
    assert run_files.benchmark_kind("figures/lattice_plaquette.tsv") == "figures"


def test_code_commit_outside_git_is_unknown(tmp_path):
    assert run_files.code_commit(tmp_path) == "unknown"


def test_code_commit_reads_head_and_the_tree_state(monkeypatch):
    def fake(status: str):
        def run(args, **kw):
            out = COMMIT + "\n" if args[1] == "rev-parse" else status
            return subprocess.CompletedProcess(args, 0, stdout=out, stderr="")

        return run

    monkeypatch.setattr(run_files.subprocess, "run", fake(""))
    assert run_files.code_commit(".") == COMMIT
    monkeypatch.setattr(run_files.subprocess, "run", fake(" M qdlib/io.py\n"))
    assert run_files.code_commit(".") == f"{COMMIT} (dirty: uncommitted changes)"


def test_config_names_are_relative_to_the_project(tmp_path):
    from qdlib.config import PROJECT_ROOT

    names = run_files.config_names([PROJECT_ROOT / "config" / "test.yaml", tmp_path / "x.yaml"],
                            {"seed": 3})
    assert names == ["config/test.yaml", str(tmp_path / "x.yaml"), "--config seed=3"]


def test_many_body_table_lists_the_certified_picks_only():
    from qdlib.report.results_page import many_body_table

    block = {
        "n_electrons": 2, "n_orbitals": 20, "J_meV": 0.285, "charge_gap_meV": 5.167,
        "one_band_holds": False, "one_band_reason": "level 2 is an orbital excitation",
        "card": {"J_meV": 0.283, "charge_gap_meV": 9.282},
        "effective": {"t_meV": [-0.799], "U_meV": [7.65, 7.65], "V_meV": [2.76],
                      "residual_meV": 1e-13},
    }
    table = many_body_table([("model-constraint-s0", "model",
                              {"targets_on": "effective", "many_body": block}),
                             ("chain3", "chain3", None),
                             ("old", "model", {"many_body": None})])
    lines = table.strip().splitlines()
    assert len(lines) == 3  # header, rule, one pick
    assert "effective" in lines[2] and "2 in 20" in lines[2] and "| 5.17 | 9.28 |" in lines[2]
    assert "no: level 2 is an orbital excitation" in lines[2]
