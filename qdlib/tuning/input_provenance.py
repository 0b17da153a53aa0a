"""Whether a study's input files were made by this config: their provenance against its slices.

The workflow's rules write each file's provenance from the config slices they read
(``workflow/rules``); :func:`made_with` gives the same slices of a config for a design's
design record, unit potentials and training set, and :func:`first_difference` the first key
where files on disk say otherwise. ``qdlib tune --results`` points at files the workflow made,
perhaps with another config: it refuses those rather than tune one device on another's inputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

from qdlib import io
from qdlib.layouts.design import all_designs, geometry_spec
from qdlib.states.trainset import trainset_slices

__all__ = ["first_difference", "made_with"]


def made_with(config: Mapping[str, Any], design: str) -> dict[str, dict[str, Any]]:
    """The provenance items the workflow records, under ``config``, for ``design``'s files,
    by :meth:`~qdlib.tuning.studies.StudyInputs.read` keyword: ``design`` (rule ``design``:
    the geometry, grid, layer stack and Poisson refinement), ``unit`` (rule
    ``unit_potentials``: the ``poisson`` block) and ``trainset``
    (:func:`~qdlib.states.trainset.trainset_slices`)."""
    spec = all_designs(config)[design]
    return {
        "design": {
            "design": geometry_spec(spec),
            "grid": config["grid"],
            "heterostructure": config["heterostructure"],
            "poisson_refine": config["poisson"]["lateral_refine"],
        },
        "unit": {"poisson": config["poisson"]},
        "trainset": trainset_slices(config),
    }


def first_difference(
    files: Mapping[str, str | os.PathLike], config: Mapping[str, Any], design: str
) -> tuple[str, str, tuple[Any, Any]] | None:
    """``(file, dotted key, (on disk, this config))`` of the first of ``files`` (by keyword,
    as :func:`made_with`; others are not checked) whose provenance differs from ``config``'s
    slices, or ``None``. A file without provenance differs at ``provenance``."""
    for key, items in made_with(config, design).items():
        if key not in files:
            continue
        stored = io.read_attrs(files[key]).get("provenance")
        if not stored:
            return str(files[key]), "provenance", ("missing", "recorded")
        old = json.loads(stored)
        diff = io.differences({k: old.get(k) for k in items}, json.loads(io.provenance(**items)))
        diff.pop("qdlib_version", None)
        if diff:
            name, values = next(iter(diff.items()))
            return str(files[key]), name, values
    return None
