"""One configured two-dot study, shared by the ``bo_study`` rule and ``qdlib tune``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import xarray as xr
from threadpoolctl import threadpool_limits

from qdlib import bo
from qdlib.chain import StepStart
from qdlib.design import DesignRecord, design_record
from qdlib.material import Material
from qdlib.objective import DotArray, HubbardSettings, TwoDotObjective
from qdlib.svm import VoltageFilter


def tunnel_barrier_meV(trainset: xr.Dataset) -> np.ndarray:
    """Highest barrier a carrier in the deeper well of a pair must cross, per sample (meV).

    ``max_j (saddle_j - min(Vmin_j, Vmin_{j+1}))`` over the window's dot pairs: the pass
    height seen from the lower of the two well minima, so it grows with the barrier and with
    the detuning. In WKB ``log|t|`` falls like ``-sqrt(barrier)``; on the model design's
    accepted samples the two correlate at -0.92. NaN (a missing well) is ``+inf``.
    """
    wells = trainset["well_minimum"].values
    pair_floor = np.minimum(wells[:, :-1], wells[:, 1:])
    barrier = np.max(trainset["saddle"].values - pair_floor, axis=1)
    return np.where(np.isnan(barrier), np.inf, barrier)


def warm_start_points(
    trainset: xr.Dataset,
    *,
    n: int,
    label: str,
    pitch_nm: float,
    seed: int,
    lowest_barrier_fraction: float = 1.0,
) -> list[dict[str, float]]:
    """``n`` accepted training samples (seeded choice) as start-up trials at ``pitch_nm``.

    The training set is labelled at the nominal geometry, so its accepted voltages are
    accepted X at the nominal pitch: known feasible points to start the GP from. The choice
    is among the ``lowest_barrier_fraction`` of the accepted samples with the lowest
    :func:`tunnel_barrier_meV` (at least ``n`` of them; 1 takes any accepted sample). Why:
    most accepted samples are isolated dots behind barriers of 100 meV and more, with ``|t|``
    below 1e-10 meV, where the loss is flat at its ``t -> 0`` value and tells the GP nothing
    (model design: 21 of 479 accepted samples lie within a factor 2 of 0.8 meV; 7 of the 10
    with the lowest barrier do).
    """
    accepted = np.flatnonzero(trainset[f"label_{label}"].values == 1)
    keep = _share(lowest_barrier_fraction, accepted.size)
    rows = _draw_lowest(accepted, tunnel_barrier_meV(trainset)[accepted], n, keep, seed)
    return _window_points(trainset, trainset["voltage"].values[rows], pitch_nm)


def chain_warm_start(
    trainset: xr.Dataset,
    model: VoltageFilter,
    *,
    n: int,
    label: str,
    pitch_nm: float,
    seed: int,
    lowest_barrier_fraction: float = 1.0,
) -> StepStart:
    """First trials of every step of :func:`qdlib.chain.run_chain`, from a two-dot training set.

    Step 0 (``B0 P0 B1 P1 B2``, ``a_0``): accepted samples at ``pitch_nm``, drawn from the
    ``2 n`` with ``B2`` closest to ``B1`` among the ``lowest_barrier_fraction`` with the
    lowest tunnel barrier: ``B2`` is frozen after step 0 and becomes bond 1's barrier, so a
    start with ``B2 ~ B1`` leaves bond 1 like bond 0 (model design: of the 25 samples of the
    lowest-barrier fifth with ``B2`` closest to ``B1``, 18 hold both wells, with ``|t|`` from
    9e-6 to 1.8 meV). Step
    ``k >= 1`` (``P_{k+1}``, ``B_{k+2}``, ``a_k``): first the mirror image of the bond before
    about dot ``k``, ``(P_{k-1}, B_{k-1}, a_{k-1})``, which repeats its ``t`` when
    ``B_{k+1} = B_k`` (what :func:`qdlib.chain.run_chain`'s ``uniform_barriers`` sets) up to
    the gates further out; then ``n - 1`` points with the ``(P1, B2)`` of accepted training
    samples put behind the frozen ``B_k P_k B_{k+1}``, kept where the SVM accepts that window,
    drawn by the samples' own tunnel barrier as in step 0, at the pitch ``a_{k-1}``. Every
    step draws with its own seed from ``(seed, k)``.
    """
    accepted = np.flatnonzero(trainset[f"label_{label}"].values == 1)
    voltages = trainset["voltage"].values[accepted]
    barrier = tunnel_barrier_meV(trainset)[accepted]
    keep = _share(lowest_barrier_fraction, accepted.size)

    def start(step: int, voltages_V: np.ndarray, chain_pitch_nm: np.ndarray):
        step_seed = int(np.random.SeedSequence([seed, step]).generate_state(1)[0])
        if n == 0:
            return []
        if step == 0:
            low = np.argsort(barrier, kind="stable")[: max(2 * n, keep)]
            gap = np.abs(voltages[low, 4] - voltages[low, 2])  # |B2 - B1|
            rows = _draw_lowest(low, gap, n, 2 * n, step_seed)
            return _window_points(trainset, voltages[rows], pitch_nm)
        a = float(chain_pitch_nm[step - 1])
        mirror = (voltages_V[2 * step - 1], voltages_V[2 * step - 2])  # P_{k-1}, B_{k-1}
        frozen = np.broadcast_to(voltages_V[2 * step : 2 * step + 3], (len(accepted), 3))
        windows = np.concatenate([frozen, voltages[:, 3:]], axis=1)
        ok = np.flatnonzero(model.decision_function(windows) > 0)
        rows = _draw_lowest(
            ok, barrier[ok], n - 1, _share(lowest_barrier_fraction, ok.size), step_seed
        )
        return [
            {f"P{step + 1}": float(p), f"B{step + 2}": float(b), bo.PITCH: a}
            for p, b in [mirror, *(voltages[r, 3:5] for r in rows)]
        ]

    return start


def _share(fraction: float, size: int) -> int:
    """How many of ``size`` candidates the ``lowest_barrier_fraction`` keeps."""
    if not 0 < fraction <= 1:
        raise ValueError(f"lowest_barrier_fraction must lie in (0, 1], got {fraction!r}")
    return math.ceil(fraction * size)


def _window_points(
    trainset: xr.Dataset, voltages_V: np.ndarray, pitch_nm: float
) -> list[dict[str, float]]:
    """Rows of window voltages as Optuna start points at ``pitch_nm``."""
    gates = [str(g) for g in trainset["gate"].values]
    return [
        {**dict(zip(gates, row.tolist(), strict=True)), bo.PITCH: float(pitch_nm)}
        for row in voltages_V
    ]


def _draw_lowest(
    rows: np.ndarray, score: np.ndarray, n: int, keep: int, seed: int
) -> np.ndarray:
    """``n`` of ``rows`` (sorted), drawn among the ``keep`` (at least ``n``) lowest scores."""
    if n == 0 or rows.size == 0:
        return rows[:0]
    candidates = rows[np.argsort(score, kind="stable")[: max(n, keep)]]
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(candidates, size=min(n, candidates.size), replace=False))


def start_pitch_nm(record: DesignRecord, bounds_nm: Any) -> float:
    """The design's nominal pitch, clipped into the study's pitch bounds (nm)."""
    return float(np.clip(record.nominal_pitch_nm, *bounds_nm))


@dataclass(frozen=True, eq=False)
class StudyInputs:
    """The workflow outputs one study of a design needs (``results/{design}/``)."""

    unit: xr.Dataset
    centres_nm: np.ndarray
    record: DesignRecord
    model: VoltageFilter
    trainset: xr.Dataset


def load_study_inputs(config: Mapping[str, Any], study: str, results: str | Path) -> StudyInputs:
    """Read the unit potentials, design, SVM and training set behind ``bo.studies[study]``.

    Raises ``KeyError`` for an unknown study and ``FileNotFoundError`` naming the missing
    files and the command that makes them.
    """
    from qdlib import io, svm

    studies = config["bo"]["studies"]
    if study not in studies:
        raise KeyError(f"no study {study!r} in the config; studies are {list(studies)}")
    folder = Path(results) / studies[study]["design"]
    needed = [folder / f for f in ("unit_potentials.nc", "design.nc", "svm.joblib", "trainset.nc")]
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"missing {missing}: run `snakemake --cores 2 {folder}/svm.joblib` (or make run) first"
        )
    design = io.load(needed[1])
    return StudyInputs(
        unit=io.load(needed[0]),
        centres_nm=design["dot_centre_nm"].values,
        record=design_record(design),
        model=svm.load_model(needed[2]),
        trainset=io.load(needed[3]),
    )


def tune_study(
    unit: xr.Dataset,
    centres_nm: Any,
    record: DesignRecord,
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
    window, fixed = list(record.window_gates), dict(record.fixed_voltages_V)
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
            pitch_nm=start_pitch_nm(record, cfg["pitch_bounds_nm"]),
            lowest_barrier_fraction=float(cfg["warm_start_fraction"]),
        )
    with threadpool_limits(limits=1):  # a fixed thread count keeps GP trajectories reproducible
        result = bo.run_study(
            TwoDotObjective(dots=dots, svm=model),
            space=space,
            n_trials=int(study_cfg["n_trials"] or cfg["n_trials"]),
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
