"""The physics behind one trial: the SVM verdict and the Hubbard parameters of an ``X``.

``X = (window voltages, pitch a)`` -> SVM verdict -> carrier potential (superposition of the
unit potentials at pitch a: the gates re-placed there, :mod:`qdlib.electrostatics.pitch`, or the
paper's translation) -> Hubbard parameters. The objects here
are the callables that :func:`qdlib.tuning.engine.run_study` and
:func:`qdlib.tuning.chain.run_chain` drive.

An ``X`` the SVM accepts but whose potential has no valid ``N``-site model (an SVM false
positive: no two separate wells, or a dot's s-orbital outside the ``N`` lowest states,
:class:`qdlib.states.lcho.WellError`) is reported as invalid, with the reason, so it scores the
penalty instead of a meaningless ``t``. The two-dot objective can first correct the plungers
to equal on-site energies (virtual gates, :mod:`qdlib.hubbard.virtual_gates`). With a
:class:`~qdlib.tuning.certified.Certifier`, the objectives judge the trials near their targets
on the effective model of the device's many-body levels.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr

from qdlib.electrostatics.pitch import PitchStack, Units
from qdlib.electrostatics.translation import TranslatedPotential
from qdlib.hubbard.levels import OnSite, onsite_levels
from qdlib.hubbard.model import HubbardParameters, hubbard_parameters
from qdlib.hubbard.virtual_gates import Equalised, equalise_plungers
from qdlib.material import Material
from qdlib.states.lcho import WellError
from qdlib.states.sites import HubbardSettings, Verdict, verdict_of
from qdlib.states.svm import VoltageFilter
from qdlib.states.window import potential_at_pitch
from qdlib.tuning.certified import Certifier
from qdlib.tuning.chain import ChainEvaluation
from qdlib.tuning.loss import Evaluation


@dataclass(frozen=True, eq=False)
class DotArray:
    """Unit potentials of a design with its gates split into tuned and fixed ones.

    Attributes
    ----------
    unit
        Unit potentials (``phi`` (gate, y, x), ``phi0``).
    tuned
        Gates whose voltages the optimiser sets, in the order of its voltage vector.
    fixed_V
        Voltage of every other gate (V).
    centres_nm
        ``(N, 2)`` nominal dot centres.
    bounds_V
        ``(low, high)`` allowed for every tuned gate (the SVM's training box).
    stack
        The design's stack of re-placed solves (:class:`qdlib.electrostatics.pitch.PitchStack`): a
        pitch is then the gates re-placed there; ``None``: the pitch by translating ``unit``.
    """

    unit: xr.Dataset
    tuned: tuple[str, ...]
    fixed_V: Mapping[str, float]
    centres_nm: np.ndarray
    bounds_V: tuple[float, float]
    material: Material = field(default_factory=Material)
    hubbard: HubbardSettings = field(default_factory=HubbardSettings)
    seed: int = 0
    stack: PitchStack | None = None

    def __post_init__(self) -> None:
        gates = [str(g) for g in self.unit["gate"].values]
        if self.stack is not None and self.stack.gates != gates:
            raise ValueError(f"the stack's gates {self.stack.gates} are not the design's {gates}")
        unknown = sorted((set(self.tuned) | set(self.fixed_V)) - set(gates))
        if unknown:
            raise KeyError(f"no gate named {unknown}; the design has {gates}")
        missing = [g for g in gates if g not in self.tuned and g not in self.fixed_V]
        if missing:
            raise ValueError(f"gates {missing} are neither tuned nor fixed")

    @property
    def units(self) -> Units:
        """What a pitch is realised from: the stack, else the unit potentials (translation)."""
        return self.unit if self.stack is None else self.stack

    def voltages(self, tuned_V: Sequence[float]) -> dict[str, float]:
        """All gate voltages for the tuned values; out-of-box values are an error."""
        z = np.asarray(tuned_V, dtype=float)
        if z.shape != (len(self.tuned),):
            raise ValueError(
                f"expected {len(self.tuned)} voltages for {list(self.tuned)}, got shape {z.shape}"
            )
        low, high = self.bounds_V
        bad = [
            (g, v)
            for g, v in zip(self.tuned, z, strict=True)
            if not low - 1e-12 <= v <= high + 1e-12
        ]
        if bad:
            raise ValueError(
                f"voltages {bad} lie outside the box [{low}, {high}] V the SVM was trained on"
            )
        return {**self.fixed_V, **dict(zip(self.tuned, z.tolist(), strict=True))}

    def hubbard_at(
        self,
        tuned_V: Sequence[float],
        pitch_nm: float | Sequence[float] | None,
        n_dots: int | None = None,
    ):
        """Hubbard parameters at the tuned voltages and pitch(es); an invalid model raises
        :class:`~qdlib.states.sites.InvalidModel` (read its verdict with :meth:`verdict`).

        ``n_dots`` limits the model to the first dots (every gate still sets the potential);
        ``pitch_nm`` then holds one pitch for each of their bonds (or one for all); ``None``
        keeps the design as drawn.
        """
        return self.model_at(tuned_V, pitch_nm, n_dots)[1]

    def model_at(
        self,
        tuned_V: Sequence[float],
        pitch_nm: float | Sequence[float] | None,
        n_dots: int | None = None,
    ) -> tuple[TranslatedPotential, HubbardParameters]:
        """The Schrodinger window (:meth:`window_at`) and the Hubbard parameters in it (as
        :meth:`hubbard_at`)."""
        translated = self.window_at(tuned_V, pitch_nm, n_dots)
        return translated, hubbard_parameters(
            translated.potential,
            centres_nm=translated.centres_nm,
            material=self.material,
            settings=self.hubbard,
            seed=self.seed,
        )

    def verdict(self, err: WellError, n_dots: int | None = None) -> Verdict:
        """The invalid verdict behind ``err``, raised where the model of (the first
        ``n_dots``) dots was asked for (:func:`qdlib.states.sites.verdict_of`)."""
        n = len(self.centres_nm) if n_dots is None else n_dots
        return verdict_of(err, n, self.hubbard.min_projection_weight)

    def deterministic(self) -> DotArray:
        """The same dots with the deterministic Fourier ``U`` quadrature: for differences of
        ``U`` (a vegas estimate's noise, ~0.3 % of ``U``, would swamp them)."""
        return replace(self, hubbard=replace(self.hubbard, coulomb="fourier"))

    def window_at(
        self,
        tuned_V: Sequence[float],
        pitch_nm: float | Sequence[float] | None,
        n_dots: int | None = None,
    ) -> TranslatedPotential:
        """The Schrodinger window of the first ``n_dots`` dots (all by default) at the tuned
        voltages and pitch(es), with their centres."""
        centres = self.centres_nm if n_dots is None else self.centres_nm[: int(n_dots)]
        return potential_at_pitch(
            self.units,
            self.voltages(tuned_V),
            centres_nm=centres,
            material=self.material,
            pitch_nm=pitch_nm,
            margin_nm=self.hubbard.margin_nm,
        )

    def plungers(self, n_dots: int | None = None) -> tuple[int, ...]:
        """Index among the tuned gates of each dot's plunger: the tuned gate whose unit
        potential is strongest at the dot's nominal centre."""
        centres = self.centres_nm if n_dots is None else self.centres_nm[: int(n_dots)]
        phi = self.unit["phi"].sel(gate=list(self.tuned))
        at = [
            int(np.argmax(phi.sel(x=x, y=y, method="nearest").values)) for x, y in centres
        ]
        if len(set(at)) != len(at):
            raise ValueError(
                f"dots {list(range(len(at)))} share plungers {[self.tuned[i] for i in at]}: "
                "every dot needs its own tuned plunger for equal on-site energies"
            )
        return tuple(at)

    def onsite_at(
        self,
        tuned_V: Sequence[float],
        pitch_nm: float | Sequence[float] | None,
        source: str = "wannier",
        n_dots: int | None = None,
        gates: Sequence[str] | None = None,
    ) -> OnSite:
        """On-site energies and the lever arms of ``gates`` (default: the dots' plungers, in
        dot order)."""
        centres = self.centres_nm if n_dots is None else self.centres_nm[: int(n_dots)]
        if gates is None:
            gates = [self.tuned[i] for i in self.plungers(n_dots)]
        return onsite_levels(
            self.units,
            self.voltages(tuned_V),
            gates=list(gates),
            centres_nm=centres,
            material=self.material,
            pitch_nm=pitch_nm,
            settings=self.hubbard,
            source=source,
        )

    def equalised(
        self,
        tuned_V: Sequence[float],
        pitch_nm: float | Sequence[float] | None,
        tol_meV: float,
        n_dots: int | None = None,
    ) -> Equalised:
        """The tuned voltages with the plungers corrected to equal on-site energies
        (:func:`qdlib.hubbard.virtual_gates.equalise_plungers`)."""
        return equalise_plungers(
            lambda v, source: self.onsite_at(v, pitch_nm, source, n_dots),
            tuned_V,
            self.plungers(n_dots),
            bounds_V=self.bounds_V,
            tol_meV=tol_meV,
        )


def _decision(model: VoltageFilter, window_V: np.ndarray, gates: Sequence[str] | None) -> float:
    return float(
        model.decision_function(np.asarray(window_V, dtype=float)[None, :], gates=gates)[0]
    )


@dataclass(frozen=True, eq=False)
class TwoDotObjective:
    """``evaluate(voltages_V, pitch_nm) -> Evaluation`` for a two-dot window.

    The SVM sees the window voltages under the gate names it was trained on. With
    ``equalise_tol_meV`` set, an ``X`` the SVM accepts has its plungers corrected to equal
    on-site energies (:meth:`DotArray.equalised`, within that many meV); the SVM then judges
    the corrected point, and the Hubbard parameters are those of the corrected point. A point
    with no valid two-site model (:class:`~qdlib.states.lcho.WellError`: missing wells, a dot's
    s-orbital outside the two lowest states, plungers that cannot equalise) is not accepted
    and says why (``invalid_reason``); numerical failures propagate.
    """

    dots: DotArray
    svm: VoltageFilter
    equalise_tol_meV: float | None = None
    certifier: Certifier | None = None

    def __post_init__(self) -> None:
        if tuple(self.svm.gates_) != tuple(self.dots.tuned):
            raise ValueError(
                f"the SVM was trained on gates {list(self.svm.gates_)}, the study "
                f"tunes {list(self.dots.tuned)}"
            )
        tol = self.equalise_tol_meV
        if tol is not None and not tol > 0:
            raise ValueError(f"equalise_tol_meV must be > 0 or None, got {tol!r}")

    def __call__(self, voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        self.dots.voltages(voltages_V)  # bounds check before anything else
        decision = _decision(self.svm, voltages_V, self.dots.tuned)
        if decision <= 0:
            return Evaluation(accepted=False, decision=decision)
        v = np.asarray(voltages_V, dtype=float)
        try:
            if self.equalise_tol_meV is not None:
                v = self.dots.equalised(v, pitch_nm, self.equalise_tol_meV).voltages_V
                decision = _decision(self.svm, v, self.dots.tuned)
                if decision <= 0:
                    return Evaluation(accepted=False, decision=decision, voltages_V=v)
            window, hp = self.dots.model_at(v, pitch_nm)
        except WellError as err:
            verdict = self.dots.verdict(err)
            return Evaluation(
                accepted=False,
                decision=decision,
                invalid_reason=verdict.reason,
                projection_weight=_weights(verdict),
                voltages_V=v,
            )
        ev = Evaluation(
            accepted=True,
            decision=decision,
            t_meV=np.diag(hp.t_meV, 1),
            U_meV=hp.U_meV,
            e_meV=hp.e_meV,
            J_meV=np.diag(hp.J_meV, 1),
            projection_weight=hp.projection_weight,
            voltages_V=v,
        )
        return _certified(self.certifier, ev, window, hp, self.dots,
                          (np.array([0]), np.array([1])), decision)


@dataclass(frozen=True, eq=False)
class LatticeObjective:
    """``evaluate(voltages_V, pitch_nm) -> Evaluation`` for a dot array on its lattice.

    The ``N``-site model of every dot of ``dots`` at the design as drawn (``pitch_nm`` is not
    used: an array study's pitch is fixed at the design's, see
    :meth:`qdlib.tuning.space.SearchSpace.fixed_pitch`), with ``t`` and ``J`` read on
    ``bonds`` (the lattice's nearest-neighbour pairs, :func:`qdlib.layouts.arrays.array_bonds`) and,
    with ``equalise_tol_meV``, the plungers first corrected to equal on-site energies.

    There is no SVM: the model's own validity check (separate wells, every dot's s-orbital
    in the ``N`` lowest states, :class:`~qdlib.states.lcho.WellError`) judges every ``X``, at the
    cost of one Schrodinger solve per trial. ``decision`` is the margin of that check,
    ``min_i w_i - w_min`` (the smallest projection weight over the settings'
    ``min_projection_weight``): positive for a valid model, negative for an invalid one
    (at most -1e-3 when the weights pass but another check fails, -1 where no weights were
    computed, e.g. a missing well). The penalty then rises with the distance from validity,
    constraint mode models it, and a Newton step keeps part of the base's margin
    (:class:`qdlib.tuning.refine.Refinement`'s ``margin``).
    """

    dots: DotArray
    bonds: tuple[tuple[int, int], ...]
    equalise_tol_meV: float | None = None
    certifier: Certifier | None = None

    def __post_init__(self) -> None:
        n = len(self.dots.centres_nm)
        pairs = np.asarray(self.bonds, dtype=int)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or len(pairs) == 0:
            raise ValueError(f"bonds must be a non-empty list of dot pairs, got {self.bonds!r}")
        if pairs.min() < 0 or pairs.max() >= n or np.any(pairs[:, 0] == pairs[:, 1]):
            raise ValueError(f"bonds {pairs.tolist()} must join two different dots of {n}")
        tol = self.equalise_tol_meV
        if tol is not None and not tol > 0:
            raise ValueError(f"equalise_tol_meV must be > 0 or None, got {tol!r}")

    def __call__(self, voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        v = np.asarray(voltages_V, dtype=float)
        self.dots.voltages(v)  # bounds check before anything else
        try:
            if self.equalise_tol_meV is not None:
                v = self.dots.equalised(v, None, self.equalise_tol_meV).voltages_V
            window, hp = self.dots.model_at(v, None)
        except WellError as err:
            verdict = self.dots.verdict(err)
            margin = verdict.margin if verdict.weighed else -1.0
            return Evaluation(
                accepted=False,
                decision=min(margin, -1e-3),
                invalid_reason=verdict.reason,
                projection_weight=_weights(verdict),
                voltages_V=v,
            )
        pairs = tuple(np.asarray(self.bonds, dtype=int).T)
        ev = Evaluation(
            accepted=True,
            decision=max(hp.verdict.margin, 1e-9),  # valid: w_i >= w_min
            t_meV=hp.t_meV[pairs],
            U_meV=hp.U_meV,
            e_meV=hp.e_meV,
            J_meV=hp.J_meV[pairs],
            projection_weight=hp.projection_weight,
            voltages_V=v,
        )
        # No one-band model: as invalid as a failed weight check, just below validity.
        return _certified(self.certifier, ev, window, hp, self.dots, pairs, -1e-3)



@dataclass(frozen=True, eq=False)
class ChainPhysics:
    """The two callables of :func:`qdlib.tuning.chain.run_chain` for a model chain of N dots.

    ``classify(window_V, pitch)``: the two-dot SVM on one 5-gate window ``B_k P_k B_k+1 P_k+1
    B_k+2``, whatever its names (the roles match those it was trained on), as the mean of its
    decision on the window and on its mirror image ``B_k+2 P_k+1 B_k+1 P_k B_k``. A model
    design is mirror-symmetric, so the true label is; a fitted SVM is not quite
    (``docs/design.md``, "Chains"), and a chain's steps start from mirror images of earlier
    bonds (``mirror_start``). ``evaluate(V, a,
    n_dots)``: Hubbard parameters of the first ``n_dots`` dots, in the potential of every
    gate, with the pitches of their bonds; with ``equalise_tol_meV`` the plungers of those
    dots (the frozen ones too) are first corrected to equal on-site energies and the
    corrected chain is returned with them.
    """

    dots: DotArray
    svm: VoltageFilter
    equalise_tol_meV: float | None = None

    def classify(self, window_V: np.ndarray, pitch_nm: float) -> float:
        return float(self.decisions(np.asarray(window_V, dtype=float)[None, :])[0])

    def decisions(self, windows_V: np.ndarray) -> np.ndarray:
        """``classify`` of every row of ``windows_V`` ``(n, 5)``: the mean SVM decision on
        the windows and on their mirror images."""
        w = np.asarray(windows_V, dtype=float)
        both = self.svm.decision_function(np.concatenate([w, w[:, ::-1]]), gates=None)
        return 0.5 * (both[: len(w)] + both[len(w) :])

    def evaluate(
        self, voltages_V: np.ndarray, pitch_nm: np.ndarray, n_dots: int
    ) -> ChainEvaluation:
        pitches = list(np.atleast_1d(pitch_nm)[: n_dots - 1])
        v = np.asarray(voltages_V, dtype=float)
        corrected = self.equalise_tol_meV is not None
        try:
            if corrected:
                v = self.dots.equalised(v, pitches, self.equalise_tol_meV, n_dots).voltages_V
            hp = self.dots.hubbard_at(v, pitches, n_dots=n_dots)
        except WellError as err:
            verdict = self.dots.verdict(err, n_dots)
            return ChainEvaluation(
                t_meV=np.full(n_dots - 1, np.nan),
                accepted=False,
                invalid_reason=verdict.reason,
                projection_weight=_weights(verdict),
            )
        return ChainEvaluation(
            t_meV=np.diag(hp.t_meV, 1),
            U_meV=hp.U_meV,
            e_meV=hp.e_meV,
            J_meV=np.diag(hp.J_meV, 1),
            projection_weight=hp.projection_weight,
            voltages_V=v if corrected else np.empty(0),
        )


def _certified(
    certifier: Certifier | None,
    ev: Evaluation,
    window: TranslatedPotential,
    hp: HubbardParameters,
    dots: DotArray,
    bonds: tuple[np.ndarray, ...],
    invalid_decision: float,
) -> Evaluation:
    """``ev`` certified by ``certifier`` (:mod:`qdlib.tuning.certified`), or as it is."""
    if certifier is None:
        return ev
    return certifier.evaluation(ev, window.potential, hp, bonds, material=dots.material,
                                fd_order=dots.hubbard.fd_order,
                                invalid_decision=invalid_decision)


def _weights(verdict: Verdict) -> np.ndarray:
    """The weights an invalid trial records: none where they were not computed."""
    return verdict.projection_weight if verdict.weighed else np.empty(0)
