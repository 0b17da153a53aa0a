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
