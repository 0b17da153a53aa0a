"""One entry point per kind of study, from the settings objects: two-dot studies, chains and
arrays on their lattice.

:func:`tune_study` serves the ``bo_study`` rule, ``qdlib tune`` and ``benchmarks/bo.py``;
:func:`tune_chain` the ``chain`` rule; :func:`tune_lattice` the ``lattice_study`` rule (a 2D
array's plungers and bond barriers, no SVM, started from its lattice table, with its inputs in
:class:`LatticeInputs`). Each takes the workflow outputs a study needs (:class:`StudyInputs`),
the study (:class:`~qdlib.tuning.settings.StudySpec`, or a chain's entry of ``chains``), the
``bo`` block (:class:`~qdlib.tuning.settings.BOSettings`) and what the studies of a run share
(:class:`StudyContext`: the voltage box, the label the SVM was trained on, the Hubbard
settings, the material, the storage and what to do with a stored study that differs), builds
the physics (:mod:`qdlib.tuning.physics`), the warm start (:mod:`qdlib.tuning.warm_start`) and
the study's plan, and runs the engine with BLAS pinned to one thread (GP trajectories repeat
only at a fixed thread count).

What a study ran on is recorded once, by :func:`inputs_digest` (a SHA-256 of each input file
as read, the Hubbard settings, the material, qdlib's version): the engine stores it with the
study and checks it on resume, and :func:`study_provenance` puts it, with the config blocks,
into the study's dataset, where ``qdlib tune`` compares it (:func:`provenance_differences`)
before it would overwrite results made by another config. ``StudyContext.on_mismatch`` goes to
the engine's :class:`~qdlib.tuning.plan.StudyStore`: ``"raise"`` (the library, ``qdlib tune``)
or ``"set_aside"`` (the workflow's rules).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import xarray as xr
from threadpoolctl import threadpool_limits

from qdlib import __version__, io
from qdlib.electrostatics.pitch import PitchStack
from qdlib.hubbard.certificate import ManyBodySettings
from qdlib.hubbard.screening import DeviceElectrostatics, device_electrostatics
from qdlib.layouts.arrays import array_bonds, diagonal_pairs, tuned_gates
from qdlib.layouts.design import DesignRecord, design_record
from qdlib.material import Material
from qdlib.states import svm
from qdlib.states.sites import HubbardSettings
from qdlib.states.svm import VoltageFilter
from qdlib.tuning.card import simulator_card
from qdlib.tuning.certified import Certifier
from qdlib.tuning.chain import ChainPlan, ChainResult, run_chain
from qdlib.tuning.chain_results import chain_dataset, chain_summary
from qdlib.tuning.engine import run_study, stored_targets
from qdlib.tuning.loss import Evaluator, Targets
from qdlib.tuning.physics import ChainPhysics, DotArray, LatticeObjective, TwoDotObjective
from qdlib.tuning.plan import MismatchPolicy, Storage, StudyPlan, StudyStore
from qdlib.tuning.results import select_trial, study_dataset, study_summary
from qdlib.tuning.settings import BOSettings, StudySpec, what_a_study_computes
from qdlib.tuning.space import SearchSpace
from qdlib.tuning.warm_start import (
    chain_warm_start,
    lattice_warm_start,
    start_pitch_nm,
    warm_start_points,
)

__all__ = [
    "INPUT_FILES",
    "LATTICE_LABEL",
    "LatticeInputs",
    "StudyContext",
    "StudyInputs",
    "file_digests",
    "inputs_digest",
    "provenance_differences",
    "read_inputs",
    "study_inputs",
    "study_provenance",
    "study_stem",
    "tune",
    "tune_chain",
    "tune_lattice",
    "tune_study",
]

INPUT_FILES = ("unit", "design", "svm_model", "trainset")
"""The files a study reads (:meth:`StudyInputs.read`), by keyword."""



@dataclass(frozen=True, eq=False)
class StudyInputs:
    """The workflow outputs a study needs: the design's unit potentials, its record and dot
    centres (``design.nc``), and the SVM and training set it is gated and warm-started by."""

    unit: xr.Dataset
    centres_nm: np.ndarray
    record: DesignRecord
    model: VoltageFilter
    trainset: xr.Dataset
    file_digests: Mapping[str, str] = field(default_factory=dict)
    """SHA-256 of each file read (:data:`INPUT_FILES`, and ``stack`` where read); empty for
    inputs built by hand, whose files a resumed study then cannot check."""
    design: xr.Dataset | None = None
    """The design record (``design.nc``) with its gates and stack, for the screened ``U`` of
    the pick's card (:func:`qdlib.hubbard.screening.device_electrostatics`); ``None``: none."""
    stack: PitchStack | None = None
    """The design's re-placed solves (``unit_potentials_vs_pitch.nc``) where it has them."""

    def electrostatics(self, hubbard: HubbardSettings) -> DeviceElectrostatics | None:
        """The carrier's image charges in this design, or ``None`` (no record, or
        ``well_width_nm = 0``)."""
        if self.design is None:
            return None
        return device_electrostatics(self.design, hubbard.well_width_nm)

    @classmethod
    def read(
        cls,
        *,
        unit: str | os.PathLike,
        design: str | os.PathLike,
        svm_model: str | os.PathLike,
        trainset: str | os.PathLike,
        stack: str | os.PathLike | None = None,
    ) -> StudyInputs:
        """Load the four files (``unit_potentials.nc``, ``design.nc``, ``svm.joblib``,
        ``trainset.nc``) and the design's ``stack`` where given, and digest them."""
        ds = io.load(design)
        files = {"unit": unit, "design": design, "svm_model": svm_model, "trainset": trainset}
        return cls(
            unit=io.load(unit),
            centres_nm=ds["dot_centre_nm"].values,
            record=design_record(ds),
            design=ds,
            model=svm.load_model(svm_model),
            trainset=io.load(trainset),
            stack=None if stack is None else PitchStack(io.load(stack)),
            file_digests=file_digests(files | ({} if stack is None else {"stack": stack})),
        )


@dataclass(frozen=True)
class StudyContext:
    """What the studies of a run share: the voltage box, the SVM's label, the physics
    settings, and where and how their studies are stored.

    Attributes
    ----------
    bounds_V
        The voltage box of every tuned gate (V): the training set's.
    hubbard, material
        How ``e``, ``t``, ``U`` are computed, and the carrier.
    storage
        The study's own storage (a SQLite path), unless ``bo.storage`` is set.
    label
        The SVM label the study is gated and warm-started by (``None``: an array's lattice).
    progress
        Show a progress bar of the trials.
    on_mismatch
        What the engine does with a stored study made with other settings or inputs:
        ``"raise"`` (the library, ``qdlib tune``) or ``"set_aside"`` (the workflow's rules).
    manybody
        The many-body certificate of the pick's card (``None``: none).
    """

    bounds_V: tuple[float, float]
    hubbard: HubbardSettings
    material: Material
    storage: Storage
    label: str | None = None
    progress: bool = False
    on_mismatch: MismatchPolicy = "raise"
    manybody: ManyBodySettings | None = None

    def __post_init__(self) -> None:
        low, high = (float(b) for b in self.bounds_V)
        object.__setattr__(self, "bounds_V", (low, high))


def file_digests(files: Mapping[str, str | os.PathLike]) -> dict[str, str]:
    """``{key: SHA-256}`` of the files (:func:`qdlib.io.file_digest`), keys sorted."""
    return {key: io.file_digest(files[key]) for key in sorted(files)}


def inputs_digest(
    digests: Mapping[str, str],
    *,
    hubbard: HubbardSettings,
    material: Material,
    manybody: ManyBodySettings | None = None,
) -> dict[str, Any]:
    """The physics a study runs on, as the engine stores and checks it (JSON-able).

    ``files`` (``digests``, from :func:`file_digests`), ``hubbard`` and ``material`` (the
    settings as dicts), ``manybody`` (only for targets on the effective model, whose trials
    it shapes), ``qdlib_version``, and ``digest``: the SHA-256 of all of these, one value to
    compare or to name a file by.
    """
    physics: dict[str, Any] = {
        "files": dict(sorted(digests.items())),
        "hubbard": asdict(hubbard),
        "material": asdict(material),
    }
    if manybody is not None:
        physics["manybody"] = asdict(manybody)
    record = io.jsonable({**physics, "qdlib_version": __version__})
    return {**record, "digest": io.json_digest(record)}


def study_provenance(
    inputs: Mapping[str, Any],
    *,
    study: Mapping[str, Any],
    bo: Mapping[str, Any],
    bounds_V: Sequence[float],
    label: str,
    mode: str,
    seed: int,
) -> str:
    """Provenance JSON of a two-dot study's dataset: the config slices its rule reads (``bo``
    as :func:`~qdlib.tuning.settings.what_a_study_computes` gives it), its mode and seed,
    and the ``inputs`` (:func:`inputs_digest`)."""
    return io.provenance(
        study=dict(study),
        bo=what_a_study_computes(bo),
        bounds_V=list(bounds_V),
        label=label,
        mode=mode,
        seed=int(seed),
        inputs=dict(inputs),
    )


_MAY_CHANGE = frozenset(
    {
        "qdlib_version",  # inputs.qdlib_version is compared
        "study.n_trials",  # a study extends; n_trials is its total
        "bo.n_trials",
        "bo.tolerance",  # the tolerances only judge the trials, as in the engine
        "study.tolerance",
        "study.U_tolerance",
        "study.detuning_tolerance_meV",
        "study.modes",  # other modes and seeds are other studies
        "study.seeds",
        "study.baseline",  # which runs make the study, not its trials
    }
)


def provenance_differences(stored: str | None, current: str) -> dict[str, tuple[Any, Any]]:
    """Where a dataset's ``provenance`` (``stored``; None: it has none) and the one the current
    config would write (:func:`study_provenance`) differ in what shapes the trials, by dotted
    key (:func:`qdlib.io.differences`). Trial counts and the tolerances may differ, as on
    resume; the ``U`` target is part of the loss, as the engine stores it."""
    old = {} if stored is None else json.loads(stored)
    if not old:
        return {"provenance": ("missing", "recorded")}
    diff = io.differences(old, json.loads(current))
    if any(k.startswith("inputs.") and k != "inputs.digest" for k in diff):
        diff.pop("inputs.digest", None)  # the digest of what is named anyway
    return {k: v for k, v in diff.items() if k not in _MAY_CHANGE}


def study_stem(results: str | os.PathLike, design: str, study: str, mode: str, seed: int) -> Path:
    """``{results}/{design}/bo/{study}-{mode}-s{seed}``: the study's ``.nc``, ``.json`` and
    ``.db`` share it."""
    return Path(results) / design / "bo" / f"{study}-{mode}-s{seed}"


def tune_study(
    inputs: StudyInputs,
    *,
    spec: StudySpec,
    bo: BOSettings,
    context: StudyContext,
    mode: str,
    seed: int,
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """Run (or resume) the two-dot study ``spec`` in one mode and seed.

    The tuned gates are the design record's window, the other gates at its fixed voltages;
    with ``bo.warm_start_trials > 0`` the first trials are accepted training samples
    (:func:`qdlib.tuning.warm_start.warm_start_points`) at the nominal pitch. Returns the
    Optuna study, its trials as a Dataset (its ``provenance`` attribute
    :func:`study_provenance`) and the JSON-able summary.
    """
    record = inputs.record
    window = record.window_gates
    trainset_gates = [str(g) for g in inputs.trainset["gate"].values]
    if trainset_gates != list(window):
        raise ValueError(f"the training set's gates {trainset_gates} are not the window {window}")
    low, high = context.bounds_V
    dots = DotArray(
        unit=inputs.unit,
        tuned=window,
        fixed_V=record.fixed_voltages_V,
        centres_nm=inputs.centres_nm,
        bounds_V=(low, high),
        material=context.material,
        hubbard=context.hubbard,
        seed=seed,
        stack=inputs.stack if bo.pitch.replaced else None,
    )
    # A design without a stack under replaced (an image, shapes or GDSII layout, whose gates
    # qdlib cannot re-place) keeps its drawn pitch, so that no study pretends to vary it; the
    # workflow and qdlib tune pass a model design's stack.
    pitch_bounds = bo.pitch.search_box(
        record.nominal_pitch_nm, None if dots.stack is None else dots.stack.bounds_nm
    )
    initial = warm_start_points(
        inputs.trainset,
        n=int(bo.warm_start_trials),
        label=context.label,
        seed=seed,
        pitch_nm=start_pitch_nm(record, pitch_bounds),
        lowest_barrier_fraction=float(bo.warm_start_fraction),
    )
    equalise = bo.equalise_tol_meV
    certifier = _certifier(spec.targets(bo), context)
    plan = spec.plan(
        bo, mode=mode, seed=seed,
        space=SearchSpace.box(window, voltage_bounds_V=(low, high), pitch_bounds_nm=pitch_bounds),
        initial_points=initial,
        inputs=study_inputs(inputs.file_digests, spec, context),
    )
    return _run_and_describe(
        TwoDotObjective(dots=dots, svm=inputs.model, equalise_tol_meV=equalise,
                        certifier=certifier),
        TwoDotObjective(dots=dots.deterministic(), svm=inputs.model, equalise_tol_meV=equalise),
        plan,
        bo.store(context.storage, context.on_mismatch),
        electrostatics=inputs.electrostatics(context.hubbard),
        provenance=study_provenance(
            plan.inputs, study=spec.config, bo=bo.config, bounds_V=context.bounds_V,
            label=context.label, mode=mode, seed=seed,
        ),
        progress=context.progress,
        manybody=context.manybody,
    )


def _certifier(targets: Targets, context: StudyContext) -> Certifier | None:
    """The certifier of a study with targets on the effective model (``None`` otherwise)."""
    if targets.model != "effective":
        return None
    if context.manybody is None:
        raise ValueError("targets on the effective model need the many-body certificate: "
                         "set the manybody config block (it is null)")
    return Certifier(settings=context.manybody, targets=targets)


def study_inputs(
    digests: Mapping[str, str], spec: StudySpec, context: StudyContext
) -> dict[str, Any]:
    """The inputs record (:func:`inputs_digest`) a study of ``spec`` stores and checks: the
    many-body settings join it when its targets are on the effective model."""
    manybody = context.manybody if spec.target_model == "effective" else None
    return inputs_digest(digests, hubbard=context.hubbard, material=context.material,
                         manybody=manybody)


def _run_and_describe(
    objective: Evaluator,
    probe: Evaluator,
    plan: StudyPlan,
    store: StudyStore,
    *,
    electrostatics: DeviceElectrostatics | None,
    provenance: str,
    progress: bool,
    manybody: ManyBodySettings | None = None,
    lattice: tuple[Sequence[tuple[int, int]], Sequence[tuple[int, int]]] | None = None,
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """The engine on a study's physics (``objective``, its deterministic ``probe``), then its
    dataset, summary and the pick's simulator card, all on the targets the study stored.
    ``lattice`` (an array's bonds and diagonals): the card reads ``t`` there, at the design
    as drawn; ``None``: a chain's bonds at the pick's pitch."""
    dots = objective.dots
    with threadpool_limits(limits=1):
        result = run_study(objective, plan, store, probe=probe, progress=progress)
    dataset = study_dataset(result)
    summary = study_summary(result)
    pick = select_trial(result)
    summary["card"] = None
    if np.all(np.isfinite(pick.t_meV)):  # an accepted pick: a simulator to describe
        where = {} if lattice is None else {"bonds": lattice[0], "diagonals": lattice[1]}
        card, arrays = simulator_card(
            dots, pick.voltages_V, pick.pitch_nm if lattice is None else None,
            targets=stored_targets(result), electrostatics=electrostatics,
            manybody=manybody, **where,
        )
        summary["card"] = card
        dataset = dataset.merge(arrays, combine_attrs="override")
    dataset.attrs["provenance"] = provenance
    return result, dataset, summary


def tune_chain(
    inputs: StudyInputs,
    *,
    name: str,
    chain: Mapping[str, Any],
    bo: BOSettings,
    context: StudyContext,
) -> tuple[ChainResult, xr.Dataset, dict[str, Any]]:
    """Run (or resume) the chain ``name`` (config ``chain``) bond by bond.

    ``inputs`` holds the chain design's unit potentials and record, with the SVM and training
    set of its two-dot ``svm_design``; every gate of the chain is tuned. Returns the chain
    result, its Dataset (``provenance``: the chain's config, ``bo`` without ``studies`` and
    the :func:`inputs_digest`) and its JSON-able summary.
    """
    seed, equalise = int(chain["seed"]), bo.equalise_tol_meV
    dots = DotArray(
        unit=inputs.unit,
        tuned=inputs.record.gates,
        fixed_V={},
        centres_nm=inputs.centres_nm,
        bounds_V=tuple(context.bounds_V),
        material=context.material,
        hubbard=context.hubbard,
        seed=seed,
    )
    physics = ChainPhysics(dots=dots, svm=inputs.model, equalise_tol_meV=equalise)
    probe = ChainPhysics(dots=dots.deterministic(), svm=inputs.model, equalise_tol_meV=equalise)
    # A pitch a bond: no stack realises it, so under bo.pitch_method replaced the chain keeps
    # its drawn pitch.
    pitch_bounds = bo.pitch.search_box(inputs.record.nominal_pitch_nm, None)
    start = chain_warm_start(
        inputs.trainset,
        physics.decisions,
        n=int(bo.warm_start_trials),
        label=context.label,
        pitch_nm=start_pitch_nm(inputs.record, pitch_bounds),
        seed=seed,
        lowest_barrier_fraction=float(bo.warm_start_fraction),
    )
    record = inputs_digest(inputs.file_digests, hubbard=context.hubbard,
                           material=context.material)
    plan = ChainPlan(
        n_dots=int(chain["n_dots"]),
        n_trials=int(chain["n_trials"]),
        t_target_meV=float(chain["t_target_meV"]),
        pitch_bounds_nm=pitch_bounds,
        voltage_bounds_V=context.bounds_V,
        tolerance=float(chain["tolerance"]),
        detuning_tolerance_meV=chain["detuning_tolerance_meV"],
        loss=bo.loss,
        sampling=bo.sampling(mode=chain["mode"], sampler="gp", seed=seed),
        study_name=name,
        initial_points=start,
        uniform_barriers=bool(chain["uniform_barriers"]),
        mirror_start=bool(chain["mirror_start"]),
        inputs=record,
        polish_trials=int(chain["polish_trials"]),
    )
    with threadpool_limits(limits=1):
        result = run_chain(physics.classify, physics.evaluate, plan,
                           bo.store(context.storage, context.on_mismatch),
                           chain_probe=probe.evaluate, progress=context.progress)
    dataset = chain_dataset(result)
    summary = chain_summary(result)
    summary["card"] = None
    if np.all(np.isfinite(result.steps[-1].selection.t_meV)):
        targets = Targets(
            t_meV=np.full(result.n_dots - 1, abs(float(chain["t_target_meV"]))),
            t_tolerance=float(chain["tolerance"]),
            detuning_tolerance_meV=chain["detuning_tolerance_meV"],
        )
        card, arrays = simulator_card(dots, result.voltages_V, result.pitch_nm, targets=targets,
                                      electrostatics=inputs.electrostatics(context.hubbard),
                                      manybody=context.manybody)
        summary["card"] = card
        dataset = dataset.merge(arrays, combine_attrs="override")
    dataset.attrs["provenance"] = io.provenance(chain=dict(chain), bo=dict(bo.config),
                                                inputs=record)
    return result, dataset, summary


@dataclass(frozen=True, eq=False)
class LatticeInputs:
    """The workflow outputs an array's study needs: its unit potentials, its record
    (``design.nc``: gates, dot centres, stack) and its lattice table (``hubbard_lattice.nc``:
    the array's shape, the voltages of its fixed gates and the valid rows it starts from)."""

    unit: xr.Dataset
    design: xr.Dataset
    table: xr.Dataset
    file_digests: Mapping[str, str] = field(default_factory=dict)
    """SHA-256 of each file read; empty for inputs built by hand."""

    @classmethod
    def read(
        cls, *, unit: str | os.PathLike, design: str | os.PathLike, table: str | os.PathLike
    ) -> LatticeInputs:
        """Load ``unit_potentials.nc``, ``design.nc`` and ``hubbard_lattice.nc`` and digest
        them."""
        return cls(
            unit=io.load(unit),
            design=io.load(design),
            table=io.load(table),
            file_digests=file_digests({"unit": unit, "design": design, "table": table}),
        )


def tune_lattice(
    inputs: LatticeInputs,
    *,
    spec: StudySpec,
    bo: BOSettings,
    context: StudyContext,
    mode: str,
    seed: int,
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """Run (or resume) the study ``spec`` of a 2D array on its lattice, in one mode and seed.

    Tuned: every plunger and every bond's barrier (:func:`qdlib.layouts.arrays.tuned_gates`);
    every other gate (closing bars, screens) at the lattice table's voltages. ``t`` is targeted
    on every bond and scored on all of them (``loss="lattice"``), the plungers are equalised in
    every trial (``bo.equalise_tol_meV``), the pitch is the design's as drawn, and the first
    trials are the table's valid rows closest to the target (:func:`lattice_warm_start`, at
    most ``bo.warm_start_trials``; with the Newton refinement only those within its basin, or
    the closest). Returns as :func:`tune_study`; the summary's card holds ``t`` on the
    lattice's bonds.
    """
    if bo.loss == "paper":
        raise ValueError("bo.loss 'paper' scores one bond; a study of an array scores every "
                         "bond of its lattice: use bo.loss 'hubbard'")
    table, unit = inputs.table, inputs.unit
    shape = [int(k) for k in np.atleast_1d(table.attrs["shape"])]
    bonds = tuple(b.dots for b in array_bonds(shape))
    tuned = tuned_gates(shape)
    base = np.asarray(table.attrs["base_voltages_V"], dtype=float)
    gates = [str(g) for g in unit["gate"].values]
    if list(np.atleast_1d(table.attrs["gates"])) != gates:
        raise ValueError("the lattice table was made on other gates than the unit potentials")
    low, high = context.bounds_V
    dots = DotArray(
        unit=unit,
        tuned=tuned,
        fixed_V={g: float(v) for g, v in zip(gates, base, strict=True) if g not in tuned},
        centres_nm=inputs.design["dot_centre_nm"].values,
        bounds_V=(low, high),
        material=context.material,
        hubbard=context.hubbard,
        seed=seed,
    )
    initial = lattice_warm_start(table, tuned, n=int(bo.warm_start_trials),
                                 t_target_meV=abs(float(spec.t_target_meV)),
                                 within=None if bo.refine is None else 1 + bo.refine.basin)
    if not initial:
        raise ValueError(f"study {spec.name!r}: the lattice table has no valid row to start "
                         "from; sweep its barriers where the array holds a valid model")
    pitch = design_record(inputs.design).nominal_pitch_nm
    equalise = bo.equalise_tol_meV
    certifier = _certifier(spec.targets(bo, n_bonds=len(bonds), loss="lattice"), context)
    plan = spec.plan(
        bo, mode=mode, seed=seed,
        space=SearchSpace.box(tuned, voltage_bounds_V=(low, high),
                              pitch_bounds_nm=(pitch, pitch)),
        initial_points=initial,
        inputs=study_inputs(inputs.file_digests, spec, context),
        n_bonds=len(bonds), loss="lattice", n_dots=len(dots.centres_nm),
    )
    return _run_and_describe(
        LatticeObjective(dots=dots, bonds=bonds, equalise_tol_meV=equalise,
                         certifier=certifier),
        LatticeObjective(dots=dots.deterministic(), bonds=bonds, equalise_tol_meV=equalise),
        plan,
        bo.store(context.storage, context.on_mismatch),
        electrostatics=device_electrostatics(inputs.design, context.hubbard.well_width_nm),
        provenance=study_provenance(
            plan.inputs, study=spec.config, bo=bo.config, bounds_V=context.bounds_V,
            label=LATTICE_LABEL, mode=mode, seed=seed,
        ),
        progress=context.progress,
        manybody=context.manybody,
        lattice=(bonds, diagonal_pairs(shape)),
    )


LATTICE_LABEL = "lattice"
"""What a study of an array records for the SVM label it was gated by: none, its lattice."""


def read_inputs(files: Mapping[str, str | os.PathLike]) -> StudyInputs | LatticeInputs:
    """A study's inputs from its files by keyword (a rule's input, ``qdlib.cli.study_files``):
    an array's (the files hold its lattice ``table``), else a two-dot study's."""
    if "table" in files:
        return LatticeInputs.read(**files)
    return StudyInputs.read(**files)


def tune(
    inputs: StudyInputs | LatticeInputs, **kwargs: Any
) -> tuple[optuna.Study, xr.Dataset, dict[str, Any]]:
    """:func:`tune_lattice` for an array's inputs (no SVM: the context's label is not
    read), else :func:`tune_study`; ``kwargs`` are theirs."""
    if isinstance(inputs, LatticeInputs):
        return tune_lattice(inputs, **kwargs)
    return tune_study(inputs, **kwargs)
