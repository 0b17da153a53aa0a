"""The qdlib command line."""

import yaml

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
    config = str(PROJECT_ROOT / "config" / "test.yaml")
    assert main(["tune", config, "--study", "tiny", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "svm.joblib" in err and "snakemake --cores 2" in err
    assert main(["tune", config, "--study", "nope", "--results", str(tmp_path)]) == 2
    assert "no study 'nope'" in capsys.readouterr().err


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
