"""The tuning stage's config, built once: the ``bo`` block and one study's entry of it.

:class:`BOSettings` is the ``bo`` block (the effective config, defaults filled in:
:func:`qdlib.config.effective`), :class:`StudySpec` one entry of ``bo.studies``; the workflow
scripts and ``qdlib tune`` build them from the config and pass them down, and
:meth:`StudySpec.targets` is the one place a study's :class:`~qdlib.tuning.loss.Targets` are
made. Both keep the block as configured (``config``) for the provenance a study records.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from qdlib.layouts.pitches import PitchPlan
from qdlib.tuning.loss import Mode, Targets
from qdlib.tuning.plan import MismatchPolicy, SamplerName, Sampling, Storage, StudyPlan, StudyStore
from qdlib.tuning.refine import Refinement
from qdlib.tuning.space import SearchSpace

__all__ = ["BOSettings", "StudySpec"]


def _frozen(cfg: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(cfg))


LOCATION_KEYS: tuple[str, ...] = ("storage", "heartbeat_s")
"""Keys of ``bo`` that say where a study lives and how its workers beat, not what it
computes: left out of its provenance (a server URL may hold a password) and of what reruns
it in the workflow."""


def what_a_study_computes(bo: Mapping[str, Any]) -> dict[str, Any]:
    """The ``bo`` block without its ``studies`` (each study reads its own entry) and without
    :data:`LOCATION_KEYS`: what a study's provenance records."""
    return {k: v for k, v in bo.items() if k != "studies" and k not in LOCATION_KEYS}


@dataclass(frozen=True)
class BOSettings:
    """The ``bo`` config block (``config/schema.yaml`` documents every key).

    Attributes
    ----------
    n_trials, tolerance
        A study's trials at most and its ``t`` tolerance, where the study sets none.
    pitch
        How a pitch is realised, its box and the spacing of the re-placed solves
        (``pitch_method``, ``pitch_bounds_nm``, ``pitch_spacing_nm``:
        :class:`~qdlib.layouts.pitches.PitchPlan`).
    n_startup_trials, penalty_slope, loss
        The sampler's start-up trials, the slope of the SVM penalty and the loss
        (:class:`~qdlib.tuning.plan.Sampling`, :mod:`qdlib.tuning.loss`).
    warm_start_trials, warm_start_fraction
        First trials from the training set's accepted samples (:mod:`qdlib.tuning.warm_start`).
    equalise_tol_meV
        Plunger correction inside every trial (meV); ``None``: none.
    refine
        The Newton refinement, or ``None``.
    storage, heartbeat_s
        A storage shared by every study (``None``: one SQLite file a study) and its heartbeat.
    config
        The effective block (defaults filled in), as a study's provenance records it
        (:func:`what_a_study_computes`).
    """

    n_trials: int = 200
    tolerance: float = 0.01
    pitch: PitchPlan = field(default_factory=PitchPlan)
    n_startup_trials: int = 10
    penalty_slope: float = 0.5
    warm_start_trials: int = 10
    warm_start_fraction: float = 0.1
    loss: str = "hubbard"
    equalise_tol_meV: float | None = 0.001
    refine: Refinement | None = field(default_factory=Refinement)
    storage: str | None = None
    heartbeat_s: int = 60
    config: Mapping[str, Any] = field(default_factory=dict, compare=False)

    @classmethod
    def from_config(cls, bo: Mapping[str, Any]) -> BOSettings:
        """From the effective ``bo`` block (its ``studies`` are read one by one, as
        :class:`StudySpec`)."""
        known = set(cls.__dataclass_fields__) - {"config", "refine", "pitch"}
        return cls(
            **{k: bo[k] for k in known if k in bo},
            pitch=PitchPlan.from_config(bo),
            refine=None if bo["refine"] is None else Refinement(**bo["refine"]),
            config=_frozen(what_a_study_computes(bo)),
        )

    @classmethod
    def located(cls, computes: Mapping[str, Any], bo: Mapping[str, Any]) -> BOSettings:
        """From what a study computes (a rule's ``bo`` param) and the :data:`LOCATION_KEYS`
        of the effective ``bo`` block (the workflow's config): where the study lives does
        not rerun it."""
        return cls.from_config({**computes, **{k: bo[k] for k in LOCATION_KEYS}})

    def sampling(self, *, mode: Mode, sampler: SamplerName, seed: int) -> Sampling:
        """The :class:`~qdlib.tuning.plan.Sampling` of a study in ``mode`` with ``sampler``."""
        return Sampling(
            mode=mode,
            sampler=sampler,
            seed=int(seed),
            n_startup_trials=int(self.n_startup_trials),
            penalty_slope=float(self.penalty_slope),
            refine=self.refine,
        )

    def store(self, storage: Storage, on_mismatch: MismatchPolicy) -> StudyStore:
        """Where a study lives: ``bo.storage`` when set, else ``storage`` (its own file)."""
        return StudyStore(
            storage=self.storage or storage,
            on_mismatch=on_mismatch,
            heartbeat_s=int(self.heartbeat_s),
        )


@dataclass(frozen=True)
class StudySpec:
    """One entry of ``bo.studies``: a study run once per mode and seed.

    Attributes
    ----------
    name
        The study's name (its key in ``bo.studies``).
    design
        The design it tunes.
    t_target_meV, tolerance
        Target ``|t|`` (meV) and its relative tolerance (``None``: ``bo.tolerance``).
    U_target_meV, U_tolerance, detuning_tolerance_meV
        The optional ``U`` target and tolerance, and the detuning tolerance (meV).
    target_model
        ``"card"`` (the single-particle model) or ``"effective"`` (the one-band model of the
        device's many-body levels): what the targets are on (:attr:`Targets.model`).
    modes, seeds, sampler, baseline
        Which studies the entry makes, with which sampler, and whether as a baseline.
    n_trials
        Trials at most (``None``: ``bo.n_trials``).
    config
        The entry as configured: what a study's provenance records.
    """

    name: str
    design: str
    t_target_meV: float
    tolerance: float | None = None
    U_target_meV: float | None = None
    U_tolerance: float | None = None
    detuning_tolerance_meV: float | None = None
    target_model: str = "card"
    modes: tuple[str, ...] = ("penalty",)
    seeds: tuple[int, ...] = (0,)
    sampler: SamplerName = "gp"
    baseline: bool = False
    n_trials: int | None = None
    config: Mapping[str, Any] = field(default_factory=dict, compare=False)

    @classmethod
    def from_config(cls, name: str, study: Mapping[str, Any]) -> StudySpec:
        """From the study's effective entry of ``bo.studies``."""
        known = set(cls.__dataclass_fields__) - {"name", "config", "modes", "seeds"}
        return cls(
            name=name,
            **{k: study[k] for k in known if k in study},
            modes=tuple(study.get("modes", ("penalty",))),
            seeds=tuple(int(s) for s in study.get("seeds", (0,))),
            config=_frozen(study),
        )

    def trials(self, bo: BOSettings) -> int:
        """Its trials at most: its own ``n_trials``, else ``bo.n_trials``."""
        return int(self.n_trials if self.n_trials is not None else bo.n_trials)

    def targets(
        self, bo: BOSettings, *, n_bonds: int | None = None, loss: str | None = None
    ) -> Targets:
        """What the study aims at: ``|t~|`` on one bond (``n_bonds=None``) or on each of
        ``n_bonds`` (an array's lattice), its tolerances, and the loss (default ``bo.loss``)."""
        t: float | ArrayLike = float(self.t_target_meV)
        if n_bonds is not None:
            t = np.full(n_bonds, abs(float(self.t_target_meV)))
        return Targets(
            t_meV=t,
            t_tolerance=float(bo.tolerance if self.tolerance is None else self.tolerance),
            U_meV=self.U_target_meV,
            U_tolerance=self.U_tolerance,
            detuning_tolerance_meV=self.detuning_tolerance_meV,
            loss=bo.loss if loss is None else loss,
            model=self.target_model,
        )

    def plan(
        self,
        bo: BOSettings,
        *,
        mode: Mode,
        seed: int,
        space: SearchSpace,
        initial_points: Sequence[Mapping[str, float]],
        inputs: Mapping[str, Any],
        n_bonds: int | None = None,
        loss: str | None = None,
        n_dots: int | None = None,
    ) -> StudyPlan:
        """The :class:`~qdlib.tuning.plan.StudyPlan` of this study in ``mode`` with ``seed``:
        its :meth:`targets` (``n_bonds``, ``loss`` as there), trials, sampling and the name
        ``{name}-{mode}-s{seed}``, over ``space`` from ``initial_points``."""
        return StudyPlan(
            space=space,
            targets=self.targets(bo, n_bonds=n_bonds, loss=loss),
            n_trials=self.trials(bo),
            sampling=bo.sampling(mode=mode, sampler=self.sampler, seed=seed),
            study_name=f"{self.name}-{mode}-s{seed}",
            initial_points=tuple(initial_points),
            inputs=inputs,
            n_dots=n_dots,
        )
