"""What a finished study says: its trials as arrays, the pick, a Dataset, a JSON summary,
and the seeds of several studies pooled."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
import xarray as xr
from optuna.trial import TrialState

from qdlib import io
from qdlib._util import read_only as _read_only
from qdlib.io import Variable
from qdlib.tuning.engine import CONSTRAINT_KEY, stored_settings, stored_targets
from qdlib.tuning.loss import Targets

__all__ = [
    "Selection",
    "TrialTable",
    "median_trials",
    "select_trial",
    "studies_table",
    "study_dataset",
    "study_summary",
    "trial_table",
]

_T, _TB, _TD = ("trial",), ("trial", "bond"), ("trial", "dot")
_STUDY_VARIABLES = {
    "trial": Variable(_T, "1", "Optuna trial number"),
    "gate": Variable(("gate",), "1", "optimised gate name"),
    "bond": Variable(("bond",), "1", "bond between dots j and j + 1"),
    "dot": Variable(("dot",), "1", "dot number along the chain"),
    "iteration": Variable(_T, "1", "COMPLETE trials up to and including this one"),
    "voltage": Variable(("trial", "gate"), "V", "gate voltage"),
    "pitch": Variable(_T, "nm", "dot pitch a"),
    "suggested_voltage": Variable(("trial", "gate"), "V", "gate voltage the sampler chose"),
    "accepted": Variable(_T, "1", "accepted by the SVM and a valid N-site model (0/1)"),
    "invalid": Variable(_T, "1", "accepted by the SVM, no valid N-site model (0/1)"),
    "invalid_reason": Variable(_T, "1", "why the physics refused the point (empty: did not)"),
    "certified": Variable(_T, "1", "t, U, J are the effective model's of the device's "
                          "many-body levels (0/1)"),
    "decision": Variable(_T, "1", "SVM decision value (> 0: SVM accepts)"),
    "t": Variable(_TB, "meV", "hopping t of the bond"),
    "t_rel_error": Variable(_TB, "1", "| |t|/|t_target| - 1 | (NaN: no target)"),
    "U_rel_error": Variable(_T, "1", "largest |U/U_target - 1| over the dots (NaN: no target)"),
    "detuning": Variable(_T, "meV", "max_ij |e_i - e_j|"),
    "meets_targets": Variable(_T, "1", "valid, and t, U, detuning all on target (0/1)"),
    "U": Variable(_TD, "meV", "on-site Coulomb energy U"),
    "e": Variable(_TD, "meV", "on-site energy e"),
    "projection_weight": Variable(_TD, "1", "weight of the dot's s-orbital in the N lowest states"),
    "J": Variable(_TB, "meV", "exchange J of the bond's two-site Hubbard model"),
    "loss": Variable(_T, "1", "BO loss of the trial"),
    "sample_time": Variable(_T, "s", "time the sampler took"),
    "eval_time": Variable(_T, "s", "time evaluate took"),
    "wall_time": Variable(_T, "s", "wall time of the trial"),
    "newton_from": Variable(_T, "1", "base trial of a Newton trial (-1: the sampler chose it)"),
    "t_target": Variable(("bond",), "meV", "target |t| (NaN: no target)"),
    "voltage_low": Variable(("gate",), "V", "lower voltage bound"),
    "voltage_high": Variable(("gate",), "V", "upper voltage bound"),
    "pitch_low": Variable((), "nm", "lower pitch bound"),
    "pitch_high": Variable((), "nm", "upper pitch bound"),
    "constraint": Variable(_T, "1", "Optuna constraint -decision (<= 0: feasible)"),
}
"""The variables of :func:`study_dataset` (``constraint`` in constraint mode only)."""


@dataclass(frozen=True, eq=False)
class TrialTable:
    """The COMPLETE trials of a study as arrays, in trial order.

    ``number`` is Optuna's trial number (FAIL trials leave gaps); rows of rejected trials hold
    whatever ``evaluate`` returned (NaN where it returned nothing). ``constraint`` is NaN in
    penalty mode. ``invalid_reason`` is empty for every trial the physics did not refuse;
    ``suggested_V`` equals ``voltages_V`` unless the plungers were corrected. ``newton_from``
    is the base trial of a Newton trial (:mod:`qdlib.tuning.refine`), -1 for the sampler's;
    ``newton_probes`` the evaluations its Jacobian took (0 for the sampler's); ``certified``
    marks the trials whose ``t``, ``U``, ``J`` are the effective model's
    (:mod:`qdlib.tuning.certified`).
    """

    number: np.ndarray
    voltages_V: np.ndarray
    suggested_V: np.ndarray
    pitch_nm: np.ndarray
    accepted: np.ndarray
    invalid_reason: np.ndarray
    decision: np.ndarray
    constraint: np.ndarray
    t_meV: np.ndarray
    U_meV: np.ndarray
    e_meV: np.ndarray
    J_meV: np.ndarray
    projection_weight: np.ndarray
    loss: np.ndarray
    sample_time_s: np.ndarray
    eval_time_s: np.ndarray
    wall_time_s: np.ndarray
    newton_from: np.ndarray
    newton_probes: np.ndarray
    certified: np.ndarray

    def __len__(self) -> int:
        return len(self.number)


@dataclass(frozen=True, eq=False)
class Selection:
    """The chosen trial of a study (:func:`select_trial`).

    Attributes
    ----------
    number, iteration
        Optuna trial number, and the 1-based count of COMPLETE trials up to it.
    meets_targets
        Whether it meets every target (``t``, ``U`` with a tolerance, detuning); ``False``
        flags a fallback to the best loss.
    voltages_V, pitch_nm
        Its ``X``.
    t_meV, U_meV, e_meV, J_meV
        Its Hubbard parameters (NaN if no trial was accepted).
    t_rel_error
        ``(n_bonds,)`` relative error of ``|t|`` per bond, NaN for untargeted bonds.
    U_rel_error
        Largest relative error of ``U`` over the dots, NaN without a ``U`` target.
    detuning_meV
        ``max_ij |e_i - e_j|`` (meV).
    projection_weight
        Per dot (NaN where not computed).
    loss
        Its study loss.
    """

    number: int
    iteration: int
    meets_targets: bool
    voltages_V: np.ndarray
    pitch_nm: float
    t_meV: np.ndarray
    U_meV: np.ndarray
    e_meV: np.ndarray
    J_meV: np.ndarray
    t_rel_error: np.ndarray
    U_rel_error: float
    detuning_meV: float
    projection_weight: np.ndarray
    loss: float


def trial_table(study: optuna.Study) -> TrialTable:
    """Arrays of the COMPLETE trials of a study made by :func:`qdlib.tuning.engine.run_study`."""
    settings = stored_settings(study)
    n_bond = len(settings["t_target_meV"])
    n_dot = settings.get("n_dots", n_bond + 1)  # a chain's unless stored (an array's lattice)
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    trials = sorted(trials, key=lambda t: t.number)
    n_gate = len(settings["space"]["gates"])

    def column(key: str) -> np.ndarray:
        return np.array([float(t.user_attrs[key]) for t in trials], dtype=float)

    def matrix(key: str, width: int) -> np.ndarray:
        out = np.full((len(trials), width), np.nan)
        for i, t in enumerate(trials):
            row = np.array(t.user_attrs[key], dtype=float)
            out[i, : row.size] = row[:width]
        return out

    voltages = matrix("voltages_V", n_gate)
    return TrialTable(
        number=np.array([t.number for t in trials], dtype=np.int64),
        voltages_V=voltages,
        suggested_V=matrix("suggested_V", n_gate) if _all_have(trials, "suggested_V") else voltages,
        pitch_nm=column("pitch_nm"),
        accepted=np.array([bool(t.user_attrs["accepted"]) for t in trials], dtype=bool),
        invalid_reason=np.array([str(t.user_attrs.get("invalid_reason", "")) for t in trials],
                                dtype=object),
        decision=column("decision"),
        constraint=np.array(
            [t.constraints.get(CONSTRAINT_KEY, np.nan) for t in trials], dtype=float
        ),
        t_meV=matrix("t_meV", n_bond),
        U_meV=matrix("U_meV", n_dot),
        e_meV=matrix("e_meV", n_dot),
        J_meV=matrix("J_meV", n_bond),
        projection_weight=matrix("projection_weight", n_dot)
        if _all_have(trials, "projection_weight")
        else np.full((len(trials), n_dot), np.nan),
        loss=column("loss"),
        sample_time_s=column("sample_time_s"),
        eval_time_s=column("eval_time_s"),
        wall_time_s=column("wall_time_s"),
        newton_from=np.array([t.user_attrs.get("newton_from", -1) for t in trials], dtype=np.int64),
        newton_probes=np.array([t.user_attrs.get("newton_probes", 0) for t in trials],
                               dtype=np.int64),
        certified=np.array([bool(t.user_attrs.get("certified", False)) for t in trials],
                           dtype=bool),
    )


def _all_have(trials: Sequence[Any], key: str) -> bool:
    # Studies stored before a key existed lack it in every trial.
    return all(key in t.user_attrs for t in trials)


def select_trial(study: optuna.Study) -> Selection:
    """The final ``X`` of a study.

    Among the trials that meet the targets (:meth:`~qdlib.tuning.loss.Targets.met`): the one
    closest to the ``U`` target (largest relative error over the dots) when one is given, else
    the one closest in ``t`` (largest relative error over the targeted bonds). If none meets
    them: the accepted trial with the lowest total loss (the sum of the per-bond ``t`` losses
    over the targeted bonds, plus the ``U`` term with a ``U`` target), flagged
    ``meets_targets = False``. Ties go to the earlier trial.

    Parameters
    ----------
    study
        A study made by :func:`qdlib.tuning.engine.run_study`; its targets are those it stored.

    Raises
    ------
    ValueError
        If the study has no COMPLETE trial.
    """
    targets = stored_targets(study)
    table = trial_table(study)
    if len(table) == 0:
        raise ValueError(f"study {study.study_name!r} has no COMPLETE trial to select from")
    t_rel, U_rel, det = targets.errors(table.t_meV, table.U_meV, table.e_meV)
    i, met = _select(table, targets)
    return Selection(
        number=int(table.number[i]),
        iteration=i + 1,
        meets_targets=bool(met[i]),
        voltages_V=_read_only(table.voltages_V[i]),
        pitch_nm=float(table.pitch_nm[i]),
        t_meV=_read_only(table.t_meV[i]),
        U_meV=_read_only(table.U_meV[i]),
        e_meV=_read_only(table.e_meV[i]),
        J_meV=_read_only(table.J_meV[i]),
        t_rel_error=_read_only(t_rel[i]),
        U_rel_error=float(U_rel[i]),
        detuning_meV=float(det[i]),
        projection_weight=_read_only(table.projection_weight[i]),
        loss=float(table.loss[i]),
    )


def study_dataset(study: optuna.Study) -> xr.Dataset:
    """The COMPLETE trials of a study as a dataset (dims ``trial``, ``gate``, ``bond``, ``dot``).

    Every variable and coordinate has ``units`` and ``long_name``; the settings and the
    selected trial (:func:`select_trial`, on the targets the study stored) are
    global attributes. ``constraint`` is present in constraint mode only.
    """
    settings = stored_settings(study)
    targets = stored_targets(study)
    table = trial_table(study)
    space = settings["space"]
    n = len(table)
    t_rel, U_rel, det = targets.errors(table.t_meV, table.U_meV, table.e_meV)
    met = targets.met(table.accepted, t_rel, U_rel, det)
    n_bond = len(targets.t_meV)
    data: dict[str, Any] = {
        "trial": table.number,
        "iteration": np.arange(1, n + 1),
        "gate": list(space["gates"]),
        "bond": np.arange(n_bond),
        "dot": np.arange(table.U_meV.shape[1]),
        "voltage": table.voltages_V,
        "suggested_voltage": table.suggested_V,
        "pitch": table.pitch_nm,
        "accepted": table.accepted.astype(np.int8),
        "invalid": (table.invalid_reason != "").astype(np.int8),
        "invalid_reason": table.invalid_reason.astype(str),
        "certified": table.certified.astype(np.int8),
        "decision": table.decision,
        "t": table.t_meV,
        "t_rel_error": t_rel,
        "U_rel_error": U_rel,
        "detuning": det,
        "meets_targets": met.astype(np.int8),
        "U": table.U_meV,
        "e": table.e_meV,
        "projection_weight": table.projection_weight,
        "J": table.J_meV,
        "loss": table.loss,
        "sample_time": table.sample_time_s,
        "eval_time": table.eval_time_s,
        "wall_time": table.wall_time_s,
        "newton_from": table.newton_from,
        "t_target": targets.t_meV,
        "voltage_low": np.array(space["low_V"]),
        "voltage_high": np.array(space["high_V"]),
        "pitch_low": space["pitch_nm"][0],
        "pitch_high": space["pitch_nm"][1],
    }
    if settings["mode"] == "constraint":
        data["constraint"] = table.constraint
    attrs: dict[str, Any] = {
        "study_name": study.study_name,
        "mode": settings["mode"],
        "sampler": settings["sampler"],
        "seed": settings["seed"],
        "n_startup_trials": settings["n_startup_trials"],
        "loss_bond": settings["bond"],
        "loss": targets.loss,
        "tolerance": targets.t_tolerance,
        "target_model": targets.model,
    }
    for key in ("U_tolerance", "detuning_tolerance_meV"):
        if getattr(targets, key) is not None:
            attrs[key] = getattr(targets, key)
    if targets.U_meV is not None:
        attrs["U_target_meV"] = targets.U_meV
    if n:
        i, sel_met = _select(table, targets)
        attrs.update(selected_trial=int(table.number[i]), selected_meets_targets=int(sel_met[i]))
    return io.build_dataset(_STUDY_VARIABLES, data, attrs=attrs).set_coords("iteration")


def study_summary(study: optuna.Study) -> dict[str, Any]:
    """JSON-able summary: settings, trial counts and the selected trial (NaN becomes None).

    ``trials_to_target`` is the number of COMPLETE trials up to the first one that meets the
    targets (None if none does); ``trials_invalid`` counts those the SVM accepted but whose
    point has no valid ``N``-site model, ``trials_svm_rejected`` those the SVM rejected;
    ``trials_newton`` counts the Newton trials and ``newton_probes`` the extra evaluations
    their Jacobians took; ``trials_certified`` those judged on the effective model
    (``target_model``: ``"effective"``).
    """
    settings = stored_settings(study)
    targets = stored_targets(study)
    table = trial_table(study)
    t_rel, U_rel, det = targets.errors(table.t_meV, table.U_meV, table.e_meV)
    met = targets.met(table.accepted, t_rel, U_rel, det)
    invalid = table.invalid_reason != ""
    summary: dict[str, Any] = {
        "study_name": study.study_name,
        "mode": settings["mode"],
        "sampler": settings["sampler"],
        "seed": settings["seed"],
        "n_startup_trials": settings["n_startup_trials"],
        "loss": targets.loss,
        "t_target_meV": settings["t_target_meV"],
        "loss_bond": settings["bond"],
        "U_target_meV": targets.U_meV,
        "tolerance": targets.t_tolerance,
        "U_tolerance": targets.U_tolerance,
        "detuning_tolerance_meV": targets.detuning_tolerance_meV,
        "target_model": targets.model,
        "trials_used": len(table),
        "trials_certified": int(table.certified.sum()),
        "trials_failed": len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))),
        "trials_invalid": int(invalid.sum()),
        "trials_svm_rejected": int((~table.accepted & ~invalid).sum()),
        "accepted_fraction": float(table.accepted.mean()) if len(table) else None,
        "trials_to_target": int(np.argmax(met)) + 1 if met.any() else None,
        "trials_newton": int((table.newton_from >= 0).sum()),
        "newton_probes": int(table.newton_probes.sum()),
        "selected": None,
    }
    if len(table):
        sel = select_trial(study)
        summary["selected"] = {
            "trial": sel.number,
            "iteration": sel.iteration,
            "meets_targets": sel.meets_targets,
            "voltages_V": dict(zip(settings["space"]["gates"], sel.voltages_V, strict=True)),
            "pitch_nm": sel.pitch_nm,
            "t_meV": sel.t_meV,
            "U_meV": sel.U_meV,
            "e_meV": sel.e_meV,
            "J_meV": sel.J_meV,
            "detuning_meV": sel.detuning_meV,
            "projection_weight": sel.projection_weight,
            "t_rel_error": sel.t_rel_error,
            "U_rel_error": sel.U_rel_error,
            "loss": sel.loss,
        }
    return io.jsonable(summary)


def median_trials(trials: Sequence[int | None]) -> int | None:
    """Trials by which half the seeds had reached the target: the lower median.

    ``None`` marks a seed that never reached it (a right-censored count); the result is
    ``None`` when fewer than half the seeds reached. The lower median avoids averaging a
    censored count into the middle pair of an even number of seeds.
    """
    if not trials:
        return None
    ranked = sorted(trials, key=lambda k: math.inf if k is None else k)
    middle = ranked[(len(ranked) - 1) // 2]
    return None if middle is None else int(middle)


def studies_table(summaries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Seeds of each study pooled: how many reached the tolerance, in how many trials.

    ``summaries`` are :func:`study_summary` outputs named ``{study}-{mode}-s{seed}``; one row
    per (study, sampler, mode): ``seeds``, ``reached``, ``median_trials`` (the lower median,
    :func:`median_trials`), ``trials`` (per seed, None if not reached),
    ``median_error``, ``min_error`` and ``max_error`` of the pick's worst bond ``|t/t~ - 1|``
    (the first hit, or the lowest-loss trial when none hit), ``median_U_error`` and
    ``median_detuning_meV`` of the picks, ``invalid`` (trials with no valid model, summed over
    the seeds) and ``tolerance``.
    """
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for s in summaries:
        key = (str(s["study_name"]).rsplit("-", 2)[0], str(s["sampler"]), str(s["mode"]))
        groups.setdefault(key, []).append(s)
    rows = []
    for (study, sampler, mode), members in groups.items():
        members = sorted(members, key=lambda m: int(m["seed"]))
        trials = [m["trials_to_target"] for m in members]
        errors = np.array(
            [
                max((e for e in (m["selected"] or {}).get("t_rel_error") or [] if e is not None),
                    default=np.nan)
                for m in members
            ]
        )
        finite = errors[np.isfinite(errors)]
        rows.append(
            {
                "study": study,
                "sampler": sampler,
                "mode": mode,
                "seeds": [int(m["seed"]) for m in members],
                "reached": sum(k is not None for k in trials),
                "median_trials": median_trials(trials),
                "trials": trials,
                "median_error": float(np.median(finite)) if finite.size else None,
                "min_error": float(finite.min()) if finite.size else None,
                "max_error": float(finite.max()) if finite.size else None,
                "median_U_error": _median_of(members, "U_rel_error"),
                "median_detuning_meV": _median_of(members, "detuning_meV"),
                "invalid": sum(int(m.get("trials_invalid") or 0) for m in members),
                "tolerance": members[0]["tolerance"],
            }
        )
    return rows


def _select(table: TrialTable, targets: Targets) -> tuple[int, np.ndarray]:
    """Index of the selected row (see :func:`select_trial`) and the meets-targets mask."""
    if len(table) == 0:
        return 0, np.zeros(0, dtype=bool)
    t_rel, U_rel, det = targets.errors(table.t_meV, table.U_meV, table.e_meV)
    met = targets.met(table.accepted, t_rel, U_rel, det)
    targeted = ~np.isnan(targets.t_meV)
    if met.any():
        rows = np.flatnonzero(met)
        key = U_rel if targets.U_meV is not None else np.max(t_rel[:, targeted], axis=1)
        # A row without U (NaN) ranks last, but still beats any row off target.
        return int(rows[np.argmin(np.nan_to_num(key[rows], nan=np.inf))]), met
    t = table.t_meV[:, targeted]
    total = np.sum(np.abs(np.log10((np.abs(t) / targets.t_meV[targeted] + 1.0) / 2.0)), axis=1)
    if targets.U_meV is not None:
        with np.errstate(invalid="ignore"):  # fmax: NaN rows (rejected) without a warning
            total = total + np.fmax.reduce(
                np.abs(np.log10((table.U_meV / targets.U_meV + 1.0) / 2.0)), axis=1
            )
    # Rejected rows (NaN t) all score the penalty in the study; none beats an accepted row.
    return int(np.argmin(np.where(table.accepted, np.nan_to_num(total, nan=np.inf), np.inf))), met


def _median_of(members: Sequence[Mapping[str, Any]], key: str) -> float | None:
    values = [(m["selected"] or {}).get(key) for m in members]
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(finite)) if finite else None
