"""What the tuning figures show (no drawing): loss planes, chosen trials, their levels,
sampler rows and lattice potentials."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy.sparse.linalg import ArpackNoConvergence

from qdlib.electrostatics.pitch import PitchStack, Units
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.material import Material
from qdlib.plots.data import TwoDotWindow, gp_line, levels_on_cut, loss_scan
from qdlib.states.sites import HubbardSettings
from qdlib.states.svm import VoltageFilter
from qdlib.states.window import potential_at_pitch
from qdlib.tables.lattice import row_voltages
from qdlib.tuning.loss import Evaluation
from qdlib.tuning.physics import DotArray, TwoDotObjective

_log = logging.getLogger(__name__)

__all__ = [
    "chain_final_levels",
    "chosen_trial_title",
    "fig5_data",
    "lattice_point",
    "lattice_potential",
    "levels_at_pitch",
    "loss_objective",
    "sampler_rows",
    "selected_trial_levels",
    "through_value",
    "trial_voltages",
]


def through_value(bounds_V: tuple[float, float], n: int, value: float) -> np.ndarray:
    """``n`` evenly spaced voltages across ``bounds_V`` and ``value``, sorted, unique (V).

    A scan through a trial must hold the trial's own voltage so that it passes the trial.
    """
    return np.union1d(np.linspace(*bounds_V, n), [value])


def loss_objective(
    unit: xr.Dataset,
    centres_nm: np.ndarray,
    model: VoltageFilter,
    *,
    window: Sequence[str],
    fixed_V: Mapping[str, float],
    bounds_V: tuple[float, float],
    material: Material,
    hubbard: HubbardSettings,
    seed: int,
    stack: PitchStack | None = None,
) -> TwoDotObjective:
    """The BO study's objective ``evaluate(voltages_V, pitch_nm)``, for scanning its loss
    (``stack``: the design's re-placed solves, as the study had them).

    As the study's, except that ``U`` comes from the deterministic Fourier quadrature instead
    of vegas: ``U`` does not enter the loss, and a scan makes hundreds of evaluations.
    """
    return TwoDotObjective(
        dots=DotArray(
            unit=unit,
            tuned=tuple(window),
            fixed_V=fixed_V,
            centres_nm=centres_nm,
            bounds_V=tuple(bounds_V),
            material=material,
            hubbard=dataclasses.replace(hubbard, coulomb="fourier"),
            seed=seed,
            stack=stack,
        ),
        svm=model,
    )


def fig5_data(
    study: xr.Dataset,
    evaluate: Callable[[np.ndarray, float], Evaluation],
    *,
    window: Sequence[str],
    t_target_meV: float,
    bounds_V: tuple[float, float],
    resolution: int,
    line_points: int,
    seed: int = 0,
) -> tuple[xr.Dataset, xr.Dataset]:
    """The loss landscape of Fig. 5 around a study's selected trial.

    Every scan holds the other window gates and the pitch at the trial's and passes through
    the trial's own voltages (:func:`through_value`).

    Parameters
    ----------
    study
        A study dataset (``bo/{study}-{mode}-s{seed}.nc``) with ``attrs["selected_trial"]``.
    evaluate
        The study's objective, e.g. :func:`loss_objective`.
    window
        The two-dot window (B P B P B), the order of the study's voltage vector.
    t_target_meV
        The study's target ``|t|`` (meV).
    bounds_V
        The voltage box (V) the scans span.
    resolution
        Voltages across the box along each plunger of the plane.
    line_points
        Voltages across the box along the barrier line.
    seed
        Seeds the GP refit (:func:`gp_line`).

    Returns
    -------
    plane
        :func:`loss_scan` over the plungers ``P1`` and ``P0`` (dims in that order).
    line
        :func:`loss_scan` along the middle barrier ``B1`` merged with :func:`gp_line` on the
        same voltages.
    """
    number = int(study.attrs["selected_trial"])
    chosen = study.sel(trial=number)
    voltage = chosen["voltage"]
    base, pitch = voltage.sel(gate=window).values, float(chosen["pitch"])
    w = TwoDotWindow(*window)
    scan = {g: through_value(bounds_V, resolution, voltage.sel(gate=g).item())
            for g in (w.p1, w.p0)}
    _log.info("loss on the %s-%s plane through trial %d: %d points", w.p0, w.p1, number,
              scan[w.p0].size * scan[w.p1].size)
    plane = loss_scan(evaluate, base, window, pitch, t_target_meV, scan)
    line_V = through_value(bounds_V, line_points, voltage.sel(gate=w.b1).item())
    line = xr.merge([
        loss_scan(evaluate, base, window, pitch, t_target_meV, {w.b1: line_V}),
        gp_line(study, w.b1, line_V, trial=number, seed=seed),
    ], combine_attrs="no_conflicts")
    return plane, line


def chosen_trial_title(study: xr.Dataset, *, name: str, t_target_meV: float) -> str:
    """What Fig. 5 shows: the design, the study, its selected trial and whether it was accepted.

    A rejected selection means that no accepted trial scored below the penalty, so the study
    selected its lowest-loss trial.
    """
    number = int(study.attrs["selected_trial"])
    state = ("accepted" if int(study["accepted"].sel(trial=number)) else
             "rejected: no accepted trial scores below the penalty, lowest loss shown")
    return (f"{name}, study {study.attrs['study_name']}, trial {number} ({state}), "
            f"t~ = {t_target_meV:g} meV")


def trial_voltages(
    study: xr.Dataset, trial: int, *, window: Sequence[str], fixed_V: Mapping[str, float]
) -> dict[str, float]:
    """Every gate's voltage (V) at a study trial: the window's from the trial, others fixed."""
    tuned = study["voltage"].sel(trial=trial, gate=list(window)).values.tolist()
    return {**fixed_V, **dict(zip(window, tuned, strict=True))}


def levels_at_pitch(
    unit: Units,
    voltages: Mapping[str, float],
    *,
    centres_nm: ArrayLike,
    material: Material,
    pitch_nm: float | Sequence[float],
    margin_nm: float,
    n_states: int,
) -> xr.Dataset | None:
    """:func:`levels_on_cut` of the potential the BO sees at ``voltages`` and ``pitch_nm``.

    The windowed potential at that pitch (:func:`qdlib.states.window.potential_at_pitch`). ``None``,
    with a warning, where the eigensolver does not converge: a wild (rejected) potential, whose
    figure still shows its ``|t|`` panels.
    """
    moved = potential_at_pitch(unit, voltages, centres_nm=centres_nm, material=material,
                               pitch_nm=pitch_nm, margin_nm=margin_nm)
    try:
        return levels_on_cut(moved.potential, moved.centres_nm, material=material,
                             n_states=n_states)
    except ArpackNoConvergence as err:
        _log.warning("no levels for the potential at pitch %s nm: %s", pitch_nm, err)
        return None


def selected_trial_levels(
    study: xr.Dataset,
    unit: Units,
    centres_nm: ArrayLike,
    *,
    window: Sequence[str],
    fixed_V: Mapping[str, float],
    material: Material,
    margin_nm: float,
    n_states: int,
) -> xr.Dataset | None:
    """Fig. 6: :func:`levels_at_pitch` at a study's selected trial (its voltages and pitch)."""
    trial = int(study.attrs["selected_trial"])
    return levels_at_pitch(
        unit, trial_voltages(study, trial, window=window, fixed_V=fixed_V),
        centres_nm=centres_nm, material=material,
        pitch_nm=float(study["pitch"].sel(trial=trial)), margin_nm=margin_nm, n_states=n_states,
    )


def chain_final_levels(
    chain: xr.Dataset, unit: xr.Dataset, centres_nm: ArrayLike, *, material: Material,
    margin_nm: float,
) -> xr.Dataset | None:
    """Fig. 8: :func:`levels_at_pitch` at a chain's final voltages and pitches (``chain_bo.nc``).

    Three levels a dot: the ground state of each well and some above it.
    """
    voltages = dict(zip(chain["gate"].values.tolist(), chain["final_voltage"].values.tolist(),
                        strict=True))
    return levels_at_pitch(unit, voltages, centres_nm=centres_nm, material=material,
                           pitch_nm=chain["final_pitch"].values.tolist(), margin_nm=margin_nm,
                           n_states=3 * chain.sizes["dot"])


def sampler_rows(summaries: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The rows :func:`qdlib.plots.tuning_figures.plot_samplers` draws, one a study summary.

    ``config`` is ``"{study}: {sampler}-{mode}"``, the study without its ``-{mode}-s{seed}``
    tail (:func:`qdlib.tuning.results.study_summary` names ``{study}-{mode}-s{seed}``): studies of
    different designs and targets are not comparable, so the seeds are grouped by study too.
    """
    return [
        {"config": f"{str(s['study_name']).rsplit('-', 2)[0]}: {s['sampler']}-{s['mode']}",
         "trials_to_target": s["trials_to_target"],
         "trials_used": s["trials_used"]}
        for s in summaries
    ]


def lattice_point(table: xr.Dataset) -> int | None:
    """Row of ``hubbard_lattice.nc`` the lattice figure shows: the valid row with the largest
    mean ``|t|`` (the most strongly coupled valid model); ``None`` when no row is valid."""
    valid = np.flatnonzero(table["valid"].values.astype(bool))
    if valid.size == 0:
        return None
    mean_t = np.abs(table["t"].values[valid]).mean(axis=1)
    return int(valid[np.argmax(mean_t)])


def card_lattice(card: Mapping[str, Any], bond_barriers: Sequence[str]) -> xr.Dataset:
    """An array study's simulator card (:func:`qdlib.tuning.card.simulator_card` with
    ``bonds`` and ``diagonals``) as one row of the lattice figure: ``t``, ``bond_dots``,
    ``t_diagonal``, ``diagonal_dots``, ``e``, ``U`` (meV) and ``barrier_V``, the voltage of
    each bond's barrier (``bond_barriers``, the table's ``bond_barrier``)."""
    voltages = card["voltages_V"]
    return xr.Dataset(
        {
            "t": ("bond", np.asarray(card["t_meV"], dtype=float)),
            "bond_dots": (("bond", "end"), np.asarray(card["bonds"], dtype=int)),
            "t_diagonal": ("diagonal", np.asarray(card["t_diagonal_meV"], dtype=float)),
            "diagonal_dots": (("diagonal", "end"),
                              np.asarray(card["diagonals"], dtype=int).reshape(-1, 2)),
            "e": ("dot", np.asarray(card["e_meV"], dtype=float)),
            "U": ("dot", np.asarray(card["U_meV"], dtype=float)),
            "barrier_V": ("bond", np.array([voltages[str(g)] for g in bond_barriers])),
        }
    )


def lattice_potential(
    unit: xr.Dataset, table: xr.Dataset, point: int, *, material: Material
) -> xr.DataArray:
    """``V`` (meV) at the 2DEG at row ``point`` of ``hubbard_lattice.nc``: its base voltages
    with the swept barriers at the row's value and the plungers at the row's (corrected)
    voltages."""
    return potential_energy_meV(unit, row_voltages(table, point), material=material)
