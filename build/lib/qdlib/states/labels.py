"""Tight-binding suitability labels of a dot-array potential (paper section II).

A potential with dots at given centres is accepted when

(a) ``p = prod_j p_j > p0``, ``p_j`` the fraction of the normalised summed density of the
    ``n0`` lowest states within ``R`` of centre ``j``, and no well is empty;
(b) the ``n0``-th level is at or below the chemical potential: ``E_n0 <= mu``.

Two readings of "no well is empty" are kept side by side:

- ``label_paper``: the paper's criteria as printed, (a) on ``p`` alone and (b).
- ``label_strict`` (:attr:`LabelResult.label` by default): also requires separate wells: a
  local minimum of ``V`` within ``R`` of every centre, and across every bond (consecutive dots
  of a chain, nearest neighbours of an array) a saddle above both minima. It
  rejects one merged well spanning two centres, which the paper label can accept, and a
  well whose bottom lies on or past the window edge (no interior minimum: the crop cut it).

A third label needs the ``N``-site model itself:

- ``label_model``: the strict label and a valid ``N``-site model (:func:`check_model`): the
  construction of ``e`` and ``t`` that BO uses (:func:`qdlib.states.sites.site_model`) holds,
  every dot's s-orbital keeping at least ``hubbard.min_projection_weight`` of its weight in
  the span of the ``N`` lowest states. The strict label accepts potentials where the ``N``
  lowest states are not the dots' s-orbitals (one dot detuned by about its orbital spacing):
  wells, density and levels pass, but no ``N``-site model exists there. The check costs one
  oscillator fit and LCHO solve (no Coulomb integral), so :mod:`qdlib.states.trainset` runs it only
  on samples the strict label accepts.

Every eigenvalue exceeds ``min V`` (the kinetic term is positive definite), so a potential
with ``min V >= mu`` fails (b) exactly, and is labelled without an eigensolve.

For ``N`` dots sharing the density equally ``p = N^-N`` (0.25, 0.037, 0.004 for
``N = 2, 3, 4``), so the paper's ``p0 = 0.05`` is a two-dot threshold: scale it for chains.

All raw quantities are returned, and :func:`labels_from_raw` recomputes the strict and paper
labels from them for other thresholds ``p0`` and ``mu`` without a new solve. The model label
is not recomputed: a sample that a looser threshold newly accepts was never checked, and a
failed check is not always a matter of the weight threshold (a missing well, or the dots'
orbitals linearly dependent in the span).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy import ndimage

from qdlib._util import read_only as _read_only
from qdlib.electrostatics.potential import grid_spacing_nm
from qdlib.material import Material
from qdlib.states.schrodinger import EIGSH_TOL, solve_states
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings, Verdict, site_model

__all__ = [
    "LabelResult",
    "Wells",
    "chain_bonds",
    "check_model",
    "find_wells",
    "label_potential",
    "labels_from_raw",
]

_DEFAULT_MATERIAL = Material()  # frozen, so one shared default instance is safe


@dataclass(frozen=True, eq=False)
class Wells:
    """Wells of a potential near the dot centres and the saddles between them.

    Attributes
    ----------
    minimum_meV
        ``(N,)`` value of ``V`` at the lowest local minimum within ``R`` of each centre,
        NaN where there is none (an empty well).
    position_nm
        ``(N, 2)`` its ``(x, y)`` in nm, NaN where there is none.
    saddle_meV
        ``(n_bond,)`` minimax (lowest-pass) value of ``V`` between the wells of each bond's
        two dots, NaN where either well is missing.
    bonds
        ``(n_bond, 2)`` the dots of each bond: ``(j, j + 1)`` for a chain, the lattice's
        nearest neighbours for an array (:func:`qdlib.layouts.arrays.array_bonds`).
    """

    minimum_meV: np.ndarray
    position_nm: np.ndarray
    saddle_meV: np.ndarray
    bonds: np.ndarray

    @property
    def barrier_meV(self) -> np.ndarray:
        """``(n_bond,)`` saddle height above the higher of the bond's two minima, >= 0."""
        i, j = self.bonds.T
        return self.saddle_meV - np.maximum(self.minimum_meV[i], self.minimum_meV[j])

    def separate(self, min_barrier_meV: float = 0.0) -> bool:
        """True when every well exists and every barrier exceeds ``min_barrier_meV``."""
        barrier = self.barrier_meV
        return bool(
            np.all(np.isfinite(self.minimum_meV))
            and np.all(np.isfinite(barrier))
            and np.all(barrier > min_barrier_meV)
        )


@dataclass(frozen=True, eq=False)
class LabelResult:
    """Labels of one potential and the raw quantities they come from.

    Attributes
    ----------
    levels_meV
        ``(n0,)`` lowest single-particle levels in meV; all NaN when ``shortcut``.
    p_j
        ``(N,)`` fraction of the normalised ``n0``-state density within ``R`` of each centre;
        all NaN when ``shortcut``.
    min_V_meV
        Minimum of the potential over the window, meV.
    wells
        Well minima, their positions and the saddles across the bonds.
    shortcut
        True when ``min V >= mu`` settled the label without an eigensolve.
    wells_separate
        Every dot has its own well and every barrier exceeds ``min_barrier_meV``.
    label_strict, label_paper
        The strict and the paper-literal labels (see the module docstring).
    strict
        Which of the two :attr:`label` returns.
    """

    levels_meV: np.ndarray
    p_j: np.ndarray
    min_V_meV: float
    wells: Wells
    shortcut: bool
    wells_separate: bool
    label_strict: bool
    label_paper: bool
    strict: bool

    @property
    def p(self) -> float:
        """``p = prod_j p_j`` (NaN when ``shortcut``)."""
        return float(np.prod(self.p_j))

    @property
    def label(self) -> bool:
        """The label selected by ``strict``."""
        return self.label_strict if self.strict else self.label_paper


def check_model(
    potential: xr.DataArray,
    centres_nm: Sequence[Sequence[float]] | np.ndarray,
    *,
    material: Material = _DEFAULT_MATERIAL,
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> Verdict:
    """Whether ``potential`` holds the ``N``-site model of its dots, as BO builds it.

    Parameters
    ----------
    potential
        Carrier potential energy (meV), dims ``("y", "x")``, the whole Schrodinger window of
        the model (BO's: :func:`qdlib.states.window.potential_at_pitch` with
        ``settings.margin_nm``).
    centres_nm
        ``(N, 2)`` dot centres ``(x, y)`` in nm.
    material
        Effective-mass material.
    settings
        The ``hubbard`` settings: ``method``, ``n_shell``, ``fd_order`` and
        ``min_projection_weight``.

    Returns
    -------
    qdlib.states.sites.Verdict
        The verdict of :func:`qdlib.states.sites.site_model`; bad input or a numerical
        failure is an error, never a verdict.
    """
    return site_model(potential, centres_nm, material=material, settings=settings).verdict


def labels_from_raw(
    levels_meV: ArrayLike,
    p_j: ArrayLike,
    min_V_meV: ArrayLike,
    wells_separate: ArrayLike,
    *,
    p0: float = 0.05,
    mu_meV: float = -150.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Strict and paper labels from stored raw quantities, for thresholds ``p0`` and ``mu``.

    Vectorised over leading sample dimensions.

    Parameters
    ----------
    levels_meV
        ``(..., n0)`` levels in meV (NaN for samples settled by the shortcut).
    p_j
        ``(..., N)`` density fractions per dot.
    min_V_meV
        ``(...)`` window minimum of the potential in meV.
    wells_separate
        ``(...)`` bool, see :class:`LabelResult`.
    p0, mu_meV
        Thresholds: ``prod p_j > p0`` and ``levels[..., -1] <= mu_meV``.

    Returns
    -------
    label_strict, label_paper
        ``(...)`` bool arrays.

    Raises
    ------
    ValueError
        If a sample was settled by the shortcut (no levels) but has ``min V < mu_meV``: its
        label at this ``mu`` needs an eigensolve.
    """
    levels = np.asarray(levels_meV, dtype=float)
    p = np.prod(np.asarray(p_j, dtype=float), axis=-1)
    min_V = np.asarray(min_V_meV, dtype=float)
    separate = np.asarray(wells_separate, dtype=bool)
    top = levels[..., -1]
    needs_solve = np.isnan(top) & (min_V < mu_meV)
    if np.any(needs_solve):
        raise ValueError(
            f"{int(np.count_nonzero(needs_solve))} sample(s) were settled by the min V "
            f"shortcut at a lower mu and need an eigensolve for mu_meV={mu_meV}"
        )
    # NaN comparisons are False, so unsolved samples (min V >= mu) are rejected, as exact.
    paper = (p > p0) & (top <= mu_meV)
    return paper & separate, paper


def find_wells(
    potential: xr.DataArray,
    centres_nm: Sequence[Sequence[float]] | np.ndarray,
    *,
    radius_nm: float = 50.0,
    bonds: Sequence[Sequence[int]] | None = None,
) -> Wells:
    """Locate the well of each dot and the saddle across each bond.

    Parameters
    ----------
    potential
        ``("y", "x")`` potential energy in meV on a uniform grid in nm.
    centres_nm
        ``(N, 2)`` dot centres ``(x, y)`` in nm, ``N >= 2``.
    radius_nm
        A dot's well is the lowest local minimum of ``V`` within this distance of its centre.
    bonds
        Pairs of dot indices whose wells must be separate (:func:`chain_bonds` by default:
        consecutive entries, a chain).

    Returns
    -------
    Wells

    Notes
    -----
    A local minimum is an interior node whose ``V`` is <= its 8 neighbours; nodes on the
    window edge are excluded, as a minimum there is an artefact of the crop (the potential
    still falls outside the window).

    The saddle between two wells is the minimax value: the lowest level ``L`` at which the
    two minima are connected within ``{V <= L}`` (4-connected, the couplings of the 5-point
    Hamiltonian). It is the exact barrier top of the best path on the grid, found by
    bisection over the sorted node values with connected-component labelling, so it follows
    curved or off-axis passes that a straight segment between the minima would miss. Two dots
    sharing one minimum, or joined by a monotonic descent (one merged well), get a barrier of
    0.
    """
    centres = _centres(centres_nm)
    pairs = _bonds(bonds, len(centres))
    if not radius_nm > 0:
        raise ValueError(f"radius_nm must be > 0, got {radius_nm!r}")
    grid_spacing_nm(potential)
    V = potential.transpose("y", "x").values
    x = potential.coords["x"].values
    y = potential.coords["y"].values
    X, Y = np.meshgrid(x, y)

    is_min = V <= ndimage.minimum_filter(V, size=3, mode="nearest")
    is_min[[0, -1], :] = False
    is_min[:, [0, -1]] = False

    n = len(centres)
    minimum = np.full(n, np.nan)
    position = np.full((n, 2), np.nan)
    nodes: list[tuple[int, int] | None] = []
    for j, (cx, cy) in enumerate(centres):
        candidates = is_min & ((X - cx) ** 2 + (Y - cy) ** 2 <= radius_nm**2)
        if not candidates.any():
            nodes.append(None)
            continue
        flat = np.flatnonzero(candidates)
        best = np.unravel_index(flat[np.argmin(V.ravel()[flat])], V.shape)
        nodes.append((int(best[0]), int(best[1])))
        minimum[j] = V[best]
        position[j] = X[best], Y[best]

    saddle = np.full(len(pairs), np.nan)
    for k, (i, j) in enumerate(pairs):
        a, b = nodes[i], nodes[j]
        if a is not None and b is not None:
            saddle[k] = _minimax_level(V, a, b)
    return Wells(
        minimum_meV=_read_only(minimum),
        position_nm=_read_only(position),
        saddle_meV=_read_only(saddle),
        bonds=pairs,
    )


def chain_bonds(n_dots: int) -> np.ndarray:
    """``(n_dots - 1, 2)`` the bonds ``(j, j + 1)`` of a chain."""
    j = np.arange(n_dots - 1)
    pairs = np.column_stack([j, j + 1])
    pairs.flags.writeable = False
    return pairs


def _bonds(bonds: Sequence[Sequence[int]] | None, n_dots: int) -> np.ndarray:
    if bonds is None:
        return chain_bonds(n_dots)
    pairs = np.array(bonds, dtype=int).reshape(-1, 2)
    pairs.flags.writeable = False
    if pairs.size == 0 or pairs.min() < 0 or pairs.max() >= n_dots or np.any(
        pairs[:, 0] == pairs[:, 1]
    ):
        raise ValueError(f"bonds must pair two different dots of {n_dots}, got {pairs.tolist()}")
    return pairs


def label_potential(
    potential: xr.DataArray,
    centres_nm: Sequence[Sequence[float]] | np.ndarray,
    *,
    material: Material = _DEFAULT_MATERIAL,
    n0: int = 6,
    p0: float = 0.05,
    radius_nm: float = 50.0,
    mu_meV: float = -150.0,
    strict: bool = True,
    min_barrier_meV: float = 0.0,
    tol: float = EIGSH_TOL,
    bonds: Sequence[Sequence[int]] | None = None,
) -> LabelResult:
    """Label a potential as suitable (True) or not for an ``N``-site tight-binding model.

    Parameters
    ----------
    potential
        Carrier potential energy in meV on the Schrodinger window, dims ``("y", "x")``,
        coordinates in nm (see :func:`qdlib.states.schrodinger.solve_states`).
    centres_nm
        ``(N, 2)`` dot (plunger) centres ``(x, y)`` in nm, ``N >= 2``.
    material
        Effective-mass material of the 2DEG.
    n0
        Number of lowest states whose density is summed; the ``n0``-th level is tested.
    p0
        Threshold on ``p = prod_j p_j``.
    radius_nm
        ``R``: radius of the disc around each centre for ``p_j`` and the well search.
    mu_meV
        Chemical potential ``mu`` in meV.
    strict
        Which label :attr:`LabelResult.label` returns; both are always computed.
    min_barrier_meV
        A barrier must exceed this to separate two wells (strict label only).
    tol
        Eigensolver tolerance, see :data:`qdlib.states.schrodinger.EIGSH_TOL`.
    bonds
        Dot pairs whose wells must be separate (:func:`find_wells`; default a chain's).

    Returns
    -------
    LabelResult
        Labels and raw quantities; ``shortcut`` is True when ``min V >= mu`` made the
        eigensolve unnecessary.
    """
    centres = _centres(centres_nm)
    if not (isinstance(n0, int | np.integer) and n0 >= 1):
        raise ValueError(f"n0 must be an integer >= 1, got {n0!r}")
    if not 0 <= p0 < 1:
        raise ValueError(f"p0 must be in [0, 1), got {p0!r}")
    if not min_barrier_meV >= 0:
        raise ValueError(f"min_barrier_meV must be >= 0, got {min_barrier_meV!r}")
    wells = find_wells(potential, centres, radius_nm=radius_nm, bonds=bonds)
    min_V = float(potential.min())
    shortcut = min_V >= mu_meV
    if shortcut:
        levels = np.full(n0, np.nan)
        p_j = np.full(len(centres), np.nan)
    else:
        res = solve_states(potential, material=material, n_states=n0, tol=tol)
        levels = res.energies_meV
        p_j = _disc_fractions(res.states, res.x_nm, res.y_nm, centres, radius_nm)
    separate = wells.separate(min_barrier_meV)
    label_strict, label_paper = labels_from_raw(levels, p_j, min_V, separate, p0=p0, mu_meV=mu_meV)
    return LabelResult(
        levels_meV=_read_only(levels),
        p_j=_read_only(p_j),
        min_V_meV=min_V,
        wells=wells,
        shortcut=bool(shortcut),
        wells_separate=separate,
        label_strict=bool(label_strict),
        label_paper=bool(label_paper),
        strict=strict,
    )


def _centres(centres_nm: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    c = np.asarray(centres_nm, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 2:
        raise ValueError(f"centres_nm must have shape (N, 2) with N >= 2, got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("centres_nm contains NaN or inf")
    return c


def _disc_fractions(
    states: np.ndarray, x: np.ndarray, y: np.ndarray, centres: np.ndarray, radius_nm: float
) -> np.ndarray:
    """Fraction of ``sum_i |psi_i|^2 / n`` (nm^-2, unit integral) in each centre's disc."""
    h = x[1] - x[0]
    density = np.sum(states**2, axis=0) * (h * h / len(states))
    X, Y = np.meshgrid(x, y)
    return np.array(
        [density[(X - cx) ** 2 + (Y - cy) ** 2 <= radius_nm**2].sum() for cx, cy in centres]
    )


def _minimax_level(V: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> float:
    """Lowest ``L`` with ``a`` and ``b`` in one 4-connected component of ``{V <= L}``."""
    levels = np.unique(V[V >= max(V[a], V[b])])
    lo, hi = 0, len(levels) - 1  # at levels[-1] = max V every node is included
    while lo < hi:
        mid = (lo + hi) // 2
        components, _ = ndimage.label(V <= levels[mid])
        if components[a] == components[b]:
            hi = mid
        else:
            lo = mid + 1
    return float(levels[lo])
