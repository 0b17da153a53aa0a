"""The engine's and the chain's plans from one flat set of keywords, for tests that vary a few.

``study(evaluate, n_trials=5, tolerance=0.05, storage=path)`` builds the
:class:`~qdlib.tuning.plan.StudyPlan` (its :class:`~qdlib.tuning.loss.Targets` and
:class:`~qdlib.tuning.plan.Sampling`) and :class:`~qdlib.tuning.plan.StudyStore` the keywords
name and runs :func:`qdlib.tuning.engine.run_study`; ``chain(...)`` the same for
:func:`qdlib.tuning.chain.run_chain`. An unknown keyword is a ``TypeError``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna

from qdlib.tuning.chain import ChainPlan, ChainResult, run_chain
from qdlib.tuning.engine import run_study
from qdlib.tuning.loss import Targets
from qdlib.tuning.plan import Sampling, StudyPlan, StudyStore

_TARGETS = {"t_target_meV": "t_meV", "bond": "bond", "tolerance": "t_tolerance",
            "U_target_meV": "U_meV", "U_tolerance": "U_tolerance",
            "detuning_tolerance_meV": "detuning_tolerance_meV", "loss_name": "loss"}
_SAMPLING = {"mode", "sampler", "seed", "n_startup_trials", "penalty_slope", "refine",
             "stop_on_target"}
_STORE = {"storage", "on_mismatch", "heartbeat_s", "fail_running", "keep_on_set_aside"}
_PLAN = {"space", "n_trials", "study_name", "initial_points", "metadata", "inputs", "n_dots"}
_CHAIN = {"n_dots", "n_trials", "t_target_meV", "pitch_bounds_nm", "voltage_bounds_V",
          "tolerance", "detuning_tolerance_meV", "study_name", "start_voltages_V",
          "start_pitch_nm", "initial_points", "uniform_barriers", "mirror_start", "inputs",
          "polish_trials"}


def _split(kwargs: dict[str, Any], *groups: set[str]) -> list[dict[str, Any]]:
    unknown = set(kwargs) - set().union(*groups)
    if unknown:
        raise TypeError(f"unknown keywords {sorted(unknown)}")
    return [{k: v for k, v in kwargs.items() if k in g} for g in groups]


def study(evaluate: Callable, *, probe: Callable | None = None, threads: int | None = 1,
          progress: bool = False, **kwargs: Any) -> optuna.Study:
    """:func:`run_study` with the plan and store these keywords describe."""
    targets, sampling, store, plan = _split(kwargs, set(_TARGETS), _SAMPLING, _STORE, _PLAN)
    plan_ = StudyPlan(
        targets=Targets(**{_TARGETS[k]: v for k, v in targets.items()}),
        sampling=Sampling(**sampling),
        **{k: tuple(v) if k == "initial_points" else v for k, v in plan.items()},
    )
    return run_study(evaluate, plan_, StudyStore(**store), probe=probe, threads=threads,
                     progress=progress)


def chain(classify: Callable, chain_evaluate: Callable, *, chain_probe: Callable | None = None,
          threads: int | None = 1, progress: bool = False, loss_name: str = "hubbard",
          **kwargs: Any) -> ChainResult:
    """:func:`run_chain` with the plan and store these keywords describe."""
    plan, sampling, store = _split(kwargs, _CHAIN, _SAMPLING, _STORE)
    return run_chain(
        classify, chain_evaluate,
        ChainPlan(loss=loss_name, sampling=Sampling(**sampling), **plan),
        StudyStore(**store), chain_probe=chain_probe, threads=threads, progress=progress,
    )
