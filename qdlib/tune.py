"""One configured two-dot study, shared by the ``bo_study`` rule and ``qdlib tune``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import xarray as xr
from threadpoolctl import threadpool_limits

from qdlib import bo
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.objective import DotArray, HubbardSettings, TwoDotObjective
from qdlib.svm import VoltageFilter


def warm_start_points(
    trainset: xr.Dataset, *, n: int, label: str, pitch_nm: float, seed: int
) -> list[dict[str, float]]:
    """``n`` accepted training samples (seeded choice) as start-up trials at ``pitch_nm``.

    The training set is labelled at the nominal geometry, so its accepted voltages are
    accepted X at the nominal pitch: known feasible points to start the GP from.
    """
    accepted = np.flatnonzero(trainset[f"label_{label}"].values == 1)
    if n == 0 or accepted.size == 0:
        return []
    rng = np.random.default_rng(seed)
    rows = rng.choice(accepted, size=min(n, accepted.size), replace=False)
    gates = [str(g) for g in trainset["gate"].values]
    return [
        {
            **dict(zip(gates, trainset["voltage"].values[r].tolist(), strict=True)),
            bo.PITCH: float(pitch_nm),
        }
        for r in np.sort(rows)
    ]


def nominal_pitch_nm(spec: Mapping[str, Any], centres_nm: Any, bounds_nm: Any) -> float:
    """Pitch of the design as drawn (model: ``pitch_nm``; else the dot distance), in bounds."""
    pitch = (
        float(spec["pitch_nm"])
        if spec["kind"] == "model"
        else float(np.linalg.norm(np.diff(np.asarray(centres_nm)[:2], axis=0)))
    )
    return float(np.clip(pitch, *bounds_nm))


def tune_study(
    unit: xr.Dataset,
    centres_nm: Any,
    model: VoltageFilter,
    *,
    config: Mapping[str, Any],
    study: str,
    mode: str,
    seed: int,
    storage: str | Path,
    trainset: xr.Dataset | None = None,
    progress: bool = False,
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """Run (or resume) study ``study`` of a validated ``config`` in one mode and seed.

    With ``trainset`` and ``bo.warm_start_trials > 0`` the first trials are accepted
    training samples (:func:`warm_start_points`). Returns the Optuna study, its trials as a
    Dataset and the JSON-able summary.
    """
    study_cfg = config["bo"]["studies"][study]
    cfg = config["bo"]
    spec = config["designs"][study_cfg["design"]]
    window, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
    low, high = config["trainset"]["bounds_V"]
    dots = DotArray(
        unit=unit,
        tuned=tuple(window),
        fixed_V=fixed,
        centres_nm=centres_nm,
        bounds_V=(low, high),
        material=Material.from_config(config["material"]),
        hubbard=HubbardSettings.from_config(config["hubbard"]),
        seed=seed,
    )
    space = bo.SearchSpace(
        gates=tuple(window),
        low_V=(low,) * len(window),
        high_V=(high,) * len(window),
        pitch_nm=tuple(cfg["pitch_bounds_nm"]),
    )
    U_target = study_cfg["U_target_meV"]
    initial = []
    if trainset is not None:
        if [str(g) for g in trainset["gate"].values] != list(window):
            raise ValueError(
                f"the training set's gates {list(trainset['gate'].values)} are not "
                f"the window {window}"
            )
        label = "strict" if config["labels"]["strict"] else "paper"
        initial = warm_start_points(
            trainset,
            n=int(cfg["warm_start_trials"]),
            label=label,
            seed=seed,
            pitch_nm=nominal_pitch_nm(spec, centres_nm, cfg["pitch_bounds_nm"]),
        )
    with threadpool_limits(limits=1):  # a fixed thread count keeps GP trajectories reproducible
        result = bo.run_study(
            TwoDotObjective(dots=dots, svm=model),
            space=space,
            n_trials=int(cfg["n_trials"]),
            t_target_meV=float(study_cfg["t_target_meV"]),
            seed=seed,
            storage=cfg["storage"] or storage,
            study_name=f"{study}-{mode}-s{seed}",
            mode=mode,
            tolerance=float(cfg["tolerance"]),
            U_target_meV=U_target,
            sampler=study_cfg["sampler"],
            n_startup_trials=int(cfg["n_startup_trials"]),
            stop_on_target=U_target is None,
            initial_points=initial,
            penalty_slope=float(cfg["penalty_slope"]),
            progress=progress,
        )
    tol = float(cfg["tolerance"])
    return (
        result,
        bo.study_dataset(result, tolerance=tol, U_target_meV=U_target),
        bo.study_summary(result, tolerance=tol, U_target_meV=U_target),
    )
