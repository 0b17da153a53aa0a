"""Whether a study's input files were made by this config: their provenance against its slices.

The workflow's rules write each file's provenance from the config slices they read
(``workflow/rules``); :func:`made_with` gives the same slices of a config for a design's
design record, unit potentials, training set, SVM, pitch stack and lattice table, and
:func:`first_difference` the first key
where files on disk say otherwise. ``qdlib tune --results`` points at files the workflow made,
perhaps with another config: it refuses those rather than tune one device on another's inputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qdlib import io
from qdlib.config import design_hubbard
from qdlib.layouts.design import all_designs, geometry_spec, pitch_designs
from qdlib.states.svm import svm_slices
from qdlib.states.trainset import trainset_slices

__all__ = ["first_difference", "made_with"]


def made_with(config: Mapping[str, Any], design: str) -> dict[str, dict[str, Any]]:
    """The provenance items the workflow records, under ``config``, for ``design``'s files,
    by :meth:`~qdlib.tuning.studies.StudyInputs.read` keyword: ``design`` (rule ``design``:
    the geometry, grid, layer stack and Poisson refinement), ``unit`` (rule
    ``unit_potentials``: the ``poisson`` block), ``trainset``
    (:func:`~qdlib.states.trainset.trainset_slices`), ``svm_model`` (rule ``svm``, in its
    ``svm_metrics.json``: :func:`~qdlib.states.svm.svm_slices`), ``stack`` (rule
    ``pitch_stack``: the pitches solved) and ``table`` (rule ``hubbard_lattice``)."""
    spec = all_designs(config)[design]
    items = {
        "design": {
            "design": geometry_spec(spec),
            "grid": config["grid"],
            "heterostructure": config["heterostructure"],
            "poisson_refine": config["poisson"]["lateral_refine"],
        },
        "unit": {"poisson": config["poisson"]},
        "trainset": trainset_slices(config),
        "svm_model": svm_slices(config),
    }
    if design in config["designs"]:
        items["stack"] = {"pitches": list(pitch_designs(design, spec, config["bo"]))}
        if spec.get("lattice_table"):
            items["table"] = {"table": spec["lattice_table"],
                              "hubbard": design_hubbard(config, design),
                              "bounds_V": list(config["trainset"]["bounds_V"])}
    return items


def first_difference(
    files: Mapping[str, str | os.PathLike], config: Mapping[str, Any], design: str
) -> tuple[str, str, tuple[Any, Any]] | None:
    """``(file, dotted key, (on disk, this config))`` of the first of ``files`` (by keyword,
    as :func:`made_with`; others are not checked) whose provenance differs from ``config``'s
    slices, or ``None``. A file without provenance differs at ``provenance``."""
    for key, items in made_with(config, design).items():
        if key not in files:
            continue
        path, old = _stored(key, Path(files[key]))
        if old is None:
            return str(path), "provenance", ("missing", "recorded")
        diff = io.differences({k: old.get(k) for k in items}, json.loads(io.provenance(**items)))
        diff.pop("qdlib_version", None)
        if diff:
            name, values = next(iter(diff.items()))
            return str(path), name, values
    return None


def _stored(key: str, path: Path) -> tuple[Path, dict[str, Any] | None]:
    """Where a file's provenance is kept, and what it says (None: nothing)."""
    if key == "svm_model":  # a joblib model: its record is in the metrics beside it
        metrics = path.with_name("svm_metrics.json")
        if not metrics.is_file():
            return metrics, None
        return metrics, json.loads(metrics.read_text()).get("provenance")
    stored = io.read_attrs(path).get("provenance")
    return path, json.loads(stored) if stored else None
