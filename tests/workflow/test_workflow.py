"""End to end: the Snakemake workflow on config/test.yaml, in a subprocess, in a temp folder."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from qdlib import io
from qdlib.config import PROJECT_ROOT

pytestmark = pytest.mark.workflow
TEST_CONFIG = PROJECT_ROOT / "config" / "test.yaml"
# Where config/test.yaml writes (its run.name).
RESULTS, LOGS = "results/test", "logs/test"


def snakemake_cmd(workdir: Path, configfile: Path, *targets: str, cores: int = 2) -> list[str]:
    return [
        sys.executable,
        "-m",
        "snakemake",
        "--snakefile",
        str(PROJECT_ROOT / "Snakefile"),
        "--directory",
        str(workdir),
        "--configfile",
        str(configfile),
        "--cores",
        str(cores),
        *targets,
    ]


def snakemake(
    workdir: Path, configfile: Path, *targets: str, cores: int = 2
) -> subprocess.CompletedProcess:
    cmd = snakemake_cmd(workdir, configfile, *targets, cores=cores)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("workflow")
    run = snakemake(work, PROJECT_ROOT / "config" / "test.yaml")
    assert run.returncode == 0, run.stderr[-5000:]
    return work


@pytest.mark.parametrize("design", ["model", "experimental"])
def test_design_and_unit_potentials(workdir, design):
    ds = io.load(workdir / RESULTS / design / "design.nc")
    unit = io.load(workdir / RESULTS / design / "unit_potentials.nc")
    assert unit["phi"].dims == ("gate", "y", "x")
    assert list(unit["gate"].values) == list(ds["gate"].values)
    for d in (ds, unit):
        for name in [*d.coords, *d.data_vars]:
            assert d[name].attrs.get("units") is not None, name
            assert d[name].attrs.get("long_name"), name
        assert "qdlib_version" in d.attrs["provenance"]
    assert unit["phi"].attrs["units"] == "V/V" and unit["x"].attrs["units"] == "nm"
    assert np.all(unit["residual"].values <= 1e-8)
    # Solved on the 5 nm Poisson grid (lateral_refine 2), kept at the design's 10 nm nodes.
    assert unit.attrs["poisson_spacing_nm"] == 5.0
    np.testing.assert_array_equal(unit["x"].values, ds["x"].values)
    assert ds["poisson_coverage"].sizes["x_poisson"] == 2 * ds.sizes["x"] - 1
    # Each plunger is the strongest gate at its own dot centre.
    for j, (x, y) in enumerate(ds["dot_centre_nm"].values):
        at_dot = unit["phi"].sel(x=x, y=y, method="nearest")
        assert str(at_dot.idxmax("gate").values) == f"P{j}"
    _check_patch_richardson(design, unit)


def _check_patch_richardson(name: str, unit) -> None:
    """The default ``poisson.richardson``: the design extrapolated on the patch reaching
    ``richardson_margin_nm`` (80 nm) beyond its dots, computed here again from the config;
    outside the patch the plain (h, dz) solve."""
    from qdlib.config import effective, read, resolve_path
    from qdlib.electrostatics.richardson import Patch, richardson_unit_potentials
    from qdlib.electrostatics.unit_potentials import unit_potentials_at
    from qdlib.layouts.design import build_design, read_design_files
    from qdlib.layouts.heterostructure import Heterostructure

    full = effective(read(PROJECT_ROOT / "config" / "test.yaml"))
    assert full["poisson"]["richardson"] and unit.attrs["richardson_margin_nm"] == 80.0
    spec = full["designs"][name]
    paths = {k: str(resolve_path(spec[k])) for k in ("image", "legend") if k in spec}
    files = read_design_files(spec, paths)
    nodes = build_design(spec, full["grid"], **files)
    refine = full["poisson"]["lateral_refine"]
    design, finer = (build_design(spec, full["grid"], refine=r, **files)
                     for r in (refine, 2 * refine))
    stack = Heterostructure.from_config(full["heterostructure"]).grid(
        float(full["heterostructure"]["dz_nm"]))
    expected = richardson_unit_potentials(design, finer, stack, nodes.grid, margin_nm=80.0,
                                          workers=2)
    np.testing.assert_array_equal(unit["phi"].values, expected["phi"].values)
    plain = unit_potentials_at(design, stack, nodes.grid, workers=2)["phi"].values
    iy, ix = Patch.around(nodes.dot_centres_nm, nodes.grid, 80.0).index(nodes.grid)
    inside = np.zeros(plain.shape[1:], dtype=bool)
    inside[iy[:, None], ix[None, :]] = True
    change = np.abs(unit["phi"].values - plain)
    assert change[:, ~inside].max() == 0.0 and change[:, inside].max() > 1e-4
    # The correction vanishes on the patch's sides: the field stays continuous.
    sides = np.concatenate([change[:, iy[[0, -1]]][:, :, ix], change[:, iy][:, :, ix[[0, -1]]]],
                           axis=None)
    assert sides.max() < 1e-9


def test_the_plaquette_is_solved_and_tabled_on_its_lattice(workdir):
    folder = workdir / RESULTS / "plaquette"
    table = io.load(folder / "hubbard_lattice.nc")
    assert table["valid"].values.all(), table.attrs["failures"]
    t = table["abs_t"].values
    np.testing.assert_allclose(t, t[:, :1] * np.ones((1, 4)), rtol=1e-6)  # C4-equal bonds
    assert t[1, 0] > t[0, 0] > 0  # 0.6 V couples more than 0.5 V
    assert list(table["bond_barrier"].values) == ["BH0_1", "BH1_1", "BV1_0", "BV1_1"]
    assert table.attrs["barrier_gates"] == list(table["bond_barrier"].values)  # the default
    # Not in the two-dot window pipeline: no training set, SVM or Fig. 1 panel.
    assert not (folder / "trainset.nc").exists() and not (folder / "svm.joblib").exists()
    figure = workdir / RESULTS / "figures" / "lattice_plaquette.png"
    assert figure.stat().st_size > 20_000


def test_the_plaquette_study_tunes_all_four_bonds(workdir):
    import json

    stem = workdir / RESULTS / "plaquette" / "bo" / "plaq-constraint-s0"
    summary = json.loads(stem.with_suffix(".json").read_text())
    card = summary["card"]
    assert summary["trials_to_target"] is not None and card["meets_targets"], summary
    assert len(card["t_meV"]) == 4 and all(abs(abs(t) / 0.04 - 1) <= 0.05 for t in card["t_meV"])
    assert card["detuning_meV"] <= 0.004 and len(card["U_screened_meV"]) == 4
    assert card["pitch_method"] == "as drawn" and card["targets_on"] == "card"
    # The many-body certificate at half filling: six spin multiplets below the charge gap
    # (C(4, 2)), which correlation and V bring below the card's model's.
    mb = card["many_body"]
    assert mb["n_electrons"] == 4 and len(mb["levels_meV"]) == 10  # C(4, 2) + 4
    assert mb["charge_gap_meV"] > 100 * mb["levels_meV"][5] > 0
    assert mb["charge_gap_meV"] < mb["card"]["charge_gap_meV"]
    ds = io.load(stem.with_suffix(".nc"))
    assert ds.attrs["loss"] == "lattice" and ds.sizes["bond"] == ds.sizes["dot"] == 4
    assert float(ds["pitch_low"]) == float(ds["pitch_high"]) == 105.0  # the design as drawn
    log = (workdir / LOGS / "figures" / "lattice_plaquette.log").read_text()
    assert "showing the study's pick, tuned (plaq-constraint-s0)" in log


def test_rerun_does_nothing(workdir):
    run = snakemake(workdir, PROJECT_ROOT / "config" / "test.yaml", "--dry-run")
    assert run.returncode == 0
    assert "Nothing to be done" in run.stdout + run.stderr


def test_the_baselines_add_their_studies_to_the_run(workdir):
    bo = workdir / RESULTS / "model" / "bo"
    assert not list(bo.glob("tinyRandom*"))  # marked baseline: not in the default run
    run = snakemake_cmd(workdir, TEST_CONFIG, "--dry-run")
    at = run.index("--configfile") + 2
    run[at:at] = [str(PROJECT_ROOT / "config" / "baselines.yaml")]
    plan = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert plan.returncode == 0, plan.stderr[-3000:]
    jobs = dict(re.findall(r"^(\w+)\s+(\d+)$", plan.stdout, flags=re.MULTILINE))
    # Only the baseline study, what shows every study and the Poisson convergence study are
    # (re)made; nothing upstream.
    assert jobs == {"all": "1", "bo_study": "1", "bo_table": "1", "fig_samplers": "1",
                    "poisson_convergence": "1", "results_page": "1", "total": "6"}, plan.stdout
    assert "tinyRandom-penalty-s0.nc" in plan.stdout
    assert f"{RESULTS}/model/poisson_convergence.nc" in plan.stdout


def test_a_storage_server_that_cannot_be_reached_stops_the_run_before_any_job(workdir,
                                                                               tmp_path):
    """A changed bo.storage reruns the studies; a server that is not there must fail the run
    before Snakemake deletes their finished outputs."""
    config = yaml.safe_load(TEST_CONFIG.read_text())
    config["bo"]["storage"] = "postgresql+psycopg://qdlib@127.0.0.1:1/nowhere"
    path = tmp_path / "unreachable.yaml"
    path.write_text(yaml.safe_dump(config))
    stem = workdir / RESULTS / "model" / "bo" / "tiny-penalty-s0"
    before = {p: p.stat().st_mtime_ns for p in (stem.with_suffix(".nc"), stem.with_suffix(".json"))}
    run = snakemake(workdir, path, f"{RESULTS}/model/bo/tiny-penalty-s0.nc", cores=1)
    assert run.returncode != 0
    assert "bo.storage: cannot connect to postgresql+psycopg://qdlib@127.0.0.1:1/nowhere" in (
        run.stderr)
    assert {p: p.stat().st_mtime_ns for p in before} == before


def test_bad_config_fails_before_any_job_naming_the_key(tmp_path):
    cfg = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    cfg["designs"]["model"]["pitch_nm"] = "wide"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    run = snakemake(tmp_path, bad)
    assert run.returncode != 0
    assert "config error at 'designs.model.pitch_nm'" in run.stderr + run.stdout
    assert not (tmp_path / "results").exists()


def test_hubbard_tables(workdir):
    pitch = io.load(workdir / RESULTS / "model" / "hubbard_vs_pitch.nc")
    assert pitch["t"].dims == ("variant", "pitch", "bond")
    assert list(pitch["variant"].values) == ["nominal", "plunger_diameter_nm=60"]
    # The nominal geometry has its gates re-placed at every pitch; a variant is one solve.
    assert list(pitch["variant_pitch_method"].values) == ["replaced", "translation"]
    stack = io.load(workdir / RESULTS / "model" / "unit_potentials_vs_pitch.nc")
    assert list(stack["pitch"].values) == [95.0, 105.0, 115.0]  # bo.pitch_bounds_nm, 10 apart
    for a, name in ((95.0, "model-p0"), (105.0, "model"), (115.0, "model-p2")):
        solve = io.load(workdir / RESULTS / name / "unit_potentials.nc")
        assert np.array_equal(stack["phi"].sel(pitch=a).values, solve["phi"].values)
    # The knots are the Richardson patch's (the default), and the stack says so.
    assert stack.attrs["richardson_margin_nm"] == 80.0 and stack.attrs["poisson_spacing_nm"] == 5.0
    assert bool(pitch["valid"].sel(variant="nominal").all())
    # An invalid point (the 60 nm plungers at 115 nm: weights 0.896 on this coarse grid) is
    # NaN and named with its reason, whichever variant it is in.
    for variant, a in zip(*np.nonzero(~pitch["valid"].values), strict=True):
        label = str(pitch["variant"].values[variant])
        assert f"{label}: pitch {pitch['pitch'].values[a]} nm" in pitch.attrs["failures"]
        assert np.isnan(pitch["t"].values[variant, a]).all()
    valid = pitch["valid"].values
    # Farther dots tunnel less, for every geometry (pitches of config/test.yaml ascend).
    t = np.where(valid[..., None], np.abs(pitch["t"].values), np.nan)[..., 0]
    assert np.all(np.diff(t, axis=1)[np.isfinite(np.diff(t, axis=1))] < 0)
    assert np.all(pitch["U"].values[valid] > 0)
    assert np.all(np.isfinite(pitch["U_over_t"].values[valid]))
    barrier = io.load(workdir / RESULTS / "model" / "hubbard_vs_barrier.nc")
    # A more positive middle barrier lowers it for electrons: |t| grows with its voltage.
    assert np.all(np.diff(barrier["abs_t"].values[..., 0], axis=0) > 0)
    validation = io.load(workdir / RESULTS / "model" / "hubbard_validation.nc")
    assert set(validation["pitch"].values) == {100.0, 108.7}  # between the stack's pitches
    assert list(validation["compared"].values) == ["translation", "moved", "interpolated"]
    assert validation["t_rel_error"].dims == ("compared", "pitch", "bond")
    assert np.all(np.isfinite(validation["t_rel_error"].values))
    assert barrier.attrs["pitch_method"] == "replaced"
    assert "pitch_method" not in pitch.attrs  # per variant, above
    # The SVM at the solved pitches: relabelled at the nominal one, its samples keep the
    # training set's labels (the same geometry); the scores are those of the labels.
    check = io.load(workdir / RESULTS / "model" / "svm_vs_pitch.nc")
    trainset = io.load(workdir / RESULTS / "model" / "trainset.nc")
    assert list(check["pitch"].values) == [95.0, 105.0, 115.0]
    rows = [int(np.flatnonzero((trainset["voltage"].values == v).all(axis=1))[0])
            for v in check["voltage"].values]
    np.testing.assert_array_equal(check["label"].sel(pitch=105.0).values,
                                  trainset["label_model"].values[rows])
    assert 0.3 < float(check["accepted_fraction"].sel(pitch=105.0)) < 0.7  # balanced
    y, yhat = check["label"].values.astype(bool), check["predicted"].values.astype(bool)
    np.testing.assert_allclose(check["accuracy"], (y == yhat).mean(axis=1))
    np.testing.assert_allclose(check["recall"], (y & yhat).sum(axis=1) / y.sum(axis=1))
    assert (workdir / RESULTS / "experimental" / "hubbard_vs_pitch.nc").is_file()
    conv = io.load(workdir / RESULTS / "model" / "t_convergence.nc")
    assert conv["t_rel_error"].dims == ("case", "basis", "spacing")
    assert list(conv["barrier_voltage"].values) == [0.72]
    # the O(h^2) law: both Richardson references agree
    np.testing.assert_allclose(conv["t_reference_coarse"], conv["t_reference"], rtol=0.02)


@pytest.mark.parametrize("design", ["model", "experimental"])
def test_trainset_and_svm(workdir, design):
    import json

    from qdlib.states import svm

    cfg = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    ts = io.load(workdir / RESULTS / design / "trainset.nc")
    assert ts.sizes["sample"] == cfg["trainset"]["n_samples"]
    assert list(ts["gate"].values) == ["B0", "P0", "B1", "P1", "B2"]
    assert {"levels", "p_j", "min_V", "label_strict", "label_paper", "label_model",
            "model_checked", "model_valid", "min_projection_weight"} <= set(ts.data_vars)
    v = ts["voltage"].values
    assert v.min() >= cfg["trainset"]["bounds_V"][0] and v.max() <= cfg["trainset"]["bounds_V"][1]
    # The strict label implies the paper's; the shortcut never accepts.
    assert np.all(ts["label_paper"].values >= ts["label_strict"].values)
    assert not np.any(ts["label_paper"].values[ts["shortcut"].values == 1])
    # The model label adds the N-site model, checked on exactly the strict-accepted samples.
    assert np.array_equal(ts["model_checked"].values, ts["label_strict"].values)
    assert np.all(ts["label_strict"].values >= ts["label_model"].values)
    metrics = json.loads((workdir / RESULTS / design / "svm_metrics.json").read_text())
    (tn, fp), (fn, tp) = metrics["confusion_matrix"]
    assert tn + fp + fn + tp == metrics["n_test"]
    assert metrics["accuracy"] == pytest.approx((tp + tn) / metrics["n_test"])
    assert metrics["label"] == "model"  # the default labels.label
    # the stratified test split (test_fraction 0.2) holds its share of the model label's 1s
    assert abs(tp + fn - 0.2 * int(ts["label_model"].sum())) <= 1
    model = svm.load_model(workdir / RESULTS / design / "svm.joblib")
    with pytest.raises(ValueError, match="gate"):
        model.predict(v[:3], gates=["P0", "B0", "B1", "P1", "B2"])
    curve = io.load(workdir / RESULTS / design / "learning_curve.nc")
    assert list(curve["train_size"].values) == cfg["svm"]["learning_curve_sizes"]


def test_bo_studies_and_resume(workdir):
    import json

    cfg = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    n_trials = cfg["bo"]["studies"]["tiny"]["n_trials"]
    assert n_trials < cfg["bo"]["n_trials"]  # the study's own cap wins
    for mode in ("penalty", "constraint"):
        stem = workdir / RESULTS / "model" / "bo" / f"tiny-{mode}-s0"
        ds = io.load(stem.with_suffix(".nc"))
        assert ds["voltage"].dims == ("trial", "gate")
        assert list(ds["gate"].values) == ["B0", "P0", "B1", "P1", "B2"]
        summary = json.loads(stem.with_suffix(".json").read_text())
        assert summary["mode"] == mode and summary["seed"] == 0
        assert ds.sizes["trial"] <= n_trials
        assert stem.with_suffix(".db").is_file()  # the resumable study database
        # the pitch over the whole box: the design's stack covers it
        assert (float(ds["pitch_low"]), float(ds["pitch_high"])) == (95.0, 115.0)
        card = summary["card"]
        assert card is None or card["pitch_method"] == "replaced"
        if card is not None:  # the screened U of the pick, in the test design's box
            parts = card["U_screened_parts_meV"]
            np.testing.assert_allclose(
                card["U_screened_meV"],
                np.sum([parts[k] for k in ("bare", "stack", "metal")], axis=0),
            )
            assert all(0.7 < s / u < 1.3 for s, u in zip(card["U_screened_meV"],
                                                          card["U_meV"], strict=True))
            assert all(m < 0 for m in parts["metal"])  # grounded metal lowers U
    rows = json.loads((workdir / RESULTS / "bo_summary.json").read_text())
    assert [(r["study"], r["mode"]) for r in rows] == [
        ("tiny", "penalty"), ("tiny", "constraint"), ("plaq", "constraint")]
    for row in rows[:2]:
        summary = json.loads(
            (workdir / RESULTS / "model" / "bo" / f"tiny-{row['mode']}-s0.json").read_text()
        )
        assert row["trials"] == [summary["trials_to_target"]] and row["seeds"] == [0]
    # Rerunning the rule resumes the study from its database: no trial is added or repeated.
    stem = workdir / RESULTS / "model" / "bo" / "tiny-penalty-s0"
    before = io.load(stem.with_suffix(".nc"))
    run = snakemake(
        workdir,
        PROJECT_ROOT / "config" / "test.yaml",
        "--forcerun",
        "bo_study",
        str(stem.with_suffix(".nc").relative_to(workdir)),
    )
    assert run.returncode == 0, run.stderr[-3000:]
    after = io.load(stem.with_suffix(".nc"))
    assert after.sizes["trial"] == before.sizes["trial"]
    np.testing.assert_array_equal(after["voltage"].values, before["voltage"].values)


def test_chain(workdir):
    import json

    summary = json.loads((workdir / RESULTS / "chain3" / "chain_bo.json").read_text())
    assert summary["n_dots"] == 3
    assert summary["gates"] == ["B0", "P0", "B1", "P1", "B2", "P2", "B3"]
    # uniform_barriers (default): step 0 sets B2 = B1; the last step tunes the end barrier.
    # mirror_start (default): in step 0, P2 and B3 mirror P0 and B0.
    steps = summary["steps"]
    assert [s["free_gates"] for s in steps[:2]] == [["B0", "P0", "B1", "P1"], ["P2", "B3"]]
    assert [s["tied_gates"] for s in steps[:2]] == [{"B2": "B1", "P2": "P0", "B3": "B0"}, {}]
    # The polish runs when the last step misses with every bond within a factor 10.
    last_t = np.array([np.nan if t is None else abs(t) for t in steps[1]["t_meV"]])
    with np.errstate(invalid="ignore"):
        near = bool(np.all(np.abs(np.log(last_t / summary["t_target_meV"])) <= np.log(10.0)))
    polished = not steps[1]["within_tolerance"] and near
    assert [s["polish"] for s in steps] == [False, False] + [True] * polished
    if polished:
        assert steps[2]["free_gates"] == ["B0", "B1", "B2", "P2", "B3"]
        assert steps[2]["study_name"] == "chain3.polish"
        assert steps[2]["within_tolerance"] or steps[2]["trials_used"] == 6
    ds = io.load(workdir / RESULTS / "chain3" / "chain_bo.nc")
    assert {"step", "trial", "gate"} <= set(ds.dims)
    # No stack gives a chain a pitch a bond: under bo.pitch_method replaced it keeps its own.
    assert np.all(ds["pitch_low"].values == 105.0) and np.all(ds["pitch_high"].values == 105.0)
    assert summary["card"] is None or summary["card"]["pitch_method"] == "as drawn"
    n = int(ds["n_trials"].sel(step=1))
    step1 = ds["voltage"].sel(step=1).isel(trial=slice(0, n))
    np.testing.assert_array_equal(step1.sel(gate="B2"), step1.sel(gate="B1"))  # step 0's tie


def test_cli_tune_resumes_a_workflow_study(workdir):
    def tune(*extra):
        return subprocess.run(
            [sys.executable, "-m", "qdlib.cli", "tune", str(PROJECT_ROOT / "config" / "test.yaml"),
             "--study", "tiny", "--results", str(workdir / RESULTS), *extra],
            capture_output=True, text=True, timeout=300,
        )

    path = workdir / RESULTS / "model" / "bo" / "tiny-penalty-s0.nc"
    n_trials = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())["bo"][
        "studies"]["tiny"]["n_trials"]
    # The seeded tiny study never hits its target, so it holds all its n_trials trials:
    # `qdlib tune` resumes it and adds none; --n-trials extends it by exactly one.
    assert io.load(path).sizes["trial"] == n_trials
    run = tune()
    assert run.returncode == 0, run.stderr[-3000:]
    assert io.load(path).sizes["trial"] == n_trials
    run = tune("--n-trials", str(n_trials + 1))
    assert run.returncode == 0, run.stderr[-3000:]
    assert io.load(path).sizes["trial"] == n_trials + 1


def test_cli_tune_resumes_a_plaquette_study(workdir):
    """`qdlib tune` on a study of an array: the lattice inputs, the study already on target."""
    import json

    stem = workdir / RESULTS / "plaquette" / "bo" / "plaq-constraint-s0"
    before = io.load(stem.with_suffix(".nc"))
    run = subprocess.run(
        [sys.executable, "-m", "qdlib.cli", "tune", str(TEST_CONFIG), "--study", "plaq",
         "--mode", "constraint", "--results", str(workdir / RESULTS)],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    after = io.load(stem.with_suffix(".nc"))
    np.testing.assert_array_equal(after["voltage"].values, before["voltage"].values)
    assert json.loads(stem.with_suffix(".json").read_text())["card"]["meets_targets"]


def test_two_qdlib_tune_workers_share_a_postgres_study(workdir, postgres, tmp_path):
    """Two ``qdlib tune`` processes on one study in PostgreSQL (``bo.storage``), on the
    workflow's inputs: exactly ``n_trials`` COMPLETE trials, none repeated, both workers in
    them, both ending by themselves, and the study's files written with all the trials."""
    import collections
    import socket

    import optuna
    from optuna.trial import TrialState

    from qdlib.tuning.storage import open_storage

    config = yaml.safe_load(TEST_CONFIG.read_text())
    config["bo"]["storage"] = postgres
    n_trials = 16  # enough for both workers to start and take trials
    config["bo"]["studies"]["tiny"] |= {"n_trials": n_trials, "t_target_meV": 40.0}  # never met
    shared = tmp_path / "shared.yaml"
    shared.write_text(yaml.safe_dump(config))
    seed = "7"  # not a seed of the workflow's studies: a study of its own
    cmd = [sys.executable, "-m", "qdlib.cli", "tune", str(shared), "--study", "tiny",
           "--seed", seed, "--results", str(workdir / RESULTS)]
    logs = [tmp_path / f"worker{i}.log" for i in range(2)]  # files: progress bars fill pipes
    workers = []
    for log in logs:
        with log.open("w") as out:
            workers.append(subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT))
    for w, log in zip(workers, logs, strict=True):
        assert w.wait(timeout=600) == 0, log.read_text()[-3000:]
    trials = optuna.load_study(study_name=f"tiny-penalty-s{seed}",
                               storage=open_storage(postgres)).trials
    states = collections.Counter(t.state for t in trials)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(complete) == n_trials, states
    assert states[TrialState.RUNNING] == states[TrialState.WAITING] == 0, states
    points = [tuple(t.params.values()) for t in complete]
    assert len(set(points)) == len(points)
    workers_seen = {t.user_attrs["worker"] for t in complete}
    assert workers_seen == {f"{socket.gethostname()}:{w.pid}" for w in workers}, workers_seen
    stem = workdir / RESULTS / "model" / "bo" / f"tiny-penalty-s{seed}"
    assert io.load(stem.with_suffix(".nc")).sizes["trial"] == n_trials
    assert not stem.with_suffix(".db").exists()  # the trials live on the server


@pytest.mark.parametrize(
    "name", ["fig1", "fig2", "fig3", "fig4a", "fig5", "fig6", "fig8", "validation"]
)
def test_figures_are_non_trivial_pngs(workdir, name):
    from PIL import Image

    path = workdir / RESULTS / "figures" / f"{name}.png"
    assert path.stat().st_size > 20_000
    with Image.open(path) as img:
        pixels = np.asarray(img.convert("L"), dtype=float)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    assert pixels.std() > 10  # not a blank canvas


def test_report_builds(workdir):
    run = snakemake(workdir, PROJECT_ROOT / "config" / "test.yaml", "--report", "report.html")
    assert run.returncode == 0, run.stderr[-3000:]
    assert (workdir / "report.html").stat().st_size > 50_000


def test_results_page_summary_is_written_from_the_run(workdir):
    import json

    from qdlib.report.format import fmt

    page = (workdir / RESULTS / "summary.md").read_text()
    assert page.startswith("# Results of the run")
    assert "- date: " in page and "- code: git commit " in page
    assert "- config: `config/test.yaml`" in page
    lines = page.splitlines()
    # The study table's trials used and the card's t are those of the study's JSON file.
    stem = workdir / RESULTS / "model" / "bo" / "tiny-constraint-s0"
    summary = json.loads(stem.with_suffix(".json").read_text())
    study = next(line for line in lines if line.startswith("| tiny | model | gp | constraint |"))
    assert study.split(" | ")[7] == str(summary["trials_used"])
    plaq = json.loads((workdir / RESULTS / "plaquette" / "bo" / "plaq-constraint-s0.json")
                      .read_text())["card"]
    pick = next(line for line in lines if line.startswith("| plaq-constraint-s0 |"))
    assert pick.split(" | ")[3] == ", ".join(fmt(t) for t in plaq["t_meV"])
    assert "## SVM filter" in page and "## Pitch validation" in page and "## Job times" in page


def test_failed_job_log_holds_the_traceback(tmp_path):
    # A corrupt input: the unit_potentials script fails inside its job, reading it.
    design = tmp_path / RESULTS / "model" / "design.nc"
    design.parent.mkdir(parents=True)
    design.write_text("not a netCDF file\n")
    run = snakemake(tmp_path, TEST_CONFIG, f"{RESULTS}/model/unit_potentials.nc")
    assert run.returncode != 0
    assert "Error in rule unit_potentials" in run.stdout + run.stderr
    log = (tmp_path / LOGS / "model" / "unit_potentials.log").read_text()
    assert "CRITICAL" in log and "Traceback (most recent call last)" in log
    assert "design_ds = io.load(sm.input.design)" in log  # the script's failing line
    last = log.rstrip().splitlines()[-1]  # the exception itself, last
    assert "design.nc cannot be read" in last and "fix: delete it (rm '" in last


SHARD = f"{RESULTS}/model/trainset/shard_0.nc"


@pytest.fixture(scope="module")
def upstream(tmp_path_factory) -> Path:
    """A work folder holding the model design's unit potentials, the input of SHARD."""
    work = tmp_path_factory.mktemp("upstream")
    run = snakemake(work, TEST_CONFIG, f"{RESULTS}/model/unit_potentials.nc")
    assert run.returncode == 0, run.stderr[-3000:]
    return work


@pytest.mark.parametrize("how", ["ctrl-c", "sigint", "sigkill"])
def test_interrupted_run_resumes_with_the_same_command(upstream, tmp_path, how):
    """ctrl-c: SIGINT to the whole process group, as a terminal sends it; the job dies
    before writing its output. sigint / sigkill: Snakemake alone is stopped, its job runs
    on and writes its output, which stays marked incomplete: the rerun (no flag) must
    run it again (rerun-incomplete in profiles/default) rather than refuse."""
    work = tmp_path / "work"
    shutil.copytree(upstream, work)
    # A shard long enough (2000 samples, ~20 s) that the signal always lands mid-job, even
    # on a loaded machine; the unit potentials upstream do not depend on it.
    config = yaml.safe_load(TEST_CONFIG.read_text())
    config["trainset"] |= {"n_samples": 6000, "n_shards": 3}
    configfile = tmp_path / "long_shard.yaml"
    configfile.write_text(yaml.safe_dump(config))
    cmd = snakemake_cmd(work, configfile, SHARD, cores=1)
    job_log = work / LOGS / "model" / "trainset_shard_0.log"
    # stdout is a pipe the job inherits: reading it to the end waits for the job too.
    # SIGINT as a terminal's Ctrl-C finds it: a shell's background job (CI scripts run so)
    # inherits SIGINT ignored, and Python then never raises KeyboardInterrupt.
    first = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not (job_log.exists() and job_log.stat().st_size > 0):
        assert first.poll() is None and time.monotonic() < deadline, "the job never started"
        time.sleep(0.05)
    assert any((work / ".snakemake" / "incomplete").iterdir())  # the job is running
    if how == "ctrl-c":
        os.killpg(first.pid, signal.SIGINT)
    else:
        os.kill(first.pid, signal.SIGINT if how == "sigint" else signal.SIGKILL)
    out, _ = first.communicate(timeout=120)
    assert first.returncode != 0
    if how == "ctrl-c":  # the interrupted job says so in one line, without a traceback
        assert "Traceback" not in out, out[-3000:]
    assert (work / SHARD).exists() == (how != "ctrl-c")
    if how == "sigkill":
        # A killed Snakemake leaves its lock: the rerun says to run --unlock once.
        locked = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert locked.returncode != 0 and "--unlock" in locked.stderr
        assert snakemake(work, configfile, SHARD, "--unlock").returncode == 0
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "IncompleteFilesException" not in rerun.stderr
    assert io.load(work / SHARD).sizes["sample"] > 0


def test_richardson_unit_potentials_are_the_extrapolation_of_three_solves(tmp_path):
    """``poisson.richardson`` over the whole box (``richardson_margin_nm: null``): the rule's
    unit potentials, of a model and of an image design, are
    :func:`qdlib.electrostatics.richardson.extrapolated` of the design solved at (h, dz), (h/2, dz)
    and (h, dz/2), computed here again from the config."""
    from qdlib.config import effective, read, resolve_path
    from qdlib.electrostatics.richardson import extrapolated
    from qdlib.electrostatics.unit_potentials import unit_potentials_at
    from qdlib.hubbard.model import hubbard_parameters
    from qdlib.layouts.design import build_design, design_record, read_design_files
    from qdlib.layouts.heterostructure import Heterostructure
    from qdlib.material import Material
    from qdlib.states.sites import HubbardSettings
    from qdlib.states.window import potential_at_pitch

    cfg = yaml.safe_load(TEST_CONFIG.read_text())
    cfg["poisson"] = {**cfg.get("poisson", {}), "richardson": True, "richardson_margin_nm": None}
    path = tmp_path / "richardson.yaml"
    path.write_text(yaml.safe_dump(cfg))
    run = snakemake(tmp_path, path, f"{RESULTS}/model/unit_potentials.nc",
                    f"{RESULTS}/experimental/unit_potentials.nc",
                    f"{RESULTS}/model/poisson_convergence.nc")
    assert run.returncode == 0, run.stderr[-3000:]
    full = effective(read(path))
    het = Heterostructure.from_config(full["heterostructure"])
    dz, refine = float(full["heterostructure"]["dz_nm"]), full["poisson"]["lateral_refine"]
    for name in ("model", "experimental"):
        spec = full["designs"][name]
        paths = {k: str(resolve_path(spec[k])) for k in ("image", "legend") if k in spec}
        files = read_design_files(spec, paths)
        nodes = build_design(spec, full["grid"], **files).grid
        solve = [unit_potentials_at(build_design(spec, full["grid"], refine=r, **files),
                                    het.grid(dz).refined(split), nodes, workers=2)
                 for r, split in ((refine, 1), (2 * refine, 1), (refine, 2))]
        expected = extrapolated(*solve)
        got = io.load(tmp_path / RESULTS / name / "unit_potentials.nc")
        assert "richardson" in got.attrs
        np.testing.assert_allclose(got["phi"].values, expected["phi"].values, atol=1e-8)
        assert np.abs(got["phi"].values - solve[0]["phi"].values).max() > 1e-4
    # The convergence study's t_richardson is the t of the workflow's own unit potentials.
    study = io.load(tmp_path / RESULTS / "model" / "poisson_convergence.nc")
    assert study.attrs["workflow_potentials"] == "richardson"
    assert "t_patch" not in study
    tables = full["designs"]["model"]["tables"]
    design = io.load(tmp_path / RESULTS / "model" / "design.nc")
    unit = io.load(tmp_path / RESULTS / "model" / "unit_potentials.nc")
    settings = HubbardSettings.from_config({**full["hubbard"], "coulomb": "fourier"})
    material = Material.from_config(full["material"])
    for case, b in enumerate(tables["convergence_barrier_V"]):
        voltages = design_record(design).voltages({**tables["voltages_V"],
                                                   tables["barrier_gate"]: b})
        w = potential_at_pitch(unit, voltages, centres_nm=design["dot_centre_nm"].values,
                               material=material, margin_nm=settings.margin_nm)
        hp = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=material,
                                settings=settings)
        assert float(study.t_richardson[case]) == hp.t_meV[0, 1]


@pytest.mark.parametrize("study", ["tiny", "plaq"])
def test_qdlib_tune_knows_the_provenance_the_rules_write(workdir, study):
    """Every input file of a study, as the workflow wrote it, matches the slices of its
    config that `qdlib tune` compares (qdlib.tuning.input_provenance): a rule and that
    module drifting apart fails here, before it refuses a good run."""
    from qdlib.cli import study_files
    from qdlib.config import load
    from qdlib.tuning.input_provenance import first_difference

    config = load(TEST_CONFIG)
    files = study_files(config, study, workdir / RESULTS)
    design = config["bo"]["studies"][study]["design"]
    assert first_difference(files, config, design) is None
    # and one changed slice is found
    config["poisson"]["rtol"] = 1e-9
    assert first_difference(files, config, design)[1] == "poisson.rtol"
