"""Hubbard parameters of a gated dot array: e, t, U, J, lever arms, and their tables.

Paper section III (``docs/design.md``, "Hubbard parameters"). For a potential energy map ``V``
(meV) on the 2DEG plane and one centre guess per dot, :func:`hubbard_parameters`

1. fits a 2D oscillator to each well (:func:`qdlib.lcho.fit_oscillators`);
2. builds Wannier-like dot orbitals ``w_i`` from the ``N`` lowest states, of the LCHO basis
   (``method="lcho"``, the paper's) or of the full grid Hamiltonian (``method="grid"``, the
   reference), and takes ``h = W^T H W``: ``e_i = h_ii``, ``t_ij = h_ij``
   (:func:`qdlib.lcho.dot_hamiltonian`);
3. integrates the on-site Coulomb energy ``U_i = <w_i w_i| 2/|r - r'| |w_i w_i>`` with the
   lowest state ``xi(z) = sqrt(2/W) sin(pi z/W)`` of a well of width ``W``, by vegas
   (``coulomb="vegas"``, the paper's) or the deterministic Fourier quadrature
   (``coulomb="fourier"``) of :mod:`qdlib.coulomb`;
4. forms the exchange ``J_ij`` of every coupled pair by exact diagonalisation of its
   two-site, two-electron Hubbard model, detuning included (:mod:`qdlib.exchange`).

Validity. The ``N``-site model exists only where the ``N`` lowest states are the dots'
s-orbitals. Each dot's ``(0, 0)`` oscillator orbital must have at least
``settings.min_projection_weight`` of its weight in their span; below that (a dot detuned by
about its orbital spacing, whose s-orbital has left the ``N`` lowest states for the other dot's
p-orbital) :func:`hubbard_parameters` raises :class:`WellError`, as for a missing well, before
any Coulomb integral.

Pitch enters through :func:`potential_at_pitch` (superposition of the unit potentials at the
pitch, from a design's stack of re-placed solves (:mod:`qdlib.pitch`) or by
:func:`qdlib.translation.translate_pitch`, then a window around the dots). The tables
:func:`table_vs_pitch` and :func:`table_vs_barrier` (paper Fig. 3) and the validation
:func:`pitch_validation` return :class:`xarray.Dataset` objects whose variables and
coordinates all carry ``units`` and ``long_name``.

Assumption: the carrier's ``z`` extent. The heterostructure's quantum well (130 nm in the
default stack) is not what confines the carrier along ``z``: the 2DEG's own triangular
confinement at the interface is, over ~5-15 nm. No ``z`` Schrodinger problem is solved here;
the caller passes that extent as ``well_width_nm`` (default 10 nm), the width of the
infinite square well standing in for it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib._util import attrs as _attrs
from qdlib._util import read_only as _frozen
from qdlib.coulomb import coulomb_fourier, coulomb_vegas
from qdlib.exchange import pair_exchange_meV
from qdlib.gates import model_gate_names
from qdlib.io import Variable, build_dataset
from qdlib.lcho import (
    DotHamiltonian,
    Oscillator,
    WellError,
    dot_hamiltonian,
    fit_oscillators,
    lcho_basis,
    lcho_matrices,
)
from qdlib.material import Material
from qdlib.pitch import MovedGates, PitchStack, Units, at_pitch, gate_names
from qdlib.potential import potential_energy_meV, voltage_vector
from qdlib.schrodinger import FD_ORDERS, crop_window, grid_spacing_nm
from qdlib.translation import TranslatedPotential, translate_pitch

if TYPE_CHECKING:  # only the tables' optional argument; importing it would load the solver
    from qdlib.screening import DeviceElectrostatics

__all__ = [
    "DEFAULT_MARGIN_NM",
    "DEFAULT_MIN_PROJECTION_WEIGHT",
    "DEFAULT_NEVAL",
    "DEFAULT_WELL_WIDTH_NM",
    "HubbardParameters",
    "OnSite",
    "WellError",
    "check_projection_weight",
    "density_lever_arms",
    "hubbard_parameters",
    "lever_arms",
    "n_site_model",
    "onsite_levels",
    "pitch_method",
    "pitch_validation",
    "potential_at_pitch",
    "table_vs_barrier",
    "table_vs_pitch",
]

Method = Literal["lcho", "grid"]
CoulombMethod = Literal["vegas", "fourier"]
Voltages = Mapping[str, float] | Sequence[float]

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

_METHODS = ("lcho", "grid")
_COULOMB = ("vegas", "fourier")
_REALISATION = {
    "translation": "translation of the nominal potential (qdlib.translation)",
    "replaced": "gates re-placed at the pitch: Poisson solves splined in the pitch (qdlib.pitch)",
    "moved": "each gate's unit potential moved with the gate (qdlib.pitch.MovedGates)",
}

_CHAIN_COORDS = {
    "pitch": Variable(("pitch",), "nm", "dot pitch a"),
    "bond": Variable(("bond",), "1", "bond k between dots k and k+1"),
    "dot": Variable(("dot",), "1", "dot index along the chain"),
    "level": Variable(("level",), "1", "single-particle level"),
}
"""The coordinates of the tables below; each function fills those its variables use."""

_PB, _PD = ("pitch", "bond"), ("pitch", "dot")
_PITCH_VARIABLES = {
    "t": Variable(_PB, "meV", "hopping t between dots k and k+1"),
    "J": Variable(_PB, "meV", "exchange J of the bond's two-site Hubbard model"),
    "U_over_t": Variable(_PB, "1", "U/|t| with U the harmonic mean of the bond's two dots"),
    "U": Variable(_PD, "meV", "on-site Coulomb energy U"),
    "U_sdev": Variable(_PD, "meV", "Monte Carlo standard deviation of U"),
    "U_screened": Variable(
        _PD, "meV", "on-site U in the device's electrostatics (qdlib.screening); NaN: not computed"
    ),
    "U_screened_over_t": Variable(_PB, "1", "U/|t| with the bond's harmonic mean of U_screened"),
    "e": Variable(_PD, "meV", "on-site energy e"),
    "x_dot": Variable(_PD, "nm", "fitted x of the well bottom"),
    "energy": Variable(("pitch", "level"), "meV", "lowest single-particle levels"),
    "valid": Variable(("pitch",), "1", "the N-site model holds (wells, projection weights)"),
    **_CHAIN_COORDS,
}
"""The variables of :func:`table_vs_pitch`."""

_VPB = ("barrier_voltage", "pitch", "bond")
_BARRIER_VARIABLES = {
    "abs_t": Variable(_VPB, "meV", "magnitude of the hopping |t| between dots k and k+1"),
    "t": Variable(_VPB, "meV", "hopping t between dots k and k+1"),
    "e": Variable(("barrier_voltage", "pitch", "dot"), "meV", "on-site energy e"),
    "valid": Variable(
        ("barrier_voltage", "pitch"), "1", "the N-site model holds (wells, projection weights)"
    ),
    # table_vs_barrier names the gate in the long name
    "barrier_voltage": Variable(("barrier_voltage",), "V", "voltage on the barrier gate"),
    **_CHAIN_COORDS,
}
"""The variables of :func:`table_vs_barrier`."""

_EXACT_VARIABLES = {
    "t": Variable(
        ("pitch_method", "source", "pitch", "bond"), "meV", "hopping t between dots k and k+1"
    ),
    "t_rel_error": Variable(
        ("compared", "pitch", "bond"),
        "1",
        "relative error of t (the settings' method) against the direct re-placed solve: "
        "t / t_replaced - 1",
    ),
    "lcho_error": Variable(
        ("pitch_method", "pitch", "bond"), "1",
        "relative error of the LCHO t: t_lcho / t_grid - 1",
    ),
    "pitch_method": Variable(
        ("pitch_method",), "1",
        "pitch realised by translation, by each gate's potential moved with it (moved), by "
        "the splined re-placed solves (interpolated), or by the design re-solved at that "
        "pitch (replaced, the reference)",
    ),
    "compared": Variable(("compared",), "1", "pitch method compared with the direct solve"),
    "projection_weight": Variable(
        ("pitch_method", "source", "pitch", "dot"), "1",
        "weight of the dot's s-orbital in the N lowest states",
    ),
    "valid": Variable(
        ("pitch_method", "source", "pitch"), "1", "the N-site model holds (1) or not (0)"
    ),
    "source": Variable(("source",), "1", "eigenvector source (method)"),
    **_CHAIN_COORDS,
}
"""The variables of :func:`pitch_validation`."""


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
        (5-point, ``O(h^2)``, the paper's) or 4 (``O(h^4)``; :mod:`qdlib.schrodinger`).
    coulomb
        ``"vegas"``: the paper's 6D Monte Carlo integral; ``"fourier"``: deterministic.
    neval
        vegas evaluations an iteration, >= 1000 (see :data:`DEFAULT_NEVAL`).
    well_width_nm
        ``z`` extent ``W`` of the carrier (nm), >= 0 (0: strictly 2D). An assumption; see the
        module docstring.
    margin_nm
        Schrodinger window around the dot centres (nm), see :func:`potential_at_pitch`.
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
        if self.method not in _METHODS:
            raise ValueError(f"method must be one of {_METHODS}, got {self.method!r}")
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
class HubbardParameters:
    """Hubbard parameters of ``N`` dots (site order = order of the given centres).

    Attributes
    ----------
    e_meV
        ``(N,)`` on-site energies ``e_i = <w_i|H|w_i>`` (meV).
    t_meV
        ``(N, N)`` hoppings ``t_ij = <w_i|H|w_j>`` (meV), symmetric, zero diagonal. Negative
        for the bonding-below-antibonding order of a symmetric double well.
    U_meV, U_sdev_meV
        ``(N,)`` on-site Coulomb energies and their Monte Carlo standard deviations (meV);
        the deviation is 0 for ``coulomb="fourier"``.
    J_meV
        ``(N, N)`` singlet-triplet splitting of each pair's two-site model with its own
        ``e``, ``t`` and ``U`` (meV; :func:`qdlib.exchange.pair_exchange_meV`), zero diagonal;
        ``4 t^2/U`` at zero detuning and ``|t| << U``.
    energies_meV
        ``(N,)`` the ``N`` lowest single-particle levels; ``eigvalsh(diag(e) + t)`` equals them.
    orbitals
        ``(N, ny, nx)`` orthonormal dot orbitals ``w_i`` (nm^-1), ``h^2 sum w_i w_j =
        delta_ij``, on the nodes ``x_nm``, ``y_nm``.
    x_nm, y_nm
        Node coordinates of the window (nm).
    oscillators
        The oscillators fitted to the wells (centres, ``hbar w``).
    projection_weight
        ``(N,)`` weight of each dot's ``(0, 0)`` oscillator orbital inside the span of the
        ``N`` lowest states (1 = fully inside).
    method, coulomb
        How ``e, t`` and ``U`` were computed.
    well_width_nm
        Width of the ``z`` well used for ``U`` (nm).
    """

    e_meV: np.ndarray
    t_meV: np.ndarray
    U_meV: np.ndarray
    U_sdev_meV: np.ndarray
    J_meV: np.ndarray
    energies_meV: np.ndarray
    orbitals: np.ndarray
    x_nm: np.ndarray
    y_nm: np.ndarray
    oscillators: tuple[Oscillator, ...]
    projection_weight: np.ndarray
    method: str
    coulomb: str
    well_width_nm: float

    @property
    def centres_nm(self) -> np.ndarray:
        """``(N, 2)`` fitted well centres ``(x, y)`` (nm)."""
        return np.array([[o.x_nm, o.y_nm] for o in self.oscillators])


def hubbard_parameters(
    potential: xr.DataArray,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    seed: int = 0,
) -> HubbardParameters:
    """``e``, ``t``, ``U`` and ``J`` of the dots of ``potential``.

    Parameters
    ----------
    potential
        Carrier potential energy ``V`` (meV), dims ``("y", "x")``, uniform square grid in nm.
        The whole array is the Schrodinger window (``psi = 0`` outside); crop it around the
        dots first (:func:`qdlib.schrodinger.crop_window`, or use :func:`potential_at_pitch`).
    centres_nm
        ``(N, 2)`` guesses ``(x, y)`` of the dot centres (nm); each must lie in the basin
        of its own well, within 50 nm of its minimum.
    material
        Effective mass and permittivity (units ``a_B*``, ``Ry*``; Coulomb ``2/r`` in Ry*).
    settings
        Method, basis, Coulomb integral and well width (:class:`HubbardSettings`; its
        ``margin_nm`` is not used here: ``potential`` is the window).
    seed
        Seed of vegas. One generator serves the dots in turn, so a call is reproducible, and
        the same seed across calls (a table, a study) gives common random numbers: ``U``
        varies smoothly with the potential instead of by independent noise.

    Returns
    -------
    HubbardParameters

    Raises
    ------
    WellError
        No well near a centre, two centres in one well, a well at the window edge, or a dot
        whose ground orbital has less than ``settings.min_projection_weight`` of its weight
        in the span of the ``N`` lowest states (its ``projection_weight`` attribute).
    ValueError
        Malformed potential (NaN, wrong dims, non-uniform grid) or centres, or a bad option.
    """
    method, coulomb, neval = settings.method, settings.coulomb, settings.neval
    well_width_nm = settings.well_width_nm
    oscillators, dots = _dot_hamiltonian(
        potential,
        centres_nm,
        material=material,
        method=method,
        n_shell=settings.n_shell,
        fd_order=settings.fd_order,
        min_weight=settings.min_projection_weight,
    )
    h = grid_spacing_nm(potential)
    n = len(oscillators)
    U, U_sdev = np.empty(n), np.zeros(n)
    rng = np.random.default_rng(seed)
    for i, w in enumerate(dots.orbitals):
        if coulomb == "vegas":
            res = coulomb_vegas(w, h, well_width_nm, material, neval=int(neval), seed=rng)
            U[i], U_sdev[i] = res.mean_meV, res.sdev_meV
        else:
            U[i] = coulomb_fourier(w, h, well_width_nm, material)
    t = dots.t_meV
    J = pair_exchange_meV(dots.e_meV, t, U)
    return HubbardParameters(
        e_meV=_frozen(dots.e_meV),
        t_meV=_frozen(t),
        U_meV=_frozen(U),
        U_sdev_meV=_frozen(U_sdev),
        J_meV=_frozen(J),
        energies_meV=_frozen(dots.energies_meV),
        orbitals=_frozen(dots.orbitals),
        x_nm=_frozen(dots.x_nm),
        y_nm=_frozen(dots.y_nm),
        oscillators=oscillators,
        projection_weight=_frozen(dots.projection_weight),
        method=method,
        coulomb=coulomb,
        well_width_nm=float(well_width_nm),
    )


def n_site_model(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    *,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> DotHamiltonian:
    """``e`` and ``t`` of the ``N``-site model of ``potential``, validity checked, no ``U``.

    The single-particle part of :func:`hubbard_parameters` (what the BO computes before any
    Coulomb integral): oscillators fitted to the wells, Wannier-like orbitals by
    ``settings.method`` and ``settings.n_shell``, and the projection-weight check at
    ``settings.min_projection_weight``. The training set's model label
    (:func:`qdlib.labels.check_model`) calls it.

    Parameters
    ----------
    potential, centres_nm, material
        As in :func:`hubbard_parameters`: ``potential`` is the whole Schrodinger window.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``min_projection_weight``.

    Returns
    -------
    qdlib.lcho.DotHamiltonian
        ``h`` (``e_i``, ``t_ij``), the ``N`` lowest levels, the orbitals and every dot's
        ``projection_weight``.

    Raises
    ------
    WellError
        As :func:`hubbard_parameters`: the potential holds no ``N``-site model of the dots.
    ValueError
        Malformed potential or centres.
    """
    _, dots = _dot_hamiltonian(
        potential,
        centres_nm,
        material=material,
        method=settings.method,
        n_shell=settings.n_shell,
        fd_order=settings.fd_order,
        min_weight=settings.min_projection_weight,
    )
    return dots


def check_projection_weight(weight: ArrayLike, minimum: float) -> None:
    """Raise :class:`WellError` when a dot's s-orbital weight in the ``N`` lowest states is
    below ``minimum`` (the ``N``-site model does not hold)."""
    w = np.asarray(weight, dtype=float)
    low = np.flatnonzero(w < minimum)
    if low.size:
        raise WellError(
            f"dot(s) {low.tolist()} keep only {np.round(w[low], 3).tolist()} of their "
            f"s-orbital in the {w.size} lowest states (< hubbard.min_projection_weight = "
            f"{minimum}): those states are not the dots' s-orbitals (detuning near the "
            "orbital spacing?)",
            projection_weight=w,
        )


def potential_at_pitch(
    unit: Units,
    voltages: Voltages,
    *,
    centres_nm: ArrayLike,
    material: Material,
    pitch_nm: float | Sequence[float] | None = None,
    margin_nm: float = DEFAULT_MARGIN_NM,
    min_pitch_fraction: float = 0.5,
) -> TranslatedPotential:
    """Potential energy for ``voltages`` at pitch ``pitch_nm``, cropped around the dots.

    ``V = q (phi_0 + sum_g Z_g phi_g)`` (:func:`qdlib.potential.potential_energy_meV`) on the
    full plane at the pitch, then cut to the window reaching ``margin_nm`` beyond the new
    centres (:func:`qdlib.schrodinger.crop_window`). The pitch is realised by the gates
    re-placed there when ``unit`` is a :class:`qdlib.pitch.PitchStack` (its splined solves and
    centres), else by translating the one geometry's potential
    (:func:`qdlib.translation.translate_pitch`); ``pitch_nm=None`` is the design as drawn.

    Parameters
    ----------
    unit
        Unit potentials: ``phi`` (gate, y, x) V/V and ``phi0`` (y, x) V at the 2DEG, or a
        design's stack of them (:class:`qdlib.pitch.PitchStack`).
    voltages
        Gate voltages (V): a mapping naming every gate, or one value per gate in ``unit``
        order.
    centres_nm
        ``(N, 2)`` nominal dot centres ``(x, y)`` (nm), increasing in ``x`` (with a stack,
        only their number is read).
    material
        Fixes the carrier sign.
    pitch_nm
        One pitch for every bond or one a bond (nm; a stack takes only one); ``None`` keeps
        the nominal geometry.
    margin_nm
        Window margin beyond the outermost centres (nm), >= 0.
    min_pitch_fraction
        See :func:`qdlib.translation.translate_pitch`.

    Returns
    -------
    TranslatedPotential
        The windowed ``V`` (meV) and the dot centres at that pitch.
    """
    unit, centres_nm, pitch_nm = at_pitch(unit, centres_nm, pitch_nm)
    V = potential_energy_meV(unit, voltages, material=material)
    if pitch_nm is None:
        moved = TranslatedPotential(V, np.asarray(centres_nm, dtype=float))
    else:
        moved = translate_pitch(V, centres_nm, pitch_nm, min_pitch_fraction=min_pitch_fraction)
    window = crop_window(moved.potential, moved.centres_nm, margin_nm)
    return TranslatedPotential(window, moved.centres_nm)


@dataclass(frozen=True, eq=False)
class OnSite:
    """On-site energies of the dots and their first-order lever arms (:func:`onsite_levels`).

    Attributes
    ----------
    e_meV
        ``(N,)`` on-site energies (meV).
    arms_meV_per_V
        ``(N, n_gate)`` ``d e_i / d Z_g`` (meV/V) for the requested gates.
    projection_weight
        ``(N,)`` as in :class:`HubbardParameters`.
    source
        ``"wannier"``: ``e_i = h_ii`` of the Wannier-like orbitals (the Hubbard model's);
        ``"oscillator"``: ``<phi_i|H|phi_i>`` of each dot's fitted ``(0, 0)`` oscillator
        orbital, defined whatever the lowest states are (a coarse level for dots so
        detuned that the Wannier construction does not hold).
    """

    e_meV: np.ndarray
    arms_meV_per_V: np.ndarray
    projection_weight: np.ndarray
    source: str


def onsite_levels(
    unit: Units,
    voltages: Voltages,
    *,
    gates: Sequence[str],
    centres_nm: ArrayLike,
    material: Material,
    pitch_nm: float | Sequence[float] | None = None,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    source: str = "wannier",
) -> OnSite:
    """On-site energies and lever arms ``d e_i / d Z_g = <w_i| q phi_g |w_i>`` (meV/V).

    ``source="wannier"`` uses the Hubbard model's orbitals (:func:`lever_arms`; raises
    :class:`WellError` where the model does not hold); ``"oscillator"`` the fitted ``(0,
    0)`` orbitals ``phi_i``, normalised on the grid, with ``e_i = <phi_i|H|phi_i>`` (raises
    only for missing wells). No Coulomb integral either way.
    """
    if source not in ("wannier", "oscillator"):
        raise ValueError(f"source must be 'wannier' or 'oscillator', got {source!r}")
    names = gate_names(unit)
    unknown = sorted(set(gates) - set(names))
    if unknown:
        raise KeyError(f"no gate named {unknown}; gates are {names}")
    moved = potential_at_pitch(
        unit,
        voltages,
        centres_nm=centres_nm,
        material=material,
        pitch_nm=pitch_nm,
        margin_nm=settings.margin_nm,
    )
    h = grid_spacing_nm(moved.potential)
    x = moved.potential.coords["x"].values
    y = moved.potential.coords["y"].values
    if source == "wannier":
        _, dots = _dot_hamiltonian(
            moved.potential,
            moved.centres_nm,
            material=material,
            method=settings.method,
            n_shell=settings.n_shell,
            fd_order=settings.fd_order,
            min_weight=settings.min_projection_weight,
        )
        e, weight, density = dots.e_meV, dots.projection_weight, dots.orbitals**2 * h * h
    else:
        oscillators = fit_oscillators(moved.potential, moved.centres_nm, material=material)
        phi, _ = lcho_basis(oscillators, x, y, n_shell=0, material=material)
        H, S = lcho_matrices(moved.potential, phi, material=material, fd_order=settings.fd_order)
        e = np.diag(H) / np.diag(S)
        density = phi**2 * h * h / np.diag(S)[:, None, None]
        weight = np.full(len(e), np.nan)
    arms = density_lever_arms(unit, density, x, y, gates=gates, material=material,
                              centres_nm=centres_nm, pitch_nm=pitch_nm)
    return OnSite(
        e_meV=_frozen(np.asarray(e, dtype=float)),
        arms_meV_per_V=_frozen(arms),
        projection_weight=_frozen(np.asarray(weight, dtype=float)),
        source=source,
    )


def density_lever_arms(
    unit: Units,
    density: np.ndarray,
    x_nm: np.ndarray,
    y_nm: np.ndarray,
    *,
    gates: Sequence[str],
    material: Material,
    centres_nm: ArrayLike | None = None,
    pitch_nm: float | Sequence[float] | None = None,
) -> np.ndarray:
    """``(N, n_gate)`` first-order lever arms ``q sum_nodes rho_i phi_g`` (meV/V) of the dot
    densities ``density`` (``(N, ny, nx)``, each summing to 1 on the window's nodes
    ``x_nm``, ``y_nm``: ``h^2 w_i^2`` of the orbitals). With ``pitch_nm`` each ``phi_g`` is
    at that pitch like the potential (:func:`potential_at_pitch`; ``centres_nm`` the nominal
    centres)."""
    window = {"x": x_nm, "y": y_nm}
    unit, centres_nm, pitch_nm = at_pitch(unit, centres_nm, pitch_nm)
    arms = np.empty((density.shape[0], len(gates)))
    for k, g in enumerate(gates):
        phi_g = unit["phi"].sel(gate=g).transpose("y", "x")
        phi_g = xr.DataArray(phi_g.values, dims=("y", "x"), coords={"y": phi_g.y, "x": phi_g.x})
        if pitch_nm is not None:
            phi_g = translate_pitch(phi_g, centres_nm, pitch_nm).potential
        qphi = material.charge_sign * 1e3 * phi_g.sel(window).values  # meV per V
        arms[:, k] = np.tensordot(density, qphi, axes=2)
    return arms


def lever_arms(
    unit: Units,
    voltages: Voltages,
    *,
    centres_nm: ArrayLike,
    material: Material,
    gates: Sequence[str] | None = None,
    pitch_nm: float | Sequence[float] | None = None,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> xr.DataArray:
    """Lever arms ``d e_i / d Z_g`` (meV/V) of every dot ``i`` and gate ``g``, first order.

    ``H(Z) = T + q (phi_0 + sum_g Z_g phi_g)`` is affine in the voltages, so first-order
    perturbation theory in the dot orbitals gives

    .. math::

        \\frac{\\partial e_i}{\\partial Z_g} \\approx \\langle w_i | q \\phi_g | w_i \\rangle
        = q\\, h^2 \\sum_{\\mathrm{nodes}} w_i^2 \\phi_g ,

    one weighted sum a gate, no further solve. It neglects the rotation of the orbitals
    within the span of the ``N`` lowest states, ``2 t_ij <d w_i / dZ_g | w_j>`` (of the order
    of ``t`` times the change of the dots' mixing angle a volt; zero for an isolated dot),
    and the drift of the fitted ``(0, 0)`` orbitals that define ``w_i``. Measured against
    central differences of ``e_i`` (``tests/test_hubbard.py``): within 3e-4 of the largest
    arm with ``t`` comparable to the detuning. Translation and the stack's spline are linear,
    so at a pitch the ``phi_g`` at that pitch are used.

    Parameters
    ----------
    unit, voltages, centres_nm, material, pitch_nm
        As in :func:`potential_at_pitch`.
    gates
        Gates to report, in this order; all gates of ``unit`` by default.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``margin_nm`` (the window).

    Returns
    -------
    xarray.DataArray
        dims ``("dot", "gate")`` in meV/V. Negative for an electron under its plunger: a more
        positive plunger lowers the level (the conventional lever arm is
        ``alpha = -(d e / d Z) / e``, in eV/V).
    """
    names = gate_names(unit)
    chosen = names if gates is None else [str(g) for g in gates]
    levels = onsite_levels(
        unit,
        voltages,
        gates=chosen,
        centres_nm=centres_nm,
        material=material,
        pitch_nm=pitch_nm,
        settings=settings,
    )
    arms = levels.arms_meV_per_V
    return xr.DataArray(
        arms,
        dims=("dot", "gate"),
        coords={
            "dot": ("dot", np.arange(arms.shape[0]), _attrs("1", "dot index along the chain")),
            "gate": ("gate", chosen, _attrs("1", "gate name")),
        },
        name="lever_arm",
        attrs=_attrs("meV/V", "first-order lever arm d e_i / d Z_g of the dot level"),
    )


def table_vs_pitch(
    unit: Units,
    voltages: Voltages,
    pitches_nm: ArrayLike,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    seed: int = 0,
    electrostatics: DeviceElectrostatics | None = None,
) -> xr.Dataset:
    """Hubbard parameters against the pitch ``a`` (paper Fig. 3a, b), at fixed voltages.

    Every bond gets the same pitch ``a`` (gates re-placed with a stack for ``unit``, else
    translation of the nominal potential: :func:`potential_at_pitch`). A pitch
    where the wells are missing or merged (:class:`WellError`) gives NaN and
    ``valid = False``, its reason in the ``failures`` attribute.

    Parameters
    ----------
    unit, voltages, centres_nm, material
        As in :func:`potential_at_pitch`.
    pitches_nm
        ``(n_pitch,)`` pitches (nm), each > 0.
    settings, seed
        As in :func:`hubbard_parameters` (the same seed at every pitch); ``settings.margin_nm``
        is the window.
    electrostatics
        The design's image charges (:mod:`qdlib.screening`) for ``U_screened``, each orbital
        moved back under its own gates; ``None``: ``U_screened`` is NaN.

    Returns
    -------
    xarray.Dataset
        dims ``pitch``, ``dot``, ``bond`` (bond ``k`` joins dots ``k`` and ``k + 1``),
        ``level``; variables ``t``, ``J``, ``U_over_t`` (``U_k k+1 / |t|`` with the harmonic
        mean ``U`` of the bond, so ``J = 4 |t| / (U/t)``), ``U``, ``U_sdev``, ``U_screened``
        and ``U_screened_over_t``, ``e``, ``x_dot``, ``energy``, ``valid``.
    """
    pitches = _positive_1d(pitches_nm, "pitches_nm")
    margin_nm = settings.margin_nm
    n = np.asarray(centres_nm, dtype=float).shape[0]
    t, J = (np.full((pitches.size, n - 1), np.nan) for _ in range(2))
    U, U_sdev, U_screened, e, x_dot, energy = (np.full((pitches.size, n), np.nan) for _ in range(6))
    valid = np.zeros(pitches.size, dtype=bool)
    failures = []
    for p, a in enumerate(pitches):
        moved = potential_at_pitch(
            unit,
            voltages,
            centres_nm=centres_nm,
            material=material,
            pitch_nm=float(a),
            margin_nm=margin_nm,
        )
        try:
            hub = hubbard_parameters(
                moved.potential,
                centres_nm=moved.centres_nm,
                material=material,
                settings=settings,
                seed=seed,
            )
        except WellError as err:
            failures.append(f"pitch {a} nm: {err}")
            continue
        valid[p] = True
        t[p], J[p] = _bonds(hub.t_meV), _bonds(hub.J_meV)
        U[p], U_sdev[p], e[p] = hub.U_meV, hub.U_sdev_meV, hub.e_meV
        x_dot[p], energy[p] = hub.centres_nm[:, 0], hub.energies_meV
        if electrostatics is not None:
            U_screened[p] = electrostatics.screened_U(
                hub.orbitals,
                hub.x_nm,
                hub.y_nm,
                material=material,
                shift_nm=np.asarray(centres_nm, dtype=float) - moved.centres_nm,
            ).U_meV
    U_bond = 2 / (1 / U[:, :-1] + 1 / U[:, 1:])
    U_screened_bond = 2 / (1 / U_screened[:, :-1] + 1 / U_screened[:, 1:])
    data = {
        "t": t,
        "J": J,
        "U_over_t": U_bond / np.abs(t),
        "U": U,
        "U_sdev": U_sdev,
        "U_screened": U_screened,
        "U_screened_over_t": U_screened_bond / np.abs(t),
        "e": e,
        "x_dot": x_dot,
        "energy": energy,
        "valid": valid,
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
        "level": np.arange(n),
    }
    attrs = _settings(settings, unit) | {
        "coulomb": settings.coulomb,
        "well_width_nm": float(settings.well_width_nm),
        "neval": int(settings.neval),
        "seed": int(seed),
        "failures": "; ".join(failures),
    }
    return build_dataset(_PITCH_VARIABLES, data, attrs=attrs)


def table_vs_barrier(
    unit: Units,
    base_voltages: Voltages,
    barrier_gate: str,
    barrier_values_V: ArrayLike,
    pitches_nm: ArrayLike,
    *,
    centres_nm: ArrayLike,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> xr.Dataset:
    """``|t|`` against one barrier voltage for several pitches (paper Fig. 3c, d).

    Single-particle only (no ``U``). Points without one separate well a dot give NaN and
    ``valid = False``.

    Parameters
    ----------
    unit, centres_nm, material
        As in :func:`potential_at_pitch`.
    base_voltages
        Voltages of every gate (V); ``barrier_gate``'s value is replaced by the sweep.
    barrier_gate
        Name of the swept gate.
    barrier_values_V
        ``(n_v,)`` its voltages (V).
    pitches_nm
        ``(n_pitch,)`` pitches (nm), each > 0, applied to every bond.
    settings
        Its ``method``, ``n_shell``, ``fd_order`` and ``margin_nm`` (the window); no Coulomb
        integral.

    Returns
    -------
    xarray.Dataset
        dims ``barrier_voltage``, ``pitch``, ``bond``, ``dot``; variables ``abs_t``, ``t``,
        ``e``, ``valid``.
    """
    method, n_shell, margin_nm = settings.method, settings.n_shell, settings.margin_nm
    names = gate_names(unit)
    if barrier_gate not in names:
        raise KeyError(f"no gate named {barrier_gate!r}; gates are {names}")
    base = voltage_vector(names, base_voltages)
    values = np.asarray(barrier_values_V, dtype=float)
    if values.ndim != 1 or values.size < 1 or not np.all(np.isfinite(values)):
        raise ValueError(f"barrier_values_V must be a finite 1D array, got {values!r}")
    pitches = _positive_1d(pitches_nm, "pitches_nm")
    n = np.asarray(centres_nm, dtype=float).shape[0]
    t = np.full((values.size, pitches.size, n - 1), np.nan)
    e = np.full((values.size, pitches.size, n), np.nan)
    valid = np.zeros((values.size, pitches.size), dtype=bool)
    failures = []
    g = names.index(barrier_gate)
    for i, v in enumerate(values):
        z = base.copy()
        z[g] = v
        for p, a in enumerate(pitches):
            moved = potential_at_pitch(
                unit,
                z,
                centres_nm=centres_nm,
                material=material,
                pitch_nm=float(a),
                margin_nm=margin_nm,
            )
            try:
                _, dots = _dot_hamiltonian(
                    moved.potential,
                    moved.centres_nm,
                    material=material,
                    method=method,
                    n_shell=n_shell,
                    fd_order=settings.fd_order,
                    min_weight=settings.min_projection_weight,
                )
            except WellError as err:
                failures.append(f"{barrier_gate} = {v} V, pitch {a} nm: {err}")
                continue
            valid[i, p] = True
            t[i, p], e[i, p] = _bonds(dots.t_meV), dots.e_meV
    data = {
        "abs_t": np.abs(t),
        "t": t,
        "e": e,
        "valid": valid,
        "barrier_voltage": values,
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
    }
    table = dict(_BARRIER_VARIABLES)
    table["barrier_voltage"] = replace(
        table["barrier_voltage"], long_name=f"voltage on barrier gate {barrier_gate}"
    )
    attrs = _settings(settings, unit) | {
        "barrier_gate": barrier_gate,
        "base_voltages_V": base.tolist(),
        "gates": names,
        "failures": "; ".join(failures),
    }
    return build_dataset(table, data, attrs=attrs)


def pitch_validation(
    unit_at_pitch: Callable[[float], xr.Dataset],
    voltages: Voltages,
    pitches_nm: ArrayLike,
    *,
    nominal_pitch_nm: float,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    stack: PitchStack | None = None,
) -> xr.Dataset:
    """Validate the pitch methods against the design re-solved at each pitch (model chain).

    For each pitch ``a``, ``t`` of every bond from (i) the nominal potential translated to
    ``a``, (ii) the nominal solve with every gate's unit potential moved with its gate
    (:class:`qdlib.pitch.MovedGates`), (iii) with ``stack``, its splined solves at ``a``
    (:class:`qdlib.pitch.PitchStack`; ``a`` should be no knot of it, or (iii) is (iv)
    itself) and (iv) the potential of the design re-solved with its gates re-placed at
    ``a``, each with the ``lcho`` and the ``grid`` method, at the same voltages.

    Parameters
    ----------
    unit_at_pitch
        ``a -> unit potentials`` of the model design at pitch ``a`` (nm), e.g. a closure
        re-solving Poisson for ``qdlib.gates.model_design(grid, pitch_nm=a)``. Its gates must
        be the model chain's ``B0 P0 ... B{N}``; the dots sit at
        ``x_j = (j - (N - 1)/2) a``, ``y = 0``.
    voltages
        Gate voltages (V), as in :func:`potential_at_pitch`.
    pitches_nm
        ``(n_pitch,)`` pitches to compare (nm).
    nominal_pitch_nm
        Pitch ``a_nom`` whose potential is translated (nm).
    material
        As in :func:`table_vs_pitch`.
    settings
        Its ``n_shell``, ``fd_order`` and ``margin_nm`` (the window); both methods are run,
        ``method`` chooses the one of ``t_rel_error``.
    stack
        The design's stack of re-placed solves; ``None``: translation only.

    Returns
    -------
    xarray.Dataset
        ``t`` (pitch_method, source, pitch, bond) with pitch_method ``translation``,
        ``moved``, ``interpolated`` (with a stack) and ``replaced`` (the reference) and
        source (the
        ``method`` of :func:`hubbard_parameters`; a dim cannot be named ``method``, which
        :meth:`xarray.DataArray.sel` reserves) ``lcho`` / ``grid``; ``t_rel_error`` =
        ``t / t_replaced - 1`` (compared, pitch, bond) in ``settings.method``, compared the
        methods but ``replaced``; ``lcho_error`` = ``t_lcho / t_grid - 1`` (pitch_method,
        pitch, bond); every dot's ``projection_weight`` and ``valid``. A point below
        ``settings.min_projection_weight`` or without the dots' wells is NaN, with its reason
        in the ``failures`` attribute.
    """
    n_shell, margin_nm = settings.n_shell, settings.margin_nm
    pitches = _positive_1d(pitches_nm, "pitches_nm")
    nominal = unit_at_pitch(float(nominal_pitch_nm))
    gates = tuple(str(g) for g in nominal["gate"].values)
    n = (len(gates) - 1) // 2
    if n < 2 or gates != model_gate_names(n):
        raise ValueError(f"unit_at_pitch must return a model chain of >= 2 dots, got {gates}")
    if stack is not None and stack.gates != list(gates):
        raise ValueError(f"the stack's gates {stack.gates} are not the design's {list(gates)}")
    methods = ("translation", "moved", *(("interpolated",) if stack is not None else ()),
               "replaced")
    t = np.full((len(methods), 2, pitches.size, n - 1), np.nan)
    weight = np.full((len(methods), 2, pitches.size, n), np.nan)
    valid = np.zeros((len(methods), 2, pitches.size), dtype=bool)
    failures = []
    nominal_centres = _chain_centres(n, nominal_pitch_nm)
    moved_gates = MovedGates(nominal, nominal_centres)
    for p, a in enumerate(pitches):
        sources = {
            "translation": (nominal, float(a)),
            "moved": (moved_gates, float(a)),
            "interpolated": (stack, float(a)),
            "replaced": (unit_at_pitch(float(a)), None),
        }
        for i, name in enumerate(methods):
            unit, pitch = sources[name]
            moved = potential_at_pitch(
                unit,
                voltages,
                centres_nm=nominal_centres if name != "replaced" else _chain_centres(n, a),
                material=material,
                pitch_nm=pitch,
                margin_nm=margin_nm,
            )
            for m, method in enumerate(_METHODS):
                try:
                    _, dots = _dot_hamiltonian(
                        moved.potential,
                        moved.centres_nm,
                        material=material,
                        method=method,
                        n_shell=n_shell,
                        fd_order=settings.fd_order,
                    )
                    weight[i, m, p] = dots.projection_weight
                    check_projection_weight(
                        dots.projection_weight, settings.min_projection_weight
                    )
                except WellError as err:
                    failures.append(f"{name}, {method}, pitch {a} nm: {err}")
                    continue
                valid[i, m, p] = True
                t[i, m, p] = _bonds(dots.t_meV)
    chosen = t[:, _METHODS.index(settings.method)]
    data = {
        "t": t,
        "t_rel_error": chosen[:-1] / chosen[-1] - 1,
        "lcho_error": t[:, 0] / t[:, 1] - 1,
        "projection_weight": weight,
        "valid": valid,
        "pitch_method": list(methods),
        "compared": list(methods[:-1]),
        "source": list(_METHODS),
        "pitch": pitches,
        "bond": np.arange(n - 1),
        "dot": np.arange(n),
    }
    attrs = _settings(settings, method="lcho, grid") | {
        "error_method": settings.method,
        "pitch_realisation": "; ".join(
            f"{name}: {_REALISATION[name]}" for name in ("translation", "moved")
        ) + ("; interpolated: the stack's spline at pitches that are not its knots"
             if stack is not None else "") + "; replaced: the design re-solved at the pitch",
        "stack_pitches_nm": [] if stack is None else stack.pitches_nm.tolist(),
        "nominal_pitch_nm": float(nominal_pitch_nm),
        "voltages_V": voltage_vector(gates, voltages).tolist(),
        "gates": list(gates),
        "failures": "; ".join(failures),
    }
    return build_dataset(_EXACT_VARIABLES, data, attrs=attrs)


def _dot_hamiltonian(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    *,
    material: Material,
    method: str,
    n_shell: int,
    fd_order: int,
    min_weight: float = 0.0,
) -> tuple[tuple[Oscillator, ...], DotHamiltonian]:
    """Fitted oscillators and Wannier-like ``h``; a potential without the dots' wells, or a
    dot with less than ``min_weight`` of its s-orbital in the ``N`` lowest states, raises
    :class:`WellError`, anything else (bad input, a numerical failure) its own error."""
    if method not in _METHODS:
        raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
    if isinstance(n_shell, bool) or int(n_shell) != n_shell or n_shell < 0:
        raise ValueError(f"n_shell must be an integer >= 0, got {n_shell!r}")
    grid_spacing_nm(potential)  # malformed input is a ValueError, not a WellError
    centres = np.asarray(centres_nm, dtype=float)
    if centres.ndim != 2 or centres.shape[1] != 2 or centres.shape[0] < 1:
        raise ValueError(f"centres_nm must have shape (N, 2), got {centres.shape}")
    if not np.all(np.isfinite(centres)):
        raise ValueError(f"centres_nm must be finite, got {centres.tolist()}")
    oscillators = fit_oscillators(potential, centres, material=material)
    dots = dot_hamiltonian(
        potential,
        oscillators,
        material=material,
        source=method,
        n_shell=int(n_shell),
        fd_order=int(fd_order),
    )
    check_projection_weight(dots.projection_weight, min_weight)
    return oscillators, dots


def _bonds(matrix: np.ndarray) -> np.ndarray:
    """Nearest-neighbour elements ``M_k,k+1`` of an ``(N, N)`` matrix."""
    return np.diagonal(matrix, offset=1).copy()


def _chain_centres(n: int, pitch_nm: float) -> np.ndarray:
    """Dot centres of the model chain: ``x_j = (j - (N - 1)/2) a``, ``y = 0``."""
    return np.column_stack([(np.arange(n) - (n - 1) / 2) * pitch_nm, np.zeros(n)])


def _positive_1d(values: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"{name} must be a 1D array of finite values > 0, got {values!r}")
    return a


def pitch_method(unit: Units) -> str:
    """``"replaced"`` for a stack (:class:`qdlib.pitch.PitchStack`), ``"moved"`` for
    :class:`qdlib.pitch.MovedGates`, else ``"translation"``."""
    if isinstance(unit, MovedGates):
        return "moved"
    return "translation" if isinstance(unit, xr.Dataset) else "replaced"


def _settings(
    settings: HubbardSettings, unit: Units | None = None, method: str | None = None
) -> dict[str, object]:
    realised = {} if unit is None else {
        "pitch_method": pitch_method(unit),
        "pitch_realisation": _REALISATION[pitch_method(unit)],
    }
    return realised | {
        "method": method or settings.method,
        "n_shell": int(settings.n_shell),
        "fd_order": int(settings.fd_order),
        "window_margin_nm": float(settings.margin_nm),
        "min_projection_weight": float(settings.min_projection_weight),
    }
