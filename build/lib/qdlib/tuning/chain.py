"""Iterative Bayesian optimisation of an ``N``-dot chain, one bond at a time (paper Fig. 7, 8).

The chain has gates ``B0 P0 B1 P1 ... P{N-1} B{N}`` (``2N + 1`` voltages) and ``N - 1``
pitches ``a_j`` (bond ``j`` joins dots ``j`` and ``j + 1``). Step 0 optimises the first five
voltages ``B0 P0 B1 P1 B2`` and ``a_0`` for ``t_0``; step ``k >= 1`` freezes everything found so
far and optimises ``(P_{k+1}, B_{k+2}, a_k)`` for ``t_k``. ``N - 1`` steps, each a
:func:`qdlib.tuning.engine.run_study` of dimension 6 or 3, whatever ``N`` (the polish below: ``N +
3``); one
less with a fixed pitch (equal pitch bounds), which leaves a step with tied barriers only the
plungers to move its bond.

The physics enters as two callables:

``classify(window_V, pitch_nm) -> decision``
    The two-dot SVM on one five-voltage window ``(B_j P_j B_{j+1} P_{j+1} B_{j+2})`` with the
    pitch of bond ``j`` (a two-dot model may ignore the pitch); > 0 accepts. A trial is
    accepted by the SVM when every window holding a free parameter is; the windows of
    earlier bonds are fully frozen and were accepted in their own step, so in practice this is
    the one window of the step's bond (the window ending at ``B_{k+2}``). The trial's decision
    value is the smallest over those windows.
``chain_evaluate(voltages_V, pitch_nm, n_dots) -> ChainEvaluation``
    Hubbard parameters of the chain so far, its first ``n_dots = k + 2`` dots in step ``k``,
    from the potential of all ``2N + 1`` gates (``voltages_V``) at the pitches ``pitch_nm``
    ``(N - 1,)``; called only for SVM-accepted trials, so ``t`` of every bond so far is
    recomputed in every trial (a new gate also moves the earlier ``t``: the paper saw ``t_0``
    vary by about 25 % while step 1 targeted ``t_1``). Gates and pitches not optimised yet
    hold their start values (``start_voltages_V``, ``start_pitch_nm``); the dots under them
    are not part of the model yet, since at those start values they need not hold a well
    (step 0 of a 3-dot chain with ``P2 = B3 = 0 V`` has none under ``P2``, and a whole-chain
    solve would reject every trial). The later bonds' ``t`` are NaN in the step's trials.
    With ``mirror_start`` they instead follow the trial as its mirror image and the model
    holds every dot that gives gates to (``n_dots`` up to ``2k + 3``).

The loss of step ``k`` is that of ``t_k`` alone (one target at a time, as in the paper), but a
trial counts as on target, for stopping and for the pick, only when every bond ``0 ... k`` is
within the tolerance (paper: 10 %). The pick of each step is
:func:`qdlib.tuning.results.select_trial`'s:
the trial closest to target over all those bonds, else the lowest summed loss over them
(flagged). Step ``k``'s study is ``{study_name}.step{k}`` in the shared storage; its
frozen values are stored with it, so rerunning :func:`run_chain` resumes every step (finished
steps replay their pick from the database) and refuses a study whose frozen values changed.

Polish. Freezing can make the last pick miss: a later dot's gates and the plunger correction move
the earlier bonds' ``t``, and the last step has no parameter left that moves them
(``docs/design.md``, "Chains"). With ``polish_trials`` and a Newton refinement, a last study
``{study_name}.polish`` then frees every barrier and the last step's gates and pitch (a study
holds one pitch), and puts every bond on target at once with Newton trials on the virtual gates,
from the last pick, with a basin of :data:`POLISH_BASIN`. Its sampler trials, where Newton
stops, chase the last bond's loss only, so the polish runs only when the last pick misses with
every bond inside that basin. It resumes like the steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import optuna
from numpy.typing import ArrayLike

from qdlib._util import freeze_vectors as _freeze_vectors
from qdlib._util import read_only as _read_only
from qdlib.layouts.shapes import model_gate_names
from qdlib.tuning.engine import run_study
from qdlib.tuning.loss import Evaluation, Evaluator, Targets
from qdlib.tuning.plan import Sampling, StudyPlan, StudyStore
from qdlib.tuning.results import Selection, select_trial
from qdlib.tuning.space import PITCH, SearchSpace

__all__ = [
    "DEFAULT_CHAIN_TOLERANCE",
    "POLISH_BASIN",
    "WINDOW",
    "ChainEvaluation",
    "ChainEvaluator",
    "ChainPlan",
    "ChainResult",
    "ChainStep",
    "Classifier",
    "StepStart",
    "barrier_gates",
    "classified_windows",
    "free_gates",
    "run_chain",
    "window",
]

WINDOW = 5
"""Voltages a two-dot window holds: ``B_j P_j B_{j+1} P_{j+1} B_{j+2}``."""

DEFAULT_CHAIN_TOLERANCE = 0.1
"""The paper's 10 % on every bond."""

POLISH_BASIN = 9.0
"""The polish's Newton refinement starts from trials with every bond within a factor 10 of
target: ``ln |t|`` is close to linear in the barrier voltages over that range, and the last
pick is the only start there is."""


@dataclass(frozen=True, eq=False)
class ChainEvaluation:
    """Hubbard parameters of a whole chain of ``N`` dots.

    Attributes
    ----------
    t_meV, J_meV
        ``(N - 1,)`` hopping and superexchange per bond (meV); ``J`` may be empty.
    U_meV, e_meV
        ``(N,)`` on-site Coulomb and on-site energies (meV); may be empty.
    accepted
        ``False`` when a physical check after the SVM fails (e.g. misaligned levels, a lost
        well): the trial then scores like an SVM rejection.
    invalid_reason
        Why, when not accepted.
    projection_weight
        ``(N,)`` per dot, where computed.
    voltages_V
        ``(2N + 1,)`` the whole chain's voltages as evaluated, when the physics moved them
        (plungers corrected to equal on-site energies, frozen ones included); empty: as
        given.
    """

    t_meV: np.ndarray
    U_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    e_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    J_meV: np.ndarray = field(default_factory=lambda: np.empty(0))
    accepted: bool = True
    invalid_reason: str = ""
    projection_weight: np.ndarray = field(default_factory=lambda: np.empty(0))
    voltages_V: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        _freeze_vectors(
            self, ("t_meV", "U_meV", "e_meV", "J_meV", "projection_weight", "voltages_V")
        )
        object.__setattr__(self, "accepted", bool(self.accepted))
        if not self.accepted and not self.invalid_reason:
            object.__setattr__(self, "invalid_reason", "refused by the chain's physics")


Classifier = Callable[[np.ndarray, float], float]
"""``classify(window_V (5,), pitch_nm) -> decision`` (> 0: accepted)."""

ChainEvaluator = Callable[[np.ndarray, np.ndarray, int], ChainEvaluation]
"""``chain_evaluate(voltages_V (2N + 1,), pitch_nm (N - 1,), n_dots)`` -> the first ``n_dots``."""

StepStart = Callable[[int, np.ndarray, np.ndarray], list[dict[str, float]]]
"""``initial_points(step, voltages_V (2N + 1,), pitch_nm (N - 1,))`` -> the step's first trials."""


@dataclass(frozen=True, eq=False)
class ChainStep:
    """One step of :func:`run_chain`.

    Attributes
    ----------
    step
        Step number ``k``, also the bond it targets (``N - 1``: the polish, every bond).
    free
        Indices of the gates optimised in this step (with the pitch ``a_k``).
    start_voltages_V, start_pitch_nm
        The chain before the step (frozen parts and start values).
    study
        The step's Optuna study.
    selection
        The picked trial.
    voltages_V, pitch_nm
        The chain after the step: the start with the pick's free values in place.
    tied
        ``(gate, source)`` index pairs: ``gate`` is set to ``source``'s voltage in every
        trial (``uniform_barriers``, ``mirror_start``), in this order.
    tied_pitch
        ``(bond, source)`` pairs of pitches set the same way (``mirror_start``).
    n_model_dots
        Dots in the step's Hubbard model: the first ``k + 2``, or with ``mirror_start``
        also those the mirror gives gates to.
    pitch_bond
        The bond whose pitch the step optimises (``k``; the last bond in the polish); every
        bond up to it is targeted.
    polish
        The polish study (``step = N - 1``, every bond targeted).
    """

    step: int
    free: tuple[int, ...]
    start_voltages_V: np.ndarray
    start_pitch_nm: np.ndarray
    study: optuna.Study
    selection: Selection
    voltages_V: np.ndarray
    pitch_nm: np.ndarray
    tied: tuple[tuple[int, int], ...] = ()
    tied_pitch: tuple[tuple[int, int], ...] = ()
    n_model_dots: int = 0
    pitch_bond: int | None = None
    polish: bool = False

    def __post_init__(self) -> None:
        if self.pitch_bond is None:
            object.__setattr__(self, "pitch_bond", self.step)

    @property
    def n_targeted(self) -> int:
        """Bonds ``0 .. n_targeted - 1`` the step puts on target."""
        return self.pitch_bond + 1


@dataclass(frozen=True, eq=False)
class ChainResult:
    """Outcome of :func:`run_chain`: the steps and the settings they ran with."""

    gates: tuple[str, ...]
    t_target_meV: np.ndarray
    tolerance: float
    mode: str
    sampler: str
    seed: int
    low_V: np.ndarray
    high_V: np.ndarray
    pitch_bounds_nm: np.ndarray
    steps: tuple[ChainStep, ...]

    @property
    def n_dots(self) -> int:
        """Number of dots ``N``."""
        return len(self.t_target_meV) + 1

    @property
    def voltages_V(self) -> np.ndarray:
        """Final ``(2N + 1,)`` gate voltages (V)."""
        return self.steps[-1].voltages_V

    @property
    def pitch_nm(self) -> np.ndarray:
        """Final ``(N - 1,)`` pitches (nm)."""
        return self.steps[-1].pitch_nm

    @property
    def within_tolerance(self) -> bool:
        """Whether the last pick meets every bond's target within the tolerance."""
        return self.steps[-1].selection.meets_targets


def window(bond: int) -> slice:
    """Gate indices of the two-dot window of ``bond``: ``B_j P_j B_{j+1} P_{j+1} B_{j+2}``."""
    return slice(2 * bond, 2 * bond + WINDOW)


def free_gates(step: int) -> tuple[int, ...]:
    """Gate indices optimised in ``step``: ``B0 P0 B1 P1 B2``, then ``(P_{k+1}, B_{k+2})``."""
    if int(step) != step or step < 0:
        raise ValueError(f"step must be an integer >= 0, got {step!r}")
    return tuple(range(WINDOW)) if step == 0 else (2 * step + 3, 2 * step + 4)


def barrier_gates(n_dots: int) -> tuple[int, ...]:
    """Gate indices of the barriers ``B0 .. B_N``: the polish's free gates."""
    return tuple(range(0, 2 * int(n_dots) + 1, 2))


def classified_windows(step: int) -> tuple[int, ...]:
    """Bonds ``j <= step`` whose window holds a free gate of ``step`` or whose pitch is free."""
    free = set(free_gates(step))
    return tuple(
        j
        for j in range(step + 1)
        if j == step or free & set(range(window(j).start, window(j).stop))
    )


@dataclass(frozen=True, eq=False)
class ChainPlan:
    """A chain optimised bond by bond (module docstring): what :func:`run_chain` runs.

    The defaults are the paper's procedure (no tied or mirrored gates, no polish); the config's
    ``chains`` entries set their own (:func:`qdlib.tuning.studies.tune_chain`).

    Attributes
    ----------
    n_dots
        Number of dots ``N >= 2``.
    n_trials
        COMPLETE trials per step (paper: 1000).
    t_target_meV
        Target ``|t|`` (meV): one for every bond, or ``(N - 1,)``; stored as ``(N - 1,)``.
    pitch_bounds_nm
        ``(low, high)`` for every pitch, or ``(N - 1, 2)`` (nm); stored as ``(N - 1, 2)``.
    voltage_bounds_V
        ``(low, high)`` for every gate, or ``(2N + 1, 2)`` (V); stored as ``(2N + 1, 2)``.
    tolerance
        Relative tolerance on every targeted ``|t|`` (default 10 %).
    detuning_tolerance_meV
        Largest ``max_ij |e_i - e_j|`` of a pick on target (meV), or ``None``.
    loss
        ``"hubbard"`` or ``"paper"`` (:mod:`qdlib.tuning.loss`).
    sampling
        Mode, sampler, seed and refinement of every step (:class:`~qdlib.tuning.plan.Sampling`);
        step ``k`` uses a seed derived from ``(seed, k)``, and the Newton refinement moves the
        step's free gates and pitch to put every bond up to the step on target.
    study_name
        Prefix of the step studies ``{study_name}.step{k}`` and of ``{study_name}.polish``.
    start_voltages_V, start_pitch_nm
        The chain before step 0: the values of gates and pitches not optimised yet (default:
        the centres of their bounds); checked inside the bounds.
    initial_points
        ``initial_points(step, voltages_V, pitch_nm)`` -> the step's first trials, as a
        :class:`~qdlib.tuning.plan.StudyPlan` takes them (keys: the step's free gates and
        :data:`qdlib.tuning.space.PITCH`), given the chain as it stands before the step
        (earlier steps' picks in place). Called once a step; ``None`` starts every step
        uniformly.
    uniform_barriers
        Every step but the last sets its new outer barrier to its inner one, ``B_{k+2} =
        B_{k+1}`` in every trial, instead of tuning it: step 0 tunes ``B0 P0 B1 P1`` and
        ``a_0``, step ``k`` only ``P_{k+1}`` and ``a_k``; the last step tunes its ``P`` and
        outer ``B`` (the chain's end) as in the paper. The frozen outer barrier becomes the
        next bond's barrier; left free (the paper's procedure) step 0 picks whatever ``B2``
        its two-dot window likes (``docs/design.md``, "Chains"). Initial points drop the keys
        of tied gates.
    mirror_start
        In step ``k`` the gates and pitches not tuned yet follow the trial as its mirror
        image about the new plunger ``P_{k+1}`` (gate ``2p - j`` for gate ``j``, bond
        ``2k + 1 - j`` for bond ``j``, where those exist), and the Hubbard model holds every dot
        whose gates that defines, instead of keeping the start values and only the first
        ``k + 2`` dots. The chain then exists from step 0 and each step starts from the
        configuration it was tuned in. The SVM still judges only the windows of bonds ``<= k``.
    inputs
        As :attr:`qdlib.tuning.plan.StudyPlan.inputs`, for every step. When step ``k``'s
        stored study is set aside, a SQLite file goes aside whole and steps ``0 .. k-1``
        (checked and resumed just before) are copied back into the fresh one.
    polish_trials
        Trials of the polish study (module docstring) when the last pick misses a target
        but has every bond within :data:`POLISH_BASIN` (or the refinement's wider basin) of
        its target; 0: no polish. Needs ``sampling.refine``; none for two dots.
    """

    n_dots: int
    n_trials: int
    t_target_meV: float | ArrayLike
    pitch_bounds_nm: ArrayLike
    voltage_bounds_V: ArrayLike = (-2.0, 2.0)
    tolerance: float = DEFAULT_CHAIN_TOLERANCE
    detuning_tolerance_meV: float | None = None
    loss: str = "hubbard"
    sampling: Sampling = field(default_factory=Sampling)
    study_name: str = "chain"
    start_voltages_V: ArrayLike | None = None
    start_pitch_nm: ArrayLike | None = None
    initial_points: StepStart | None = None
    uniform_barriers: bool = False
    mirror_start: bool = False
    inputs: Mapping[str, Any] | None = None
    polish_trials: int = 0

    def __post_init__(self) -> None:
        n_dots, polish = self.n_dots, self.polish_trials
        if int(n_dots) != n_dots or n_dots < 2:
            raise ValueError(f"n_dots must be an integer >= 2, got {n_dots!r}")
        if int(polish) != polish or polish < 0:
            raise ValueError(f"polish_trials must be an integer >= 0, got {polish!r}")
        if polish and self.sampling.refine is None:
            raise ValueError("polish_trials needs refine: the polish is a Newton refinement")
        n_dots, n_bond = int(n_dots), int(n_dots) - 1
        targets = np.array(self.t_target_meV, dtype=float)
        if targets.ndim == 0:
            targets = np.full(n_bond, targets)
        if targets.shape != (n_bond,) or not np.all(np.isfinite(targets) & (targets != 0)):
            raise ValueError(
                f"t_target_meV must be one finite non-zero value or {n_bond} of them, "
                f"got {self.t_target_meV!r}"
            )
        gates = model_gate_names(n_dots)
        bounds = _bounds(self.voltage_bounds_V, len(gates), "voltage_bounds_V")
        pitch_bounds = _bounds(self.pitch_bounds_nm, n_bond, "pitch_bounds_nm", fixed_ok=True)
        if not np.all(pitch_bounds[:, 0] > 0):
            raise ValueError(f"pitch_bounds_nm must be positive, got {pitch_bounds.tolist()}")
        starts = {
            "start_voltages_V": _start(self.start_voltages_V, bounds,
                                       [f"gate {g}" for g in gates], "V"),
            "start_pitch_nm": _start(self.start_pitch_nm, pitch_bounds,
                                     [f"a_{j}" for j in range(n_bond)], "nm"),
        }
        for name, value in {"n_dots": n_dots, "t_target_meV": targets, "voltage_bounds_V": bounds,
                            "pitch_bounds_nm": pitch_bounds, **starts}.items():
            object.__setattr__(self, name, _read_only(value) if name != "n_dots" else value)

    @property
    def gates(self) -> tuple[str, ...]:
        """``B0 P0 B1 ... P{N-1} B{N}``."""
        return model_gate_names(self.n_dots)

    @property
    def basin(self) -> float:
        """The polish's basin: :data:`POLISH_BASIN`, or the refinement's if wider."""
        refine = self.sampling.refine
        return max(refine.basin, POLISH_BASIN) if refine else POLISH_BASIN


def run_chain(
    classify: Classifier,
    chain_evaluate: ChainEvaluator,
    plan: ChainPlan,
    store: StudyStore | None = None,
    *,
    chain_probe: ChainEvaluator | None = None,
    threads: int | None = 1,
    progress: bool = False,
) -> ChainResult:
    """Optimise a chain bond by bond (module docstring), one study a step.

    Parameters
    ----------
    classify, chain_evaluate
        The physics, see :data:`Classifier` and :data:`ChainEvaluator`.
    plan
        The chain's targets, boxes, sampling and starts (:class:`ChainPlan`).
    store
        Where every step's study lives (:class:`~qdlib.tuning.plan.StudyStore`; ``None``: in
        memory).
    chain_probe
        The deterministic twin of ``chain_evaluate`` the Newton refinement differentiates
        (default: ``chain_evaluate``).
    threads, progress
        As :func:`qdlib.tuning.engine.run_study`, for every step.

    Raises
    ------
    ValueError
        For malformed physics output, or a stored step made with other settings
        (``store.on_mismatch="raise"``).
    """
    run = _ChainRun(classify, chain_evaluate, chain_probe or chain_evaluate, plan,
                    StudyStore() if store is None else store, threads, progress)
    n_bond = plan.n_dots - 1
    voltages, pitches = plan.start_voltages_V.copy(), plan.start_pitch_nm.copy()
    steps: list[ChainStep] = []
    for k in range(n_bond):
        ties = _ties(k, n_bond) if plan.uniform_barriers else ()
        free = tuple(i for i in free_gates(k) if i not in dict(ties))
        mirror, mirror_pitch, n_model = (_mirror(k, plan.n_dots) if plan.mirror_start
                                         else ((), (), k + 2))
        starts = (plan.initial_points(k, voltages.copy(), pitches.copy())
                  if plan.initial_points else [])
        steps.append(run.step(k, voltages, pitches, free, ties + mirror, mirror_pitch, n_model,
                              starts))
        voltages, pitches = steps[-1].voltages_V.copy(), steps[-1].pitch_nm.copy()
    last = steps[-1].selection
    if plan.polish_trials and n_bond > 1 and not last.meets_targets and _within(
            last.t_meV, plan.t_target_meV, plan.basin):
        free = tuple(sorted({*barrier_gates(plan.n_dots), *steps[-1].free}))
        start = {plan.gates[i]: float(voltages[i]) for i in free} | {PITCH: float(pitches[-1])}
        steps.append(run.step(n_bond, voltages, pitches, free, (), (), plan.n_dots, [start],
                              polish=True))
    bounds = plan.voltage_bounds_V
    return ChainResult(
        gates=plan.gates,
        t_target_meV=_read_only(np.abs(plan.t_target_meV)),
        tolerance=float(plan.tolerance),
        mode=plan.sampling.mode,
        sampler=plan.sampling.sampler,
        seed=int(plan.sampling.seed),
        low_V=_read_only(bounds[:, 0]),
        high_V=_read_only(bounds[:, 1]),
        pitch_bounds_nm=_read_only(plan.pitch_bounds_nm),
        steps=tuple(steps),
    )


@dataclass(frozen=True, eq=False)
class _ChainRun:
    """The physics, plan and store of one :func:`run_chain` call, to run its steps."""

    classify: Classifier
    evaluate: ChainEvaluator
    probe: ChainEvaluator
    plan: ChainPlan
    store: StudyStore
    threads: int | None
    progress: bool

    def step(self, k: int, voltages: np.ndarray, pitches: np.ndarray, free: tuple[int, ...],
             ties: tuple[tuple[int, int], ...], tied_pitch: tuple[tuple[int, int], ...],
             n_model: int, starts: list[dict[str, float]], *, polish: bool = False
             ) -> ChainStep:
        """Run step ``k`` (or the polish) from the chain ``voltages``, ``pitches``."""
        plan = self.plan
        n_bond = plan.n_dots - 1
        bond = min(k, n_bond - 1)
        bounds = plan.voltage_bounds_V
        space = SearchSpace(tuple(plan.gates[i] for i in free), tuple(bounds[list(free), 0]),
                            tuple(bounds[list(free), 1]), tuple(plan.pitch_bounds_nm[bond]))
        step_args = {"step": k, "free": free, "ties": ties, "tied_pitch": tied_pitch,
                     "n_model_dots": n_model, "pitch_bond": bond,
                     "windows": tuple(range(n_bond)) if polish else None}
        refine = plan.sampling.refine
        step_plan = StudyPlan(
            space=space,
            targets=Targets(
                t_meV=np.where(np.arange(n_bond) <= bond, np.abs(plan.t_target_meV), np.nan),
                bond=bond, t_tolerance=plan.tolerance,
                detuning_tolerance_meV=plan.detuning_tolerance_meV, loss=plan.loss,
            ),
            n_trials=plan.polish_trials if polish else plan.n_trials,
            sampling=replace(
                plan.sampling, seed=_step_seed(int(plan.sampling.seed), k),
                refine=replace(refine, basin=plan.basin) if polish and refine else refine,
            ),
            study_name=f"{plan.study_name}.{'polish' if polish else f'step{k}'}",
            initial_points=tuple({g: v for g, v in p.items() if g in space.names}
                                 for p in starts),
            metadata={"chain": {
                "n_dots": plan.n_dots,
                "step": "polish" if polish else k,
                "voltages_V": voltages.tolist(),
                "pitch_nm": pitches.tolist(),
                # they change the physics of a trial, not its space
                "uniform_barriers": bool(plan.uniform_barriers),
                "mirror_start": bool(plan.mirror_start),
            }},
            inputs=plan.inputs,
        )
        keep = tuple(f"{plan.study_name}.step{j}" for j in range(min(k, n_bond)))
        study = run_study(
            _step_evaluator(self.classify, self.evaluate, voltages, pitches, **step_args),
            step_plan,
            replace(self.store, keep_on_set_aside=keep),
            probe=_step_evaluator(self.classify, self.probe, voltages, pitches, **step_args),
            threads=self.threads,
            progress=self.progress,
        )
        return _chain_step(k, study, voltages, pitches, free, ties, tied_pitch, n_model,
                           pitch_bond=bond, polish=polish)


def _chain_step(
    k: int,
    study: optuna.Study,
    voltages_V: np.ndarray,
    pitch_nm: np.ndarray,
    free: tuple[int, ...],
    ties: tuple[tuple[int, int], ...],
    tied_pitch: tuple[tuple[int, int], ...],
    n_model_dots: int,
    *,
    pitch_bond: int,
    polish: bool = False,
) -> ChainStep:
    """Step ``k`` done: its pick put into the chain, the ties applied."""
    selection = select_trial(study)
    after_V, after_a = voltages_V.copy(), pitch_nm.copy()
    after_V[list(free)] = selection.voltages_V
    picked = study.trials[selection.number].user_attrs.get("chain_voltages_V")
    if picked:  # plungers corrected in the pick, frozen ones included
        after_V[:] = picked
    after_a[pitch_bond] = selection.pitch_nm
    _tie(after_V, ties)
    _tie(after_a, tied_pitch)
    return ChainStep(
        step=k,
        free=free,
        start_voltages_V=_read_only(voltages_V),
        start_pitch_nm=_read_only(pitch_nm),
        study=study,
        selection=selection,
        voltages_V=_read_only(after_V),
        pitch_nm=_read_only(after_a),
        tied=ties,
        tied_pitch=tied_pitch,
        n_model_dots=n_model_dots,
        pitch_bond=pitch_bond,
        polish=polish,
    )


def _step_evaluator(
    classify: Classifier,
    chain_evaluate: ChainEvaluator,
    voltages_V: np.ndarray,
    pitch_nm: np.ndarray,
    *,
    step: int,
    free: tuple[int, ...],
    ties: tuple[tuple[int, int], ...] = (),
    tied_pitch: tuple[tuple[int, int], ...] = (),
    n_model_dots: int | None = None,
    pitch_bond: int | None = None,
    windows: tuple[int, ...] | None = None,
) -> Evaluator:
    """``evaluate`` of step ``step``: the frozen chain with the trial's free values put in.

    The trial's pitch is that of ``pitch_bond`` (default ``step``); the SVM judges
    ``windows`` (default :func:`classified_windows`), and every window up to ``pitch_bond``
    again after a plunger correction."""
    free_list = list(free)
    bond = step if pitch_bond is None else pitch_bond
    windows = classified_windows(step) if windows is None else windows
    base_V, base_a = voltages_V.copy(), pitch_nm.copy()
    n_bond = len(base_a)
    active = (step + 2 if n_model_dots is None else n_model_dots) - 1  # bonds in the model

    def evaluate(v_free: np.ndarray, a: float) -> Evaluation:
        V, A = base_V.copy(), base_a.copy()
        V[free_list], A[bond] = v_free, a
        _tie(V, ties)
        _tie(A, tied_pitch)
        V.flags.writeable = A.flags.writeable = False
        decision = min(float(classify(V[window(j)], float(A[j]))) for j in windows)
        if not decision > 0:
            return Evaluation(False, decision)
        ce = chain_evaluate(V, A, active + 1)
        if not isinstance(ce, ChainEvaluation):
            raise TypeError(f"chain_evaluate must return a ChainEvaluation, got {type(ce)}")
        chain_V = ce.voltages_V if ce.voltages_V.size else V
        if ce.voltages_V.size:
            # The correction moved plungers, earlier windows' too: the SVM judges them again.
            decision = min(
                float(classify(chain_V[window(j)], float(A[j]))) for j in range(bond + 1)
            )
            if not decision > 0:
                return Evaluation(False, decision, chain_voltages_V=chain_V)
        if ce.t_meV.size != active:
            raise ValueError(
                f"chain_evaluate gave {ce.t_meV.size} hoppings for the {active} bonds of "
                f"{active + 1} dots"
            )
        return Evaluation(
            ce.accepted,
            decision,
            t_meV=_pad(ce.t_meV, n_bond),
            U_meV=_pad(ce.U_meV, n_bond + 1),
            e_meV=_pad(ce.e_meV, n_bond + 1),
            J_meV=_pad(ce.J_meV, n_bond),
            invalid_reason="" if ce.accepted else ce.invalid_reason,
            projection_weight=_pad(ce.projection_weight, n_bond + 1),
            voltages_V=chain_V[free_list],
            chain_voltages_V=chain_V,
        )

    return evaluate


def _within(t_meV: np.ndarray, targets: np.ndarray, basin: float) -> bool:
    """Every bond's ``|t|`` finite and within a factor ``1 + basin`` of its target."""
    with np.errstate(divide="ignore", invalid="ignore"):
        log_error = np.abs(np.log(np.abs(np.asarray(t_meV, dtype=float)) / np.abs(targets)))
    return bool(np.all(log_error <= math.log1p(basin)))


def _ties(step: int, n_bond: int) -> tuple[tuple[int, int], ...]:
    """``uniform_barriers`` of ``step``: its outer barrier copies its inner one (not the last)."""
    return () if step == n_bond - 1 else ((2 * step + 4, 2 * step + 2),)


def _tie(values: np.ndarray, ties: tuple[tuple[int, int], ...]) -> None:
    for index, source in ties:
        values[index] = values[source]


def _mirror(
    step: int, n_dots: int
) -> tuple[tuple[tuple[int, int], ...], tuple[tuple[int, int], ...], int]:
    """``mirror_start`` of ``step``: gate pairs, pitch pairs and the dots in the model.

    Mirror about the step's new plunger ``P_{k+1}`` (gate ``p = 2k + 3``, dot ``k + 1``):
    gate ``j > p + 1`` copies ``2p - j``, bond ``j > k`` copies ``2k + 1 - j``; dot
    ``k + 1 + i`` has gates when ``k + 1 - i >= 0``.
    """
    p, n_gate = 2 * step + 3, 2 * n_dots + 1
    gates = tuple((j, 2 * p - j) for j in range(p + 2, n_gate) if 2 * p - j >= 0)
    pitches = tuple(
        (j, 2 * step + 1 - j) for j in range(step + 1, n_dots - 1) if 2 * step + 1 - j >= 0
    )
    return gates, pitches, min(n_dots, 2 * step + 3)


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` NaN-padded to length ``n`` (empty stays empty: the quantity was not computed)."""
    return a if a.size in (0, n) else np.concatenate([a, np.full(n - a.size, np.nan)])


def _step_seed(seed: int, step: int) -> int:
    if step == 0:
        return seed
    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0])


def _bounds(bounds: ArrayLike, n: int, name: str, *, fixed_ok: bool = False) -> np.ndarray:
    """``(n, 2)`` bounds; ``fixed_ok`` lets a row have ``low == high`` (a fixed pitch)."""
    b = np.asarray(bounds, dtype=float)
    if b.shape == (2,):
        b = np.broadcast_to(b, (n, 2))
    if b.shape != (n, 2):
        raise ValueError(f"{name} must have shape (2,) or ({n}, 2), got {b.shape}")
    ordered = b[:, 0] <= b[:, 1] if fixed_ok else b[:, 0] < b[:, 1]
    if not (np.all(np.isfinite(b)) and np.all(ordered)):
        relation = "<=" if fixed_ok else "<"
        raise ValueError(
            f"{name} needs finite low {relation} high in every row, got {b.tolist()}"
        )
    return b.copy()


def _start(values: ArrayLike | None, bounds: np.ndarray, names: list[str], unit: str) -> np.ndarray:
    if values is None:
        return bounds.mean(axis=1)
    v = np.array(values, dtype=float)
    if v.shape != (len(bounds),):
        raise ValueError(f"expected {len(bounds)} start values, got shape {v.shape}")
    outside = [
        f"{name} = {x!r} {unit} not in [{lo}, {hi}]"
        for name, x, (lo, hi) in zip(names, v.tolist(), bounds.tolist(), strict=True)
        if not (math.isfinite(x) and lo <= x <= hi)
    ]
    if outside:
        raise ValueError("start values outside the bounds: " + "; ".join(outside))
    return v
