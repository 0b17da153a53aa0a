"""What a study runs and where it lives: the arguments of :func:`qdlib.tuning.engine.run_study`.

A study is a :class:`StudyPlan` (its search space, its :class:`~qdlib.tuning.loss.Targets`, its
length, and how it samples: :class:`Sampling`), run in a :class:`StudyStore` (its storage, and
what happens to a stored study made with other settings). Everything in the plan that shapes
the trials is stored with the study and checked on resume; the store only says where.
A chain (:class:`qdlib.tuning.chain.ChainPlan`) runs one plan a step with the same
:class:`Sampling` and store.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import optuna

from qdlib.tuning.loss import Mode, Targets, check_mode
from qdlib.tuning.refine import Refinement
from qdlib.tuning.space import SearchSpace
from qdlib.tuning.storage import HEARTBEAT_S

__all__ = [
    "DEFAULT_N_STARTUP_TRIALS",
    "SAMPLERS",
    "MismatchPolicy",
    "SamplerName",
    "Sampling",
    "Storage",
    "StudyPlan",
    "StudyStore",
]

SamplerName = Literal["gp", "tpe", "random"]
MismatchPolicy = Literal["raise", "set_aside"]
Storage = str | os.PathLike | Path | optuna.storages.BaseStorage | None

DEFAULT_N_STARTUP_TRIALS = 10
"""Random (or warm-start) trials before the GP or TPE model proposes the next point."""

SAMPLERS: tuple[str, ...] = ("gp", "tpe", "random")


@dataclass(frozen=True)
class Sampling:
    """How a study samples: the same for a two-dot study and every step of a chain.

    The defaults are the paper's set-up (constant penalty, the sampler alone); the config's
    defaults (``bo.penalty_slope`` 0.5, the Newton refinement) come with
    :meth:`qdlib.tuning.settings.BOSettings.sampling`.

    Attributes
    ----------
    mode
        ``"penalty"`` or ``"constraint"`` (:mod:`qdlib.tuning.engine`).
    sampler
        ``"gp"`` (the paper's BO), ``"tpe"`` or ``"random"`` (baselines).
    seed
        Sampler seed (a resumed study derives its own from it, :mod:`qdlib.tuning.engine`).
    n_startup_trials
        Random trials before the GP/TPE model is used, >= 1 (ignored by ``"random"``).
    penalty_slope
        Slope of the penalty away from the SVM boundary
        (:func:`qdlib.tuning.engine.trial_objective`); 0 is the paper's constant penalty.
    refine
        Newton refinement with the virtual gates (:mod:`qdlib.tuning.refine`); ``None``: the
        sampler alone.
    stop_on_target
        Stop at the first trial that meets the targets (not when ``U`` only ranks); a resumed
        study that already holds one runs no further trials.
    """

    mode: Mode = "penalty"
    sampler: SamplerName = "gp"
    seed: int = 0
    n_startup_trials: int = DEFAULT_N_STARTUP_TRIALS
    penalty_slope: float = 0.0
    refine: Refinement | None = None
    stop_on_target: bool = True

    def __post_init__(self) -> None:
        check_mode(self.mode)
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        n = self.n_startup_trials
        if int(n) != n or n < 1:
            raise ValueError(f"n_startup_trials must be an integer >= 1, got {n!r}")
        if not self.penalty_slope >= 0:
            raise ValueError(f"penalty_slope must be >= 0, got {self.penalty_slope!r}")


@dataclass(frozen=True)
class StudyPlan:
    """One study: what it searches, what it aims at, how long and how it samples.

    Attributes
    ----------
    space
        Search space of ``X = (voltages, pitch)``.
    targets
        The Hubbard model aimed at, and when a trial is on target.
    n_trials
        Total COMPLETE trials wanted, counting those already stored, >= 1.
    sampling
        How the trials are drawn (:class:`Sampling`).
    study_name
        Name of the study in its storage.
    initial_points
        ``X`` to evaluate first (``{gate: V, "a": pitch}``; ``"a"`` may be left out when the
        pitch is fixed), enqueued when the study is new; they count towards ``n_trials`` and
        the start-up trials. A warm start from known-accepted voltages instead of uniform
        draws, which in a box with ~1 % accepted volume mostly score the flat penalty.
    metadata
        JSON-able items stored with the settings and checked on resume (e.g. the frozen
        voltages of a chain step).
    inputs
        JSON-able description of the physics (:func:`qdlib.tuning.studies.inputs_digest`),
        stored and checked on resume; ``None`` records none.
    n_dots
        Dots of the model when they are not one more than the bonds (a 2D array's lattice;
        stored with the settings); ``None``: a chain's.
    """

    space: SearchSpace
    targets: Targets
    n_trials: int
    sampling: Sampling = field(default_factory=Sampling)
    study_name: str = "bo"
    initial_points: tuple[Mapping[str, float], ...] = ()
    metadata: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, Any] | None = None
    n_dots: int | None = None

    def __post_init__(self) -> None:
        if int(self.n_trials) != self.n_trials or self.n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1, got {self.n_trials!r}")
        object.__setattr__(self, "initial_points", tuple(self.initial_points))
        for point in self.initial_points:
            self.space.params(point)  # inside the space, or a ValueError naming what is not


@dataclass(frozen=True)
class StudyStore:
    """Where a study lives, and what becomes of a stored study made with other settings.

    Attributes
    ----------
    storage
        A path (becomes ``sqlite:///<absolute path>``, parent folders created), an RDB URL
        (contains ``://``), ``journal:PATH``, an Optuna storage, or ``None`` for an in-memory
        study (:func:`qdlib.tuning.storage.open_storage`).
    on_mismatch
        ``"raise"``: a stored study with other settings or inputs is a ``ValueError``;
        ``"set_aside"``: it is kept aside and a fresh study started (:mod:`qdlib.tuning.engine`).
    heartbeat_s
        Heartbeat of every RUNNING trial in a server storage (s).
    fail_running
        Mark trials left RUNNING (by a killed process) FAIL before continuing; ignored for a
        shared storage, where the heartbeat finds killed trials.
    keep_on_set_aside
        Other studies of a SQLite file that is set aside, copied back into the fresh file (a
        chain keeps its earlier steps).
    """

    storage: Storage = None
    on_mismatch: MismatchPolicy = "raise"
    heartbeat_s: float | None = HEARTBEAT_S
    fail_running: bool = True
    keep_on_set_aside: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.on_mismatch not in ("raise", "set_aside"):
            raise ValueError(
                f"on_mismatch must be 'raise' or 'set_aside', got {self.on_mismatch!r}"
            )
        object.__setattr__(self, "keep_on_set_aside", tuple(self.keep_on_set_aside))
