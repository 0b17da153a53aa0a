"""The qdlib command line."""

import json
from pathlib import Path

import pytest
import yaml
from test_study_digest import touch_data, write_tiny_inputs

from qdlib import io
from qdlib.cli import main
from qdlib.config import PROJECT_ROOT


def test_validate(capsys, tmp_path):
    assert main(["validate", str(PROJECT_ROOT / "config" / "test.yaml")]) == 0
    assert "valid" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"grid": {"spacing_nm": "fine"}}))
    assert main(["validate", str(bad)]) == 2
    assert "config error at 'grid.spacing_nm'" in capsys.readouterr().err


def test_tune_needs_the_workflow_outputs(tmp_path, capsys):
    config = str(PROJECT_ROOT / "config" / "test.yaml")  # run.name: test
    results = tmp_path / "results" / "test"
    assert main(["tune", config, "--study", "tiny", "--results", str(results)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"qdlib: missing {results}/model/unit_potentials.nc, ")
    assert ("snakemake results/test/model/svm.joblib "
            "results/test/model/unit_potentials_vs_pitch.nc --cores 2 ") in err
    assert f"{results}/model/unit_potentials_vs_pitch.nc" in err  # the pitch stack
    assert f"--directory {tmp_path} --configfile {config}`, then rerun\n" in err
    # a results folder the workflow cannot write: make it where it can, then point there
    assert main(["tune", config, "--study", "tiny", "--results", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"--directory {tmp_path / 'out'} " in err
    assert f"then rerun with --results {tmp_path / 'out' / 'results' / 'test'}\n" in err
    assert not any(tmp_path.iterdir())
    assert main(["tune", config, "--study", "nope", "--results", str(tmp_path)]) == 2
    assert "no study 'nope'" in capsys.readouterr().err


def test_tune_of_an_array_study_needs_the_lattice_table_not_an_svm(tmp_path, capsys):
    config = str(PROJECT_ROOT / "config" / "test.yaml")
    assert main(["tune", config, "--study", "plaq", "--mode", "constraint",
                 "--results", str(tmp_path / "results" / "test")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path}/results/test/plaquette/hubbard_lattice.nc" in err and "svm" not in err
    assert "snakemake results/test/plaquette/hubbard_lattice.nc --cores 2 " in err


def test_tune_of_a_named_run_reads_its_own_folder(tmp_path, capsys, monkeypatch):
    named = tmp_path / "named.yaml"
    config = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    named.write_text(yaml.safe_dump({**config, "run": {"name": "trial1"}}))
    monkeypatch.chdir(tmp_path)
    assert main(["tune", str(named), "--study", "tiny"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qdlib: missing results/trial1/model/unit_potentials.nc, ")
    assert "snakemake results/trial1/model/svm.joblib results/trial1/model/unit_" in err
    assert not any(p.name != "named.yaml" for p in tmp_path.iterdir())


def test_validate_prints_the_effective_config(capsys):
    assert main(["validate", str(PROJECT_ROOT / "config" / "test.yaml"), "--print"]) == 0
    config = yaml.safe_load(capsys.readouterr().out)
    assert config["seed"] == 1 and config["bo"]["tolerance"] == 0.01  # a filled-in default


def test_validate_runs_the_semantic_checks(capsys, tmp_path):
    config = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    config["bo"]["studies"]["tiny"]["design"] = "nope"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(config))
    assert main(["validate", str(bad)]) == 2
    assert "config error at 'bo.studies.tiny.design'" in capsys.readouterr().err


# --- qdlib tune refuses what would corrupt ---------------------------------------------------


def tiny_config(tmp_path, **bo) -> str:
    """config/test.yaml with a study of 3 random trials on Fourier Coulomb integrals."""
    config = yaml.safe_load((PROJECT_ROOT / "config" / "test.yaml").read_text())
    del config["designs"]["experimental"]
    config["hubbard"] = {"coulomb": "fourier", "margin_nm": 80.0}
    config["labels"] = {"label": "strict"}  # the tiny synthetic training set has no model label
    # The synthetic inputs are one geometry (no pitch stack): pitch by translation.
    config["bo"] |= {"n_trials": 3, "n_startup_trials": 2, "warm_start_trials": 1,
                     "pitch_method": "translation", **bo}
    config["bo"]["studies"]["tiny"] |= {"n_trials": 3, "sampler": "random"}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(config))
    return str(path)


def write_inputs(results: Path, config: str) -> dict[str, Path]:
    """The tiny synthetic inputs of a study of ``config``'s model design, under ``results``,
    with the provenance the workflow's rules would write under ``config``."""
    from qdlib.config import load
    from qdlib.tuning.input_provenance import made_with

    files = write_tiny_inputs(results / "model")
    for key, items in made_with(load(config), "model").items():
        if key not in files:
            continue
        if key == "svm_model":  # the svm rule's record, in the metrics beside the model
            metrics = files[key].with_name("svm_metrics.json")
            metrics.write_text(json.dumps({"provenance": json.loads(io.provenance(**items))}))
            continue
        ds = io.load(files[key])
        ds.attrs["provenance"] = io.provenance(**items)
        files[key].unlink()
        ds.to_netcdf(files[key])
    return files


def mtimes(folder):
    return {p: p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n-trials", "0"], "argument --n-trials: must be an integer >= 1, got '0'"),
        (["--n-trials", "-2"], "argument --n-trials: must be an integer >= 1, got '-2'"),
        (["--seed", "-3"], "argument --seed: must be an integer in [0, 4294967295], got '-3'"),
        (["--seed", "x"], "argument --seed: must be an integer, got 'x'"),
    ],
)
def test_tune_refuses_bad_counts_and_seeds(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["tune", str(PROJECT_ROOT / "config" / "test.yaml"), "--study", "tiny",
              "--results", str(tmp_path), *args])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_tune_refuses_a_storage_it_cannot_open(tmp_path, capsys):
    url = "postgresql+psycopg://nobody:pw@127.0.0.1:1/x"  # valid, but no server there
    config = tiny_config(tmp_path, storage=url)
    results = tmp_path / "results"
    write_inputs(results, config)
    before = mtimes(tmp_path)
    assert main(["tune", config, "--study", "tiny", "--results", str(results)]) == 2
    err = capsys.readouterr().err
    shown = "postgresql+psycopg://nobody:***@127.0.0.1:1/x: "
    assert err.startswith(f"qdlib: bo.storage: cannot connect to {shown}")
    assert err.count("\n") == 1
    assert main(["validate", config]) == 0  # the URL is fine; only --connect tries the server
    capsys.readouterr()
    assert main(["validate", config, "--connect"]) == 2
    assert capsys.readouterr().err.startswith(f"qdlib: bo.storage: cannot connect to {shown}")
    assert "pw" not in err and "Traceback" not in err
    assert mtimes(tmp_path) == before


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("foo://bar", "SQLAlchemy has no database dialect 'foo'"),
        ("not a url", "'not a url' is neither a URL nor journal:PATH"),
        ("mysql://x", "the driver of mysql is not installed"),
        ("sqlite://", "an in-memory SQLite storage is not shared between jobs"),
        ("sqlite:////nonexistent/dir/x.db",
         "the SQLite file's folder /nonexistent/dir does not exist"),
        ("journal:/nonexistent/dir/j.log",
         "the journal file's folder /nonexistent/dir does not exist"),
    ],
)
def test_a_bad_storage_is_a_config_error_and_nothing_is_written(url, problem, tmp_path,
                                                                capsys, monkeypatch):
    config = tiny_config(tmp_path, storage=url)
    monkeypatch.chdir(tmp_path)
    before = mtimes(tmp_path)
    assert main(["validate", config]) == 2
    assert f"config error at 'bo.storage': {problem}" in capsys.readouterr().err
    assert main(["tune", config, "--study", "tiny"]) == 2
    assert f"config error at 'bo.storage': {problem}" in capsys.readouterr().err
    assert mtimes(tmp_path) == before and not Path("/nonexistent").exists()


def test_tune_refuses_results_of_another_config(tmp_path, capsys):
    results = tmp_path / "results"
    config = tiny_config(tmp_path)
    inputs = write_inputs(results, config)
    tune = ["tune", config, "--study", "tiny", "--results", str(results)]
    assert main(tune) == 0
    stem = results / "model" / "bo" / "tiny-penalty-s0"
    assert io.load(stem.with_suffix(".nc")).sizes["trial"] == 3
    capsys.readouterr()
    # the same config resumes; --n-trials extends the study
    assert main([*tune, "--n-trials", "4"]) == 0
    assert io.load(stem.with_suffix(".nc")).sizes["trial"] == 4
    before = mtimes(results)
    # another target |t|: the results on disk say so, and nothing is written
    other = yaml.safe_load(Path(config).read_text())
    other["bo"]["studies"]["tiny"]["t_target_meV"] = 0.4
    Path(config).write_text(yaml.safe_dump(other))
    capsys.readouterr()
    assert main(tune) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"qdlib: {stem}.nc was made by another config or on other inputs " in err
    assert "study.t_target_meV: 0.5 -> 0.4" in err
    assert f"rm {stem}.nc {stem}.json {stem}.db" in err
    assert mtimes(results) == before
    # without the dataset, the study database refuses the same way
    stem.with_suffix(".nc").unlink()
    before = mtimes(results)
    assert main(tune) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "t_target_meV: [0.5] -> [0.4]" in err
    assert f"delete {stem}.db (the study's SQLite file)" in err
    assert mtimes(results) == before
    # other physics: one changed byte of the unit potentials is named
    other["bo"]["studies"]["tiny"]["t_target_meV"] = 0.5
    Path(config).write_text(yaml.safe_dump(other))
    touch_data(inputs["unit"])
    before = mtimes(results)
    assert main(tune) == 2
    err = capsys.readouterr().err
    assert "inputs.files.unit: " in err and err.count("\n") == 1
    assert mtimes(results) == before


@pytest.mark.parametrize(
    ("key", "value", "shown"),
    [
        (("grid", "spacing_nm"), 5.0, "design.nc was made by another config (grid.spacing_nm: "
                                      "10.0 -> 5.0)"),
        (("trainset", "bounds_V"), [-2.0, 2.0], "trainset.nc was made by another config "
                                                "(trainset.bounds_V: [-1.0, 2.0] -> [-2.0, 2.0])"),
        (("poisson", "lateral_refine"), 1, "design.nc was made by another config "
                                           "(poisson_refine: 2 -> 1)"),
        (("svm", "C_grid"), [1.0], "svm_metrics.json was made by another config "
                                   "(svm.C_grid: [100.0, 10000.0] -> [1.0])"),
        (("labels", "label"), "paper", "svm_metrics.json was made by another config "
                                       "(label: \"strict\" -> \"paper\")"),
    ],
)
def test_tune_refuses_inputs_made_by_another_config(key, value, shown, tmp_path, capsys):
    results = tmp_path / "results"
    write_inputs(results, tiny_config(tmp_path))
    other = yaml.safe_load((tmp_path / "tiny.yaml").read_text())
    other.setdefault(key[0], {})[key[1]] = value
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(other))
    before = mtimes(tmp_path)
    assert main(["tune", str(path), "--study", "tiny", "--results", str(results)]) == 2
    err = capsys.readouterr().err
    assert f"qdlib: {results / 'model' / shown}" in err and err.count("\n") == 1
    assert f"--configfile {path}`" in err  # the command that remakes them
    assert mtimes(tmp_path) == before


def test_tune_to_no_more_trials_than_done_changes_nothing_and_says_so(tmp_path, capsys):
    results = tmp_path / "results"
    config = tiny_config(tmp_path)
    write_inputs(results, config)
    tune = ["tune", config, "--study", "tiny", "--results", str(results)]
    assert main(tune) == 0
    capsys.readouterr()
    before = mtimes(tmp_path)
    stem = results / "model" / "bo" / "tiny-penalty-s0"
    for extra in ([], ["--n-trials", "3"], ["--n-trials", "2"]):
        assert main([*tune, *extra]) == 0
        err = capsys.readouterr().err
        assert f"qdlib: {stem}.nc holds 3 trials, at least the " in err
        assert "nothing to do (give --n-trials above 3 to extend it)" in err
    assert mtimes(tmp_path) == before


def test_ctrl_c_of_tune_is_one_line_and_the_same_command_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    results = tmp_path / "results"
    config = tiny_config(tmp_path)
    other = yaml.safe_load(Path(config).read_text())
    other["bo"]["studies"]["tiny"]["n_trials"] = 400  # long enough to be interrupted
    other["bo"]["n_trials"] = 400
    Path(config).write_text(yaml.safe_dump(other))
    write_inputs(results, config)
    cmd = [sys.executable, "-m", "qdlib.cli", "tune", config, "--study", "tiny",
           "--results", str(results)]
    db = results / "model" / "bo" / "tiny-penalty-s0.db"
    # SIGINT as a terminal's Ctrl-C finds it: a background job (CI scripts run so) inherits
    # it ignored, and Python then never raises KeyboardInterrupt.
    tune = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    import optuna
    from optuna.trial import TrialState

    def done() -> int:
        if not db.exists():
            return 0
        try:
            study = optuna.load_study(study_name="tiny-penalty-s0", storage=f"sqlite:///{db}")
        except KeyError:  # the tables are there, the study not yet
            return 0
        return len(study.get_trials(states=(TrialState.COMPLETE,)))

    deadline = time.monotonic() + 300
    while done() < 2:  # some trials in, whatever the machine's load
        assert tune.poll() is None and time.monotonic() < deadline, tune.communicate()
        time.sleep(0.2)
    tune.send_signal(signal.SIGINT)
    _, err = tune.communicate(timeout=120)
    assert tune.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    assert err.rstrip().splitlines()[-1] == ("qdlib: interrupted; rerun the same command to "
                                             "resume")
    kept = done()
    assert kept >= 2
    resumed = subprocess.run([*cmd, "--n-trials", str(kept + 1)], capture_output=True,
                             text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert io.load(db.with_suffix(".nc")).sizes["trial"] == kept + 1


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("postgresql+psycopg//u:S3CRETpw@localhost/db", "'postgresql+psycopg//u:***@localhost/db'"),
        ("journal:", "the journal file '.' is a folder"),
        ("sqlite:////tmp", "the SQLite file '/tmp' is a folder"),
        ("sqlite:////etc/passwd", "/etc/passwd is not an SQLite database"),
    ],
)
def test_storage_problems_hide_the_password_and_name_unusable_files(url, shown, tmp_path,
                                                                   capsys):
    config = tiny_config(tmp_path, storage=url)
    assert main(["validate", config]) == 2
    err = capsys.readouterr().err
    assert shown in err and "S3CRET" not in err


@pytest.mark.parametrize("url", ["postgresql+psycopg://u:S3CRET@pw@127.0.0.1:1/db",
                                 "postgresql+psycopg://u@127.0.0.1:1/db?password=S3CRET"])
def test_a_password_is_hidden_when_the_server_is_not_there(url, tmp_path, capsys):
    assert main(["validate", tiny_config(tmp_path, storage=url), "--connect"]) == 2
    err = capsys.readouterr().err
    assert "cannot connect to" in err and "S3CRET" not in err


def test_where_a_study_lives_is_not_in_its_provenance():
    from qdlib.tuning.studies import study_provenance

    bo = {"n_trials": 3, "storage": "postgresql+psycopg://u:S3CRET@h/db", "heartbeat_s": 60,
          "studies": {}}
    text = study_provenance({}, study={}, bo=bo, bounds_V=[0, 1], label="strict",
                            mode="penalty", seed=0)
    assert "S3CRET" not in text and "heartbeat_s" not in text and '"n_trials": 3' in text
