"""Checks of where a run writes: its name, the folders its designs take, its study storage.

Run by :func:`qdlib.config.validate` with the semantic checks of :mod:`qdlib.config_checks`,
so ``qdlib validate``, ``qdlib tune`` and the Snakefile refuse the same configs before any
job. A named run writes ``results/{run.name}/``, beside the default run's design folders: a
run named like one of them, or a design named like a folder every run writes, would mix two
runs' files.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qdlib.config_checks import Issue
from qdlib.io import read_yaml
from qdlib.tuning.storage import check_storage

__all__ = ["CLAIM_FILE", "check_claim", "check_run", "claim_folder"]

CLAIM_FILE = ".named-after"
"""In a run folder named after a config file: that file's absolute path."""


def check_run(config: Mapping[str, Any]) -> list[Issue]:
    """The issues of ``config``'s run name, folder names and ``bo.storage``."""
    from qdlib.config import DEFAULT_CONFIG_PATH, RESERVED_FOLDERS, default_run_folders

    issues = []
    taken = default_run_folders(read_yaml(DEFAULT_CONFIG_PATH))
    name = config["run"]["name"]
    if name.lower() in {folder.lower() for folder in taken}:  # one folder where case folds
        issues.append(Issue(
            "run.name", f"the run would write results/{name}/, a folder of the default "
            "run (its designs, chains and figures)",
            f"set run.name to another name (not one of {sorted(taken)})",
        ))
    for key in ("designs", "chains"):
        for clash in sorted(set(config[key]) & set(RESERVED_FOLDERS)):
            issues.append(Issue(f"{key}.{clash}", f"results/{clash}/ holds the run's figures",
                                "rename it"))
    storage = config["bo"]["storage"]
    if storage is not None and (problem := check_storage(storage)):
        issues.append(Issue("bo.storage", *problem))
    return issues


def check_claim(results: str | Path, source: str | Path) -> str | None:
    """Why the run named after the config file ``source`` must not write its folder
    ``results`` (``results/{run.name}/``): another file's run, of the same name, is there
    (``a/seed3.yaml`` and ``b/seed3.yaml``; ``my.cfg.yaml`` and ``my cfg.yaml``). None: the
    folder is new, or this file's."""
    claim = Path(results) / CLAIM_FILE
    if not claim.is_file():
        return None
    other = claim.read_text().strip()
    if other == str(Path(source).resolve()):
        return None
    return (f"{results} holds the run of {other}, named like this one after its file; fix: "
            f"give {source} its own run.name (or delete {results} to start it afresh)")


def claim_folder(results: str | Path, source: str | Path) -> None:
    """Mark ``results`` as the folder of the run named after ``source`` (:func:`check_claim`)."""
    Path(results).mkdir(parents=True, exist_ok=True)
    (Path(results) / CLAIM_FILE).write_text(f"{Path(source).resolve()}\n")
