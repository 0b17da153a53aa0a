"""What the results page reads of a run: its study and chain JSON files, the code's commit,
the config files, and the job benchmarks summed by rule kind."""

from __future__ import annotations

import csv
import json
import re
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "StudyFile",
    "benchmark_kind",
    "code_commit",
    "config_names",
    "job_times",
    "read_json",
    "read_study_files",
]


_STUDY_NAME = re.compile(
    r"^(?P<study>[A-Za-z][A-Za-z0-9]*)-(?P<mode>penalty|constraint)-s(?P<seed>[0-9]+)$"
)


def read_json(path: str | Path) -> Any:
    """The JSON document at ``path``, or None when there is no such file."""
    path = Path(path)
    return json.loads(path.read_text()) if path.is_file() else None


@dataclass(frozen=True)
class StudyFile:
    """One study seed's summary JSON (``{design}/bo/{study}-{mode}-s{seed}.json``)."""

    design: str
    study: str
    mode: str
    seed: int
    summary: Mapping[str, Any]

    @property
    def name(self) -> str:
        """``{study}-{mode}-s{seed}``."""
        return f"{self.study}-{self.mode}-s{self.seed}"


def read_study_files(
    results_dir: str | Path, names: Iterable[str] | None = None
) -> list[StudyFile]:
    """Every study seed's summary in ``results_dir``, sorted by design, study, mode, seed.

    Parameters
    ----------
    results_dir
        The run's results folder.
    names
        The design folders to read (default: all): a run's own designs, so that a study of
        another config left in the same folder does not show.

    Returns
    -------
    list of StudyFile
    """
    keep = None if names is None else set(names)
    out = []
    for path in sorted(Path(results_dir).glob("*/bo/*.json")):
        match = _STUDY_NAME.match(path.stem)
        design = path.parent.parent.name
        if match is None or (keep is not None and design not in keep):
            continue
        out.append(
            StudyFile(design, match["study"], match["mode"], int(match["seed"]),
                      json.loads(path.read_text()))
        )
    return sorted(out, key=lambda s: (s.design, s.study, s.mode, s.seed))


def per_design(
    results_dir: Path, filename: str, names: Iterable[str] | None
) -> dict[str, Path]:
    """``{design: path}`` of ``{design}/{filename}`` files present, sorted by design."""
    keep = None if names is None else set(names)
    found = sorted(Path(results_dir).glob(f"*/{filename}"))
    return {p.parent.name: p for p in found if keep is None or p.parent.name in keep}


def code_commit(directory: str | Path) -> str:
    """The git commit checked out in ``directory`` and whether its tracked files differ.

    Parameters
    ----------
    directory
        A folder of the workflow's source (the Snakefile's).

    Returns
    -------
    str
        ``"<40 hex digits>"``, with ``" (dirty: uncommitted changes)"`` when a tracked file
        differs from the commit; ``"unknown"`` outside a git checkout or without git.
    """
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=directory, capture_output=True, text=True,
            timeout=30, check=False,
        )
        if head.returncode != 0:
            return "unknown"
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=directory,
            capture_output=True, text=True, timeout=60, check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = head.stdout.strip()
    if status.returncode != 0:
        return f"{commit} (tree state unknown)"
    return f"{commit} (dirty: uncommitted changes)" if status.stdout.strip() else commit


def config_names(
    paths: Iterable[str | Path], overrides: Mapping[str, Any] | None = None
) -> list[str]:
    """How the page names a run's config: its files and any ``--config`` values.

    Parameters
    ----------
    paths
        The ``--configfile`` files, in order.
    overrides
        The ``--config`` values (key: value).

    Returns
    -------
    list of str
        Each file relative to the project (where inside it, else as given), then
        ``--config key=value`` per override.
    """
    from qdlib.config import PROJECT_ROOT

    out = []
    for path in paths:
        resolved = Path(path).resolve()
        inside = resolved.is_relative_to(PROJECT_ROOT)
        out.append(str(resolved.relative_to(PROJECT_ROOT) if inside else path))
    out += [f"--config {k}={v}" for k, v in (overrides or {}).items()]
    return out


_KIND_OF_STEM = {
    "design": "design",
    "unit_potentials": "Poisson (unit potentials)",
    "pitch_stack": "pitch stack",
    "trainset_shard": "training-set shards",
    "svm": "SVM",
    "learning_curve": "learning curve",
    "svm_vs_pitch": "SVM vs pitch",
    "hubbard_vs_pitch": "Hubbard tables",
    "hubbard_vs_barrier": "Hubbard tables",
    "hubbard_validation": "Hubbard tables",
    "hubbard_lattice": "Hubbard tables",
    "t_convergence": "convergence checks",
    "poisson_convergence": "convergence checks",
    "chain_bo": "chains",
}


_KIND_ORDER = [
    "design", "Poisson (unit potentials)", "pitch stack", "training-set shards", "SVM",
    "learning curve", "SVM vs pitch", "Hubbard tables", "convergence checks", "studies",
    "chains", "figures",
]


def benchmark_kind(relative: str | Path) -> str:
    """The kind of rule a benchmark file (relative to the benchmarks folder) records.

    ``{design}/bo/*.tsv``: studies; ``figures/*.tsv``: figures; ``{design}/{stem}.tsv`` by its
    stem (``trainset_shard_{k}``: training-set shards); any other: its stem.
    """
    parts = Path(relative).parts
    stem = Path(relative).stem
    if parts[0] == "figures":
        return "figures"
    if len(parts) > 2 and parts[-2] == "bo":
        return "studies"
    return _KIND_OF_STEM.get(re.sub(r"_[0-9]+$", "", stem), stem)


def job_times(
    benchmarks_dir: str | Path, names: Iterable[str] | None = None
) -> dict[str, tuple[int, float, float]]:
    """Wall time of the run's jobs per kind of rule, from Snakemake's benchmark files.

    Parameters
    ----------
    benchmarks_dir
        The run's benchmark records (``benchmarks/out/``): TSV files with an ``s`` column.
    names
        The design folders to count (default: all); ``figures/`` always counts.

    Returns
    -------
    dict
        ``{kind: (jobs, total seconds, longest job's seconds)}``, kinds in pipeline order.
    """
    root = Path(benchmarks_dir)
    keep = None if names is None else {*names, "figures"}
    found: dict[str, list[float]] = {}
    for path in sorted(root.rglob("*.tsv")):
        relative = path.relative_to(root)
        if keep is not None and relative.parts[0] not in keep:
            continue
        with path.open(newline="") as f:
            seconds = sum(float(row["s"]) for row in csv.DictReader(f, delimiter="\t")
                          if row.get("s") not in (None, "", "NA"))
        found.setdefault(benchmark_kind(relative), []).append(seconds)
    order = {kind: k for k, kind in enumerate(_KIND_ORDER)}
    kinds = sorted(found, key=lambda kind: (order.get(kind, len(order)), kind))
    return {kind: (len(found[kind]), sum(found[kind]), max(found[kind])) for kind in kinds}
