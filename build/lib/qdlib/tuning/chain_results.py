"""A chain study's result as a Dataset and a JSON summary (:func:`chain_dataset`,
:func:`chain_summary`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from qdlib import io
from qdlib.io import Variable
from qdlib.tuning.chain import ChainResult, ChainStep
from qdlib.tuning.results import TrialTable, study_summary, trial_table

__all__ = [
    "chain_dataset",
    "chain_summary",
]


_S, _ST = ("step",), ("step", "trial")

_CHAIN_VARIABLES = {
    "step": Variable(_S, "1", "step k, optimising bond k (k = N - 1: the polish)"),
    "polish": Variable(_S, "1", "the polish study, every barrier free (0/1)"),
    "trial": Variable(("trial",), "1", "COMPLETE trial of the step, 0-based"),
    "gate": Variable(("gate",), "1", "gate name"),
    "bond": Variable(("bond",), "1", "bond between dots j and j + 1"),
    "dot": Variable(("dot",), "1", "dot number along the chain"),
    "voltage": Variable((*_ST, "gate"), "V", "gate voltage of the whole chain"),
    "pitch": Variable((*_ST, "bond"), "nm", "dot pitch a of the bond"),
    "free": Variable(("step", "gate"), "1", "gate optimised in this step (0/1)"),
    "tied_to": Variable(
        ("step", "gate"),
        "1",
        "index of the gate whose voltage this one copies in the step (-1: none)",
    ),
    "trial_number": Variable(_ST, "1", "Optuna trial number in the step's study (-1: no trial)"),
    "accepted": Variable(_ST, "1", "accepted by the SVM and the physics (0/1, -1: no trial)"),
    "within_tolerance": Variable(
        _ST, "1", "every bond up to the step within tolerance (0/1, -1: no trial)"
    ),
    "decision": Variable(_ST, "1", "smallest SVM decision value of the classified windows"),
    "loss": Variable(_ST, "1", "BO loss of the step's bond"),
    "t": Variable((*_ST, "bond"), "meV", "hopping t of the bond"),
    "J": Variable((*_ST, "bond"), "meV", "superexchange J of the bond"),
    "U": Variable((*_ST, "dot"), "meV", "on-site Coulomb energy U"),
    "e": Variable((*_ST, "dot"), "meV", "on-site energy e"),
    "sample_time": Variable(_ST, "s", "time the sampler took"),
    "wall_time": Variable(_ST, "s", "wall time of the trial"),
    "n_trials": Variable(_S, "1", "COMPLETE trials of the step"),
    "selected": Variable(_S, "1", "trial position of the step's pick"),
    "selected_within_tolerance": Variable(
        _S, "1", "the pick meets every bond up to the step (0/1)"
    ),
    "t_target": Variable(("bond",), "meV", "target |t| of the bond"),
    "voltage_low": Variable(("gate",), "V", "lower voltage bound"),
    "voltage_high": Variable(("gate",), "V", "upper voltage bound"),
    "pitch_low": Variable(("bond",), "nm", "lower pitch bound"),
    "pitch_high": Variable(("bond",), "nm", "upper pitch bound"),
    "final_voltage": Variable(("gate",), "V", "final gate voltage"),
    "final_pitch": Variable(("bond",), "nm", "final dot pitch"),
    "final_t": Variable(("bond",), "meV", "hopping t of the final chain"),
}
"""The variables of :func:`chain_dataset`."""


def chain_dataset(result: ChainResult) -> xr.Dataset:
    """All trials of all steps (dims ``step``, ``trial``, ``gate``, ``bond``, ``dot``).

    ``trial`` is the position among a step's COMPLETE trials; steps with fewer trials are
    padded (NaN, or -1 for the integer flags and trial numbers). ``voltage`` and ``pitch``
    hold the whole chain of every trial, frozen parts included. Every variable and coordinate
    has ``units`` and ``long_name``.
    """
    tables = [trial_table(s.study) for s in result.steps]
    n_step, n_gate, n_bond = len(result.steps), len(result.gates), len(result.t_target_meV)
    n_trial = max(len(t) for t in tables)
    trials = _empty_trials((n_step, n_trial), n_gate, n_bond)
    steps = {
        "free": np.zeros((n_step, n_gate), dtype=np.int8),
        "tied_to": np.full((n_step, n_gate), -1, dtype=np.int64),
        "selected": np.zeros(n_step, dtype=np.int64),
        "selected_within_tolerance": np.zeros(n_step, dtype=np.int8),
    }
    for k, (step, table) in enumerate(zip(result.steps, tables, strict=True)):
        _fill_trials(trials, k, step, table, result)
        steps["free"][k, list(step.free)] = 1
        for gate, source in step.tied:
            steps["tied_to"][k, gate] = source
        steps["selected"][k] = step.selection.iteration - 1
        steps["selected_within_tolerance"][k] = step.selection.meets_targets
    data = {
        "step": np.arange(n_step),
        "trial": np.arange(n_trial),
        "gate": list(result.gates),
        "bond": np.arange(n_bond),
        "dot": np.arange(n_bond + 1),
        "polish": np.array([s.polish for s in result.steps], dtype=np.int8),
        **trials,
        **steps,
        "n_trials": np.array([len(tb) for tb in tables]),
        "t_target": result.t_target_meV,
        "voltage_low": result.low_V,
        "voltage_high": result.high_V,
        "pitch_low": result.pitch_bounds_nm[:, 0],
        "pitch_high": result.pitch_bounds_nm[:, 1],
        "final_voltage": result.voltages_V,
        "final_pitch": result.pitch_nm,
        "final_t": result.steps[-1].selection.t_meV,
    }
    attrs = {
        "mode": result.mode,
        "sampler": result.sampler,
        "seed": result.seed,
        "tolerance": result.tolerance,
        "within_tolerance": int(result.within_tolerance),
        "study_names": ",".join(s.study.study_name for s in result.steps),
    }
    return io.build_dataset(_CHAIN_VARIABLES, data, attrs=attrs)


def _empty_trials(shape: tuple[int, int], n_gate: int, n_bond: int) -> dict[str, np.ndarray]:
    """The ``(step, trial, ...)`` arrays of :func:`chain_dataset`, padded (NaN, or -1)."""
    nan = {"voltage": (*shape, n_gate), "pitch": (*shape, n_bond), "t": (*shape, n_bond),
           "J": (*shape, n_bond), "U": (*shape, n_bond + 1), "e": (*shape, n_bond + 1),
           "decision": shape, "loss": shape, "sample_time": shape, "wall_time": shape}
    return {name: np.full(size, np.nan) for name, size in nan.items()} | {
        "trial_number": np.full(shape, -1, dtype=np.int64),
        "accepted": np.full(shape, -1, dtype=np.int8),
        "within_tolerance": np.full(shape, -1, dtype=np.int8),
    }


def _fill_trials(
    a: dict[str, np.ndarray], k: int, step: ChainStep, table: TrialTable, result: ChainResult
) -> None:
    """Step ``k``'s trials into the arrays of :func:`_empty_trials`: the whole chain of every
    trial, frozen and tied parts included."""
    n = len(table)
    step_voltage = a["voltage"][k]  # a view: one advanced index keeps the (trial, gate) order
    step_voltage[:n] = step.start_voltages_V
    step_voltage[:n, list(step.free)] = table.voltages_V
    for gate, source in step.tied:
        step_voltage[:n, gate] = step_voltage[:n, source]
    pitch = a["pitch"]
    pitch[k, :n] = step.start_pitch_nm
    pitch[k, :n, step.pitch_bond] = table.pitch_nm
    for bond, source in step.tied_pitch:
        pitch[k, :n, bond] = pitch[k, :n, source]
    a["t"][k, :n], a["J"][k, :n] = table.t_meV, table.J_meV
    a["U"][k, :n], a["e"][k, :n] = table.U_meV, table.e_meV
    a["trial_number"][k, :n] = table.number
    a["accepted"][k, :n] = table.accepted
    m = step.n_targeted
    rel = np.abs(np.abs(table.t_meV[:, :m]) / result.t_target_meV[:m] - 1.0)
    with np.errstate(invalid="ignore"):
        a["within_tolerance"][k, :n] = table.accepted & (rel.max(axis=1) <= result.tolerance)
    a["decision"][k, :n], a["loss"][k, :n] = table.decision, table.loss
    a["sample_time"][k, :n], a["wall_time"][k, :n] = table.sample_time_s, table.wall_time_s


def chain_summary(result: ChainResult) -> dict[str, Any]:
    """JSON-able summary: the final chain, its errors, and per step the counts and the pick."""
    final = result.steps[-1].selection
    steps = []
    for s in result.steps:
        summary = study_summary(s.study)
        steps.append(
            {
                "step": s.step,
                "polish": s.polish,
                "study_name": summary["study_name"],
                "free_gates": [result.gates[i] for i in s.free],
                "tied_gates": {result.gates[g]: result.gates[src] for g, src in s.tied},
                "trials_used": summary["trials_used"],
                "trials_failed": summary["trials_failed"],
                "trials_to_target": summary["trials_to_target"],
                "accepted_fraction": summary["accepted_fraction"],
                "selected_trial": s.selection.number,
                "within_tolerance": s.selection.meets_targets,
                "t_meV": s.selection.t_meV,
                "t_rel_error": s.selection.t_rel_error,
            }
        )
    return io.jsonable(
        {
            "n_dots": result.n_dots,
            "gates": list(result.gates),
            "mode": result.mode,
            "sampler": result.sampler,
            "seed": result.seed,
            "tolerance": result.tolerance,
            "t_target_meV": result.t_target_meV,
            "within_tolerance": result.within_tolerance,
            "voltages_V": dict(zip(result.gates, result.voltages_V.tolist(), strict=True)),
            "pitch_nm": result.pitch_nm,
            "t_meV": final.t_meV,
            "t_rel_error": final.t_rel_error,
            "U_meV": final.U_meV,
            "e_meV": final.e_meV,
            "J_meV": final.J_meV,
            "steps": steps,
        }
    )

