"""Where a run writes: named runs, the default run's folder, and what no two runs share."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from qdlib.config import PROJECT_ROOT, ConfigError, derived_run_name, effective, load, read

TEST_CONFIG = PROJECT_ROOT / "config" / "test.yaml"
DEFAULT = read(PROJECT_ROOT / "config" / "config.yaml")


def write(folder: Path, name: str, config: dict) -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(config))
    return path


def test_only_the_default_config_is_the_default_run(tmp_path):
    assert load()["run"]["name"] == ""
    assert load(PROJECT_ROOT / "config" / "config.yaml")["run"]["name"] == ""
    # run.baselines adds studies to the default run (make baselines)
    assert load(PROJECT_ROOT / "config" / "baselines.yaml")["run"]["name"] == ""
    # a default restated is still the default run
    assert load(write(tmp_path, "same.yaml", {"seed": DEFAULT["seed"]}))["run"]["name"] == ""
    # anything else: the first file that sets more than `run` names it
    partial = write(tmp_path, "my.seed3.yaml", {"seed": DEFAULT["seed"] + 3})
    assert load(partial)["run"]["name"] == "my-seed3"
    assert load(PROJECT_ROOT / "config" / "baselines.yaml", partial)["run"]["name"] == "my-seed3"
    # a stem that is a folder of the default run (a design) is not taken
    assert load(write(tmp_path, "model.yaml", {"seed": 7}))["run"]["name"] == "model-run"
    # a name given is kept
    named = write(tmp_path, "x.yaml", {"seed": 7, "run": {"name": "mine"}})
    assert load(named)["run"]["name"] == "mine"


def test_a_config_of_values_alone_gets_a_stable_name_of_its_settings():
    names = {effective({"seed": 5})["run"]["name"] for _ in range(2)}
    assert len(names) == 1 and names.pop().startswith("custom-")
    assert effective({"seed": 5})["run"]["name"] != effective({"seed": 6})["run"]["name"]
    merged = {**DEFAULT, "seed": 5}
    assert derived_run_name(merged, DEFAULT) == effective({"seed": 5})["run"]["name"]


@pytest.mark.parametrize("name", ["model", "plaquette", "chain3", "figures"])
def test_a_run_named_like_a_folder_of_the_default_run_is_refused(name, tmp_path):
    with pytest.raises(ConfigError, match=rf"config error at 'run.name': the run would write "
                                          rf"results/{name}/, a folder of the default run"):
        load(write(tmp_path, "x.yaml", {"run": {"name": name}}))


def test_a_design_named_like_the_figures_folder_is_refused(tmp_path):
    config = yaml.safe_load(TEST_CONFIG.read_text())
    config["designs"]["figures"] = config["designs"].pop("experimental")
    with pytest.raises(ConfigError, match=r"config error at 'designs\.figures': results/figures/"):
        load(write(tmp_path, "x.yaml", config))


# Every file a dry run of the workflow plans: outputs, logs, benchmark records and the
# studies' databases (a param: Snakemake must not delete it). Snakemake's API has no public
# view of a job's params, hence the workflow object behind the DAG.
PLANNED = """
import json, sys
from pathlib import Path
from snakemake.api import SnakemakeApi
from snakemake.settings.types import ConfigSettings, DAGSettings, OutputSettings, ResourceSettings

workdir, configfile = Path(sys.argv[1]), Path(sys.argv[2])
with SnakemakeApi(OutputSettings(quiet={"all"})) as api:
    dag = api.workflow(
        resource_settings=ResourceSettings(cores=1),
        config_settings=ConfigSettings(configfiles=[configfile]),
        snakefile=Path(sys.argv[3]), workdir=workdir,
    ).dag(dag_settings=DAGSettings())
    dag.execute_workflow(executor="dryrun")
    jobs = []
    for job in dag.workflow_api._workflow.dag.jobs:
        paths = [*job.output, *job.log, *([job.benchmark] if job.benchmark else [])]
        database = getattr(job.params, "database", None)
        jobs.append({"files": [str(p) for p in paths], "database": database})
print("PLANNED" + json.dumps(jobs))
"""


def planned(workdir: Path, configfile: Path) -> list[dict]:
    run = subprocess.run(
        [sys.executable, "-c", PLANNED, str(workdir), str(configfile),
         str(PROJECT_ROOT / "Snakefile")],
        capture_output=True, text=True, timeout=600, check=False,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.split("PLANNED", 1)[1])


@pytest.mark.workflow
def test_two_named_runs_and_the_test_run_never_share_a_file(tmp_path):
    config = yaml.safe_load(TEST_CONFIG.read_text())
    runs = {"test": TEST_CONFIG}
    for name in ("a", "b"):
        runs[name] = write(tmp_path, f"{name}.yaml", {**config, "run": {"name": name}})
    files = {}
    for name, path in runs.items():
        jobs = planned(tmp_path, path)
        databases = [job["database"] for job in jobs if job["database"]]
        assert len(databases) == 4  # the two tiny studies, the plaquette's and the chain's
        for database in databases:
            assert database.startswith(f"results/{name}/"), database
        files[name] = {f for job in jobs for f in job["files"]} | set(databases)
        roots = (f"results/{name}/", f"logs/{name}/", f"benchmarks/out/{name}/")
        assert all(f.startswith(roots) for f in files[name]), sorted(files[name])[:5]
    assert not files["a"] & files["b"] and not files["a"] & files["test"]
    assert not files["b"] & files["test"]


def test_the_default_config_file_and_execution_settings_do_not_name_a_run(tmp_path):
    seed3 = write(tmp_path, "seed3.yaml", {"seed": 3})
    default = PROJECT_ROOT / "config" / "config.yaml"
    assert load(default, seed3)["run"]["name"] == "seed3"  # not "config"
    # where the studies live and how many threads solve: still the default run
    scale = write(tmp_path, "scale.yaml", {"bo": {"storage": f"journal:{tmp_path}/j.log",
                                                  "heartbeat_s": 30},
                                           "poisson": {"workers": 1}})
    assert load(scale)["run"]["name"] == ""


@pytest.mark.parametrize("name", ["model-p0", "model-a1", "Model", "FIGURES"])
def test_derived_design_folders_and_case_folds_are_taken_too(name, tmp_path):
    with pytest.raises(ConfigError, match=r"config error at 'run\.name'"):
        load(write(tmp_path, "x.yaml", {"run": {"name": name}}))
    assert load(write(tmp_path, f"{name}.yaml", {"seed": 9}))["run"]["name"] == f"{name}-run"


def test_a_folder_named_after_one_file_refuses_another_file_of_that_name(tmp_path, capsys):
    from qdlib.cli import main
    from qdlib.run_checks import check_claim, claim_folder

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = (write(tmp_path / d, "seed3.yaml", {"seed": 3}) for d in "ab")
    folder = tmp_path / "results" / "seed3"
    assert check_claim(folder, a) is None  # a new folder
    claim_folder(folder, a)
    assert check_claim(folder, a) is None  # its own
    problem = check_claim(folder, b)
    assert problem.startswith(f"{folder} holds the run of {a}") and f"give {b} its own" in problem
    assert main(["tune", str(b), "--study", "model", "--results", str(folder)]) == 2
    assert capsys.readouterr().err.startswith(f"qdlib: run.name: {folder} holds the run of {a}")


@pytest.mark.workflow
def test_snakemake_refuses_another_files_run_in_a_named_folder(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    config = yaml.safe_load(TEST_CONFIG.read_text())
    del config["run"]  # named after its file: seed3
    a, b = (write(tmp_path / d, "seed3.yaml", config) for d in "ab")
    work = tmp_path / "work"

    def snakemake(configfile: Path, *flags: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "snakemake", "results/seed3/model/design.nc", "--cores", "1",
             "--snakefile", str(PROJECT_ROOT / "Snakefile"), "--directory", str(work), *flags,
             "--configfile", str(configfile)],
            capture_output=True, text=True, timeout=600, check=False)

    first = snakemake(a)
    assert first.returncode == 0, first.stderr[-2000:]
    assert (work / "results" / "seed3" / ".named-after").read_text().strip() == str(a)
    other = snakemake(b, "-n")
    assert other.returncode != 0
    assert f"results/seed3/ holds the run of {a}" in other.stdout + other.stderr
    assert snakemake(a, "-n").returncode == 0
