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
