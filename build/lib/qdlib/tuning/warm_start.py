"""Warm starts: the first trials of a study or chain from the accepted training samples, and
of an array's study from the valid rows of its lattice table.

Why: most accepted samples are isolated dots behind high barriers, where ``|t|`` is negligible
and the loss is flat at its ``t -> 0`` value, so uniform or arbitrary accepted starts tell the
GP nothing; the samples with the lowest tunnel barrier (:func:`tunnel_barrier_meV`) lie near
useful ``t`` (``docs/design.md``, "Bayesian optimisation", has the measured shares).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import xarray as xr

from qdlib.layouts.design import DesignRecord
from qdlib.tables.lattice import row_voltages
from qdlib.tuning.chain import StepStart
from qdlib.tuning.space import PITCH


def tunnel_barrier_meV(trainset: xr.Dataset) -> np.ndarray:
    """Highest barrier a carrier in the deeper well of a pair must cross, per sample (meV).

    ``max_j (saddle_j - min(Vmin_j, Vmin_{j+1}))`` over the window's dot pairs: the pass
    height seen from the lower of the two well minima, so it grows with the barrier and with
    the detuning. In WKB ``log|t|`` falls like ``-sqrt(barrier)``. NaN (a missing well) is
    ``+inf``.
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
    :func:`tunnel_barrier_meV` (at least ``n`` of them; 1 takes any accepted sample; the
    module docstring says why).
    """
    accepted = np.flatnonzero(trainset[f"label_{label}"].values == 1)
    keep = _share(lowest_barrier_fraction, accepted.size)
    rows = _draw_lowest(accepted, tunnel_barrier_meV(trainset)[accepted], n, keep, seed)
    return _window_points(trainset, trainset["voltage"].values[rows], pitch_nm)


def chain_warm_start(
    trainset: xr.Dataset,
    decide: Callable[[np.ndarray], np.ndarray],
    *,
    n: int,
    label: str,
    pitch_nm: float,
    seed: int,
    lowest_barrier_fraction: float = 1.0,
) -> StepStart:
    """First trials of every step of :func:`~qdlib.tuning.chain.run_chain`, from two-dot samples.

    Step 0 (``B0 P0 B1 P1 B2``, ``a_0``): accepted samples at ``pitch_nm``, drawn from the
    ``2 n`` with ``B2`` closest to ``B1`` among the ``lowest_barrier_fraction`` with the
    lowest tunnel barrier: ``B2`` is frozen after step 0 and becomes bond 1's barrier, so a
    start with ``B2 ~ B1`` leaves bond 1 like bond 0. Step
    ``k >= 1`` (``P_{k+1}``, ``B_{k+2}``, ``a_k``): first the mirror image of the bond before
    about dot ``k``, ``(P_{k-1}, B_{k-1}, a_{k-1})``, which repeats its ``t`` when
    ``B_{k+1} = B_k`` (what :attr:`qdlib.tuning.chain.ChainPlan.uniform_barriers` sets) up to
    the gates further out; then ``n - 1`` points with the ``(P1, B2)`` of accepted training
    samples put behind the frozen ``B_k P_k B_{k+1}``, kept where ``decide`` (the chain's SVM
    verdict on windows ``(n, 5)`` -> ``(n,)``, > 0 accepts) accepts that window,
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
        ok = np.flatnonzero(decide(windows) > 0)
        rows = _draw_lowest(
            ok, barrier[ok], n - 1, _share(lowest_barrier_fraction, ok.size), step_seed
        )
        return [
            {f"P{step + 1}": float(p), f"B{step + 2}": float(b), PITCH: a}
            for p, b in [mirror, *(voltages[r, 3:5] for r in rows)]
        ]

    return start


def lattice_warm_start(
    table: xr.Dataset,
    tuned: Sequence[str],
    *,
    n: int,
    t_target_meV: float,
    within: float | None = None,
) -> list[dict[str, float]]:
    """Up to ``n`` valid rows of an array's lattice table
    (:func:`qdlib.tables.lattice.lattice_vs_barrier`)
    as start points of the tuned gates, those with ``|t|`` closest to ``t_target_meV`` first
    (the mean ``|ln(|t|/|t~|)|`` over the bonds; ties in table order). With ``within``, only
    the rows with every bond's ``|t|`` within that factor of the target, or the closest row if
    none is: a Newton step starts from the best of them once they have run, so rows outside
    its basin would only delay it.

    A row's plungers are its equalised ones, its swept barriers the row's voltage and every
    other gate the table's base voltage: points known to hold a valid ``N``-site model, the
    array's counterpart of accepted training samples (no SVM screens an array's trials).

    Raises
    ------
    KeyError
        For a tuned gate the table's design does not have.
    """
    gates = list(np.atleast_1d(table.attrs["gates"]).tolist())
    unknown = sorted(set(tuned) - set(gates))
    if unknown:
        raise KeyError(f"no gate named {unknown} in the lattice table's design ({gates})")
    valid = np.flatnonzero(table["valid"].values.astype(bool))
    with np.errstate(divide="ignore"):
        log_miss = np.abs(np.log(table["abs_t"].values[valid] / abs(t_target_meV)))
    order = np.argsort(log_miss.mean(axis=1), kind="stable")
    if within is not None:
        inside = order[log_miss[order].max(axis=1) <= np.log(within)]
        order = inside if inside.size else order[:1]
    rows = valid[order[: max(int(n), 0)]]
    return [{g: row_voltages(table, int(i))[g] for g in tuned} for i in rows]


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
        {**dict(zip(gates, row.tolist(), strict=True)), PITCH: float(pitch_nm)}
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


def start_pitch_nm(record: DesignRecord, bounds_nm: Sequence[float]) -> float:
    """The design's nominal pitch, clipped into the study's pitch bounds (nm)."""
    return float(np.clip(record.nominal_pitch_nm, *bounds_nm))
