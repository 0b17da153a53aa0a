"""Checks of where a run writes: its name, the folders its designs take, its study storage.

Run by :func:`qdlib.config.validate` with the semantic checks of :mod:`qdlib.config_checks`,
so ``qdlib validate``, ``qdlib tune`` and the Snakefile refuse the same configs before any
job. A named run writes ``results/{run.name}/``, beside the default run's design folders: a
run named like one of them, or a design named like a folder every run writes, would mix two
runs' files.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from qdlib.config_checks import Issue
from qdlib.io import read_yaml
from qdlib.tuning.storage import check_storage

__all__ = ["check_run"]


def check_run(config: Mapping[str, Any]) -> list[Issue]:
    """The issues of ``config``'s run name, folder names and ``bo.storage``."""
    from qdlib.config import DEFAULT_CONFIG_PATH, RESERVED_FOLDERS, default_run_folders

    issues = []
    taken = default_run_folders(read_yaml(DEFAULT_CONFIG_PATH))
    name = config["run"]["name"]
    if name in taken:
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
