"""One configured two-dot study, shared by the ``bo_study`` rule and ``qdlib tune``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import optuna
import xarray as xr
from threadpoolctl import threadpool_limits

from qdlib import bo
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.objective import DotArray, HubbardSettings, TwoDotObjective
from qdlib.svm import VoltageFilter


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
    progress: bool = False,
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """Run (or resume) study ``study`` of a validated ``config`` in one mode and seed.

    Returns the Optuna study, its trials as a Dataset and the JSON-able summary.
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
            progress=progress,
        )
    tol = float(cfg["tolerance"])
    return (
        result,
        bo.study_dataset(result, tolerance=tol, U_target_meV=U_target),
        bo.study_summary(result, tolerance=tol, U_target_meV=U_target),
    )
