"""The ``N``-site single-particle model of a potential's dots, and whether it holds.

:class:`HubbardSettings` is the ``hubbard`` config block. :func:`site_model` fits an
oscillator to each well (:func:`qdlib.states.lcho.fit_oscillators`), builds Wannier-like dot
orbitals ``w_i`` from the ``N`` lowest states (of the LCHO basis, ``method="lcho"``, or of the
grid Hamiltonian, ``method="grid"``) and takes ``h = W^T H W``: ``e_i = h_ii``,
``t_ij = h_ij`` (:func:`qdlib.states.lcho.dot_hamiltonian`).

Validity. The ``N``-site model exists only where the ``N`` lowest states are the dots'
s-orbitals. Each dot's ``(0, 0)`` oscillator orbital must have at least
``settings.min_projection_weight`` of its weight in their span; below that (a dot detuned by
about its orbital spacing, whose s-orbital has left the ``N`` lowest states for the other dot's
p-orbital), or where a well is missing, merged or at the window edge, the model does not hold.
:func:`site_model` returns that as a value, a :class:`Verdict` (valid, the weights, the
margin above the floor, the reason), which callers read; :func:`judge` is the one place the
floor is applied. This module sits below the labels (:mod:`qdlib.states.labels`), which read
the verdict for the model label, and the Hubbard stage, which adds ``U`` and ``J`` to a valid
model (:mod:`qdlib.hubbard.model`; asked for the parameters of an invalid one it raises
:class:`InvalidModel`, which carries the verdict).

Assumption: the carrier's ``z`` extent. The heterostructure's quantum well is not what confines
the carrier along ``z``: the 2DEG's own triangular confinement at the interface is, over
~5-15 nm. No ``z`` Schrodinger problem is solved; ``well_width_nm`` (default 10 nm) is the
width of the infinite square well standing in for it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib._util import read_only as _frozen
from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.material import Material
from qdlib.states.lcho import (
    DotHamiltonian,
    Oscillator,
    WellError,
    checked_centres,
    dot_hamiltonian,
    fit_oscillators,
)
from qdlib.states.schrodinger import FD_ORDERS

__all__ = [
    "DEFAULT_MARGIN_NM",
    "DEFAULT_MIN_PROJECTION_WEIGHT",
    "DEFAULT_NEVAL",
    "DEFAULT_SETTINGS",
    "DEFAULT_WELL_WIDTH_NM",
    "HubbardSettings",
    "InvalidModel",
    "SiteModel",
    "Verdict",
    "judge",
    "site_model",
    "verdict_of",
]


Method = Literal["lcho", "grid"]


CoulombMethod = Literal["vegas", "fourier"]


DEFAULT_WELL_WIDTH_NM = 10.0
"""Assumed ``z`` extent of the carrier (nm): see the module docstring."""


DEFAULT_NEVAL = 2000
"""vegas evaluations an iteration (10 adapting + 10 averaged iterations).

Measured on the model design's dot orbitals (h = 5 nm, W = 10 nm): relative sdev of U about
0.3 % (1000: 0.5 %, 5000: 0.17 %) in ~20 ms a dot on one core.
"""


DEFAULT_MIN_PROJECTION_WEIGHT = 0.9
"""Least weight of a dot's s-orbital in the span of the ``N`` lowest states (why 0.9:
``docs/design.md``, "Validity of the N-site model")."""


DEFAULT_N_SHELL = 6
"""LCHO shells ``n + m <= 6`` on every dot (paper: 4); see :data:`DEFAULT_FD_ORDER`."""


DEFAULT_FD_ORDER = 4
"""LCHO shells and stencil of the default: with both, ``t`` is within 2 % of its
``h -> 0``, full-basis value down to ``|t| = 0.05 meV`` on the model design at h = 5 nm, where
``n_shell = 4`` with the 5-point stencil is 3-7 % low (``docs/design.md``, "Convergence of t").
"""


DEFAULT_MARGIN_NM = 120.0
"""Window around the dot centres (nm): the 69 x 49 node window at h = 5 nm of
``docs/design.md``, "Single-particle states"."""


METHODS = ("lcho", "grid")


_COULOMB = ("vegas", "fourier")


@dataclass(frozen=True)
class HubbardSettings:
    """How ``e``, ``t`` and ``U`` are computed (the ``hubbard`` config block).

    Attributes
    ----------
    method
        ``"lcho"``: eigenvectors from the oscillator basis with shells ``n + m <= n_shell``
        (the paper's method); ``"grid"``: from the grid Hamiltonian (reference).
    n_shell
        LCHO basis size, >= 0 (ignored by ``"grid"``).
    fd_order
        Stencil of the grid operator both methods take their matrix elements with: 2
        (5-point, ``O(h^2)``, the paper's) or 4 (``O(h^4)``; :mod:`qdlib.states.schrodinger`).
    coulomb
        ``"vegas"``: the paper's 6D Monte Carlo integral; ``"fourier"``: deterministic.
    neval
        vegas evaluations an iteration, >= 1000 (see :data:`DEFAULT_NEVAL`).
    well_width_nm
        ``z`` extent ``W`` of the carrier (nm), >= 0 (0: strictly 2D). An assumption; see the
        module docstring.
    margin_nm
        Schrodinger window around the dot centres (nm), see
        :func:`qdlib.states.window.potential_at_pitch`.
    min_projection_weight
        In ``[0, 1]``: the least projection weight of every dot for the ``N``-site model to
        hold (module docstring, "Validity"); 0 turns the check off.
    """

    method: Method = "lcho"
    n_shell: int = DEFAULT_N_SHELL
    fd_order: int = DEFAULT_FD_ORDER
    coulomb: CoulombMethod = "vegas"
    neval: int = DEFAULT_NEVAL
    well_width_nm: float = DEFAULT_WELL_WIDTH_NM
    margin_nm: float = DEFAULT_MARGIN_NM
    min_projection_weight: float = DEFAULT_MIN_PROJECTION_WEIGHT

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        n = self.n_shell
        if isinstance(n, bool) or int(n) != n or n < 0:
            raise ValueError(f"n_shell must be an integer >= 0, got {n!r}")
        if self.fd_order not in FD_ORDERS:
            raise ValueError(f"fd_order must be one of {FD_ORDERS}, got {self.fd_order!r}")
        if self.coulomb not in _COULOMB:
            raise ValueError(f"coulomb must be one of {_COULOMB}, got {self.coulomb!r}")
        if not (np.isfinite(self.well_width_nm) and self.well_width_nm >= 0):
            raise ValueError(f"well_width_nm must be finite and >= 0, got {self.well_width_nm!r}")
        if self.coulomb == "vegas" and not int(self.neval) >= 1000:
            raise ValueError(f"neval must be >= 1000, got {self.neval!r}")
        if not self.margin_nm > 0:
            raise ValueError(f"margin_nm must be > 0, got {self.margin_nm!r}")
        if not 0 <= self.min_projection_weight <= 1:
            raise ValueError(
                f"min_projection_weight must be in [0, 1], got {self.min_projection_weight!r}"
            )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> HubbardSettings:
        """From the ``hubbard`` config block (keys not named here are ignored)."""
        return cls(**{k: cfg[k] for k in cls.__dataclass_fields__ if k in cfg})


DEFAULT_SETTINGS = HubbardSettings()
"""The ``hubbard`` config block's defaults."""


@dataclass(frozen=True, eq=False)
class Verdict:
    """Whether a potential holds the ``N``-site model of its dots (:func:`site_model`).

    Attributes
    ----------
    valid
        The model exists: every well was found and fitted, and every dot's projection
        weight is at least ``floor``.
    projection_weight
        ``(N,)`` weight of each dot's ``(0, 0)`` oscillator orbital in the span of the ``N``
        lowest states (1 = fully inside); all NaN where the construction stopped before it
        (a missing, merged or edge well).
    floor
        The least weight the model needs (``hubbard.min_projection_weight``).
    reason
        Why the model does not hold; ``""`` when valid.
    """

    valid: bool
    projection_weight: np.ndarray
    floor: float
    reason: str = ""

    @property
    def weighed(self) -> bool:
        """Whether the weights were computed."""
        return bool(np.all(np.isfinite(self.projection_weight)))

    @property
    def min_projection_weight(self) -> float:
        """Smallest projection weight over the dots, NaN when not computed."""
        return float(np.min(self.projection_weight)) if self.weighed else float("nan")

    @property
    def margin(self) -> float:
        """``min_i w_i - floor``: >= 0 where the weights pass, NaN when not computed."""
        return self.min_projection_weight - float(self.floor)


def judge(weights: ArrayLike, floor: float) -> Verdict:
    """The verdict of computed projection weights: valid when every ``w_i >= floor``.

    The one place the floor is applied; everything else reads the :class:`Verdict`.
    """
    w = _frozen(np.asarray(weights, dtype=float))
    low = np.flatnonzero(~(w >= floor))  # a NaN weight is no weight above the floor
    if not low.size:
        return Verdict(valid=True, projection_weight=w, floor=float(floor))
    reason = (
        f"dot(s) {low.tolist()} keep only {np.round(w[low], 3).tolist()} of their "
        f"s-orbital in the {w.size} lowest states (< hubbard.min_projection_weight = "
        f"{floor}): those states are not the dots' s-orbitals (detuning near the "
        "orbital spacing?)"
    )
    return Verdict(valid=False, projection_weight=w, floor=float(floor), reason=reason)


def verdict_of(err: WellError, n_dots: int, floor: float) -> Verdict:
    """The invalid verdict of a construction that stopped (``err``), with the weights it
    computed (:attr:`InvalidModel.verdict` as it is)."""
    if isinstance(err, InvalidModel):
        return err.verdict
    w = err.projection_weight
    weights = np.full(n_dots, np.nan) if w is None else np.asarray(w, dtype=float)
    return Verdict(valid=False, projection_weight=_frozen(weights), floor=float(floor),
                   reason=str(err))


class InvalidModel(WellError):
    """A potential whose ``N``-site model does not hold, asked for its parameters: carries the
    :class:`Verdict`."""

    def __init__(self, verdict: Verdict) -> None:
        weights = verdict.projection_weight if verdict.weighed else None
        super().__init__(verdict.reason, projection_weight=weights)
        self.verdict = verdict


@dataclass(frozen=True, eq=False)
class SiteModel:
    """The ``N``-site single-particle model of a potential's dots and its :class:`Verdict`.

    Attributes
    ----------
    verdict
        Whether the model holds, and why not.
    oscillators
        The oscillators fitted to the wells; ``()`` where the fit failed.
    dots
        ``h`` (``e_i``, ``t_ij``), the ``N`` lowest levels, the orbitals and the projection
        weights (:class:`~qdlib.states.lcho.DotHamiltonian`), also for weights below the
        floor; ``None`` where the construction stopped.
    """

    verdict: Verdict
    oscillators: tuple[Oscillator, ...]
    dots: DotHamiltonian | None

    def require(self) -> DotHamiltonian:
        """``dots`` of a valid model; :class:`InvalidModel` otherwise."""
        if not self.verdict.valid:
            raise InvalidModel(self.verdict)
        return self.dots


def site_model(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    *,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    method: str | None = None,
) -> SiteModel:
    """``e`` and ``t`` of the ``N``-site model of ``potential`` and whether it holds; no ``U``.

    Oscillators fitted to the wells (:func:`qdlib.states.lcho.fit_oscillators`),
    Wannier-like orbitals by ``method`` (default ``settings.method``) and ``settings.n_shell``
    (:func:`qdlib.states.lcho.dot_hamiltonian`), judged at ``settings.min_projection_weight``
    (:func:`judge`). What the BO computes before any Coulomb integral; the training set's
    model label (:func:`qdlib.states.labels.check_model`) reads its verdict.

    Parameters
    ----------
    potential
        Carrier potential energy (meV), dims ``("y", "x")``, uniform square grid in nm: the
        whole Schrodinger window (:func:`qdlib.states.window.potential_at_pitch`).
    centres_nm
        ``(N, 2)`` guesses ``(x, y)`` of the dot centres (nm), each in the basin of its well.
    material
        Effective-mass material.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``min_projection_weight``.
    method
        ``"lcho"`` or ``"grid"`` instead of ``settings.method``.

    Raises
    ------
    ValueError
        Malformed potential or centres, or a bad option; a numerical failure propagates. A
        potential without the model is a verdict, not an error.
    """
    method = settings.method if method is None else method
    centres = _checked_input(potential, centres_nm, method, settings.n_shell)
    floor = settings.min_projection_weight
    try:
        oscillators = fit_oscillators(potential, centres, material=material)
        dots = dot_hamiltonian(potential, oscillators, material=material, source=method,
                               n_shell=int(settings.n_shell), fd_order=int(settings.fd_order))
    except WellError as err:
        return SiteModel(verdict_of(err, len(centres), floor), (), None)
    return SiteModel(judge(dots.projection_weight, floor), oscillators, dots)


def _checked_input(
    potential: xr.DataArray, centres_nm: ArrayLike, method: str, n_shell: int
) -> np.ndarray:
    """The ``(N, 2)`` centres; malformed input is a ``ValueError``, never a verdict."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if isinstance(n_shell, bool) or int(n_shell) != n_shell or n_shell < 0:
        raise ValueError(f"n_shell must be an integer >= 0, got {n_shell!r}")
    grid_spacing_nm(potential)
    return checked_centres(centres_nm)
