"""The one-band model the device's many-body levels ask for, and whether one exists.

Given the device's lowest levels of ``N`` carriers on ``N`` dots
(:func:`qdlib.hubbard.manybody.ci_levels`, with their one-band weights) and a starting
one-band model (the extended model of :func:`qdlib.hubbard.lattice_model.wannier_model`),
:func:`fit_effective` fits the effective model

.. math::

    h_{ij} = e_i \\delta_{ij} + (1 + a_{g(ij)})\\, t_{ij}, \\quad U_i (1 + b), \\quad
    V_{ij} (1 + c), \\quad X_{ij} (1 + d) \\quad (P_{ij} = X_{ij}),

``e``, ``t``, ``U``, ``V``, ``X`` of the start, with one ``t`` correction ``a_g`` a bond and
one for the weak pairs together (:func:`hopping_groups`), to the device's one-band levels
(absolute energies, so ``V`` is fixed by the ``(1,1)`` levels and ``U`` by the doubly
occupied ones). For two dots that is four corrections for four levels (the triplet, the
``(1,1)`` singlet and the two doubly occupied singlets): the fit of a symmetric pair is exact
where a one-band model holds (the exchange ``X`` splits the singlets as the device does); a
detuned pair whose dots lose different fractions of their ``U`` to correlation leaves a
residual. A plaquette has eight corrections for its ten levels, so its residual says little,
and the miss of its spin levels (:func:`spin_miss`) is judged besides. Density-assisted
hopping is absorbed into ``t`` (the effective ``t`` at filling ``N``) and correlation into
``U`` and ``X``.

Levels are matched within each spin sector, in order: the device's levels whose one-band
weight is at least ``min_weight`` against the model's lowest of the same spin.

Validity (:func:`one_band_verdict`): ``N`` carriers on ``N`` dots have ``C(N, N // 2)`` spin
multiplets of singly occupied dots below the charge gap; a one-band model holds when those
and the next level (the first charge excitation) are all one-band levels. An orbital
excitation among them breaks it, and the verdict names that level.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np
from scipy import optimize

from qdlib.hubbard.lattice_model import LatticeModel, extended_hubbard
from qdlib.hubbard.manybody import Levels

__all__ = [
    "DEFAULT_MIN_WEIGHT",
    "SPIN_BAND_FLOOR_MEV",
    "Effective",
    "FitError",
    "OneBand",
    "fit_effective",
    "hopping_groups",
    "match_levels",
    "one_band_verdict",
    "spin_miss",
]

DEFAULT_MIN_WEIGHT = 0.5
"""Least one-band weight of a device level that a one-band model must hold."""

SPIN_BAND_FLOOR_MEV = 1e-4
"""Spin bands narrower than this (meV) are judged as this wide by :func:`spin_miss`: no
experiment resolves a smaller exchange, and the fit fixes ``t`` only loosely there."""

# Starting corrections (U, V, X; those of t start at 0) of the fit, tried in turn until one
# fits this well (meV).
_STARTS = ((0.0, 0.0, 0.0), (-0.1, 0.0, 0.0), (-0.2, 0.0, 0.0))
_GOOD_FIT_MEV = 1e-4
# Weight of the rows holding the bonds' t corrections to their mean (per unit correction,
# against level residuals of order 1 in the spin band's units).
_HOLD = 1e-2


class FitError(RuntimeError):
    """The effective model's fit failed (a numerical failure, not a verdict)."""


@dataclass(frozen=True)
class OneBand:
    """Whether a one-band model holds for the device's lowest levels.

    Attributes
    ----------
    holds
        The spin multiplets and the first charge excitation are all one-band levels.
    n_spin
        ``C(N, N // 2)``: multiplets below the charge gap.
    breaking_level
        Index of the first level that is not a one-band level among the ``n_spin + 1``
        lowest (``-1`` when it holds).
    reason
        Empty when it holds, else the level that breaks it, with its energy and weight.
    """

    holds: bool
    n_spin: int
    breaking_level: int
    reason: str


def one_band_verdict(device: Levels, n_sites: int, min_weight: float = DEFAULT_MIN_WEIGHT
                     ) -> OneBand:
    """:class:`OneBand` of the device's levels of ``N = n_sites`` carriers (module
    docstring). Needs at least ``C(N, N // 2) + 1`` levels."""
    n_spin = comb(n_sites, n_sites // 2)
    if device.n_electrons != n_sites:
        raise ValueError(f"the verdict is for {n_sites} carriers, got {device.n_electrons}")
    if len(device.energies_meV) < n_spin + 1:
        raise ValueError(f"need at least {n_spin + 1} levels, got {len(device.energies_meV)}")
    weight = device.one_band_weight[: n_spin + 1]
    low = np.flatnonzero(weight < min_weight)
    if low.size == 0:
        return OneBand(True, n_spin, -1, "")
    k = int(low[0])
    gap = device.energies_meV[k] - device.energies_meV[0]
    where = "a spin level" if k < n_spin else "the first charge excitation"
    return OneBand(
        False, n_spin, k,
        f"level {k} (S = {device.spin[k]:g}, {gap:.3f} meV above the ground state, "
        f"one-band weight {weight[k]:.2f}) is an orbital excitation where {where} should be",
    )


def match_levels(device: Levels, model: Levels, min_weight: float = DEFAULT_MIN_WEIGHT
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(device_k, model_k)`` of matched levels: in each spin sector the device's
    one-band levels (weight >= ``min_weight``), in order, against the model's lowest of that
    spin; sorted by the device's energy."""
    pairs: list[tuple[int, int]] = []
    for s in np.unique(device.spin):
        dev = np.flatnonzero((device.spin == s) & (device.one_band_weight >= min_weight))
        mod = np.flatnonzero(model.spin == s)
        pairs += list(zip(dev[: len(mod)].tolist(), mod[: len(dev)].tolist(), strict=True))
    pairs.sort()
    if not pairs:
        return np.zeros(0, int), np.zeros(0, int)
    d, m = np.array(pairs).T
    return d, m


@dataclass(frozen=True, eq=False)
class Effective:
    """The fitted effective model.

    Attributes
    ----------
    model
        The effective one-band model (``e``, ``t``, ``U``, ``V``, ``X``).
    corrections
        ``(a_0 ... a_{G-1}, b, c, d)``: the relative corrections of each ``t`` group
        (:func:`hopping_groups`), ``U``, ``V`` and ``X`` to the start.
    residual_meV
        Root-mean-square difference of the matched levels after the fit (meV).
    device_index, model_index
        The matched levels (:func:`match_levels`).
    """

    model: LatticeModel
    corrections: np.ndarray
    residual_meV: float
    device_index: np.ndarray
    model_index: np.ndarray


def hopping_groups(t_meV: np.ndarray) -> tuple[np.ndarray, int]:
    """``(N, N)`` index of each pair's ``t`` correction and the number of bonds: every bond
    (``|t|`` at least a tenth of the largest) its own correction, numbered first, the weaker
    pairs (an array's diagonals) one together; -1 where ``t = 0``."""
    a = np.abs(np.triu(np.asarray(t_meV, dtype=float), 1))
    groups = -np.ones(a.shape, dtype=int)
    if not a.any():
        return groups, 0
    strong = a >= 0.1 * a.max()
    n_bonds = int(strong.sum())
    groups[strong] = np.arange(n_bonds)
    groups[(a > 0) & ~strong] = n_bonds
    upper = np.triu(np.ones(a.shape, dtype=bool), 1)
    groups.T[upper] = groups[upper]
    return groups, n_bonds


def _corrected(start: LatticeModel, p: np.ndarray, groups: np.ndarray) -> LatticeModel:
    n_t = int(groups.max()) + 1
    scale = np.where(groups >= 0, 1 + p[np.maximum(groups, 0)], 1.0) if n_t else 1.0
    b, c, d = p[n_t:]
    h = np.diag(start.e_meV) + scale * start.t_meV
    return extended_hubbard(h, (1 + b) * start.U_meV, (1 + c) * start.V_meV,
                            (1 + d) * start.X_meV)


def fit_effective(device: Levels, start: LatticeModel,
                  min_weight: float = DEFAULT_MIN_WEIGHT) -> Effective:
    """Fit the effective model (module docstring) to ``device``'s one-band levels.

    The spin levels (the ``C(N, N // 2)`` lowest) enter as excitation energies relative to
    the device's spin band (at least :data:`SPIN_BAND_FLOOR_MEV`), every other level in meV:
    in meV alone the exchange splittings of a weakly coupled array would not count against
    the charge gap. ``residual_meV`` is the plain root-mean-square difference of the matched
    levels.

    Raises
    ------
    ValueError
        If no device level is a one-band level of the start model's spin sectors.
    FitError
        If the least-squares solver fails from every start.
    """
    n_e = device.n_electrons
    dev_k, _ = match_levels(device, start.levels(n_e), min_weight)
    if dev_k.size == 0:
        raise ValueError("no device level is a one-band level: nothing to fit")

    def difference(p: np.ndarray) -> np.ndarray:
        # Matched anew at each p: within a spin sector the sorted levels are continuous in p
        # and the device's matched set is the same, so the difference is too.
        levels = _corrected(start, p, groups).levels(n_e)
        d, m = match_levels(device, levels, min_weight)
        return levels.energies_meV[m] - device.energies_meV[d]

    n_spin = comb(start.n_sites, start.n_sites // 2)
    E = device.energies_meV
    band = max(float(E[min(n_spin, len(E)) - 1] - E[0]), SPIN_BAND_FLOOR_MEV)
    spin = (dev_k > 0) & (dev_k < n_spin)

    def residual(p: np.ndarray) -> np.ndarray:
        # The spin levels as excitations relative to their band, every other level in meV:
        # J weighs as much as the charge gap, whatever their ratio. The bonds' corrections
        # are held weakly to their mean: a symmetric array's levels fix their differences
        # only to second order, and unheld they drift apart within the fit's precision.
        diff = difference(p)
        ground = diff[dev_k == 0].sum()  # 0 when the ground level is no one-band level
        bonds = p[:n_bonds]
        return np.r_[np.where(spin, (diff - ground) / band, diff),
                     _HOLD * (bonds - bonds.mean())]

    fit = None
    groups, n_bonds = hopping_groups(start.t_meV)
    n_t = int(groups.max()) + 1
    for guess in _STARTS:
        # From the extended model first; correlation lowers U by 5-20 %, and a fit that
        # stalls on the way (near-degenerate levels change order) gets a second start there.
        trial = optimize.least_squares(residual, np.r_[np.zeros(n_t), guess], method="trf",
                                       x_scale=0.1, diff_step=1e-6, xtol=1e-12, ftol=1e-12,
                                       gtol=1e-12)
        # status -1: the solver failed; 0: its evaluations ran out, a fit still, whose miss
        # the certificate judges (a flat direction, such as t where J is tiny, runs it out).
        if trial.status < 0:
            continue
        if fit is None or trial.cost < fit.cost:
            fit = trial
        if np.max(np.abs(difference(fit.x))) < _GOOD_FIT_MEV:
            break
    if fit is None:
        raise FitError("the effective model's least-squares fit failed from every start")
    model = _corrected(start, fit.x, groups)
    dev_k, mod_k = match_levels(device, model.levels(n_e), min_weight)
    diff = difference(fit.x)
    return Effective(
        model=model,
        corrections=fit.x,
        residual_meV=float(np.sqrt(np.mean(diff**2))),
        device_index=dev_k,
        model_index=mod_k,
    )


def spin_miss(device: Levels, fit: Effective, model_levels: Levels, n_spin: int) -> float:
    """Root-mean-square error of the effective model's spin levels (the ``n_spin`` lowest:
    excitation energies above each spectrum's ground state), relative to the device's spin
    band (its level ``n_spin - 1`` above the ground state, at least
    :data:`SPIN_BAND_FLOOR_MEV`); the ground level, 0 in both, is left out. The fit's rms in
    meV is dominated by the charge levels, so it can stay small while the spin levels, the
    simulator's low-energy physics, are missed: this says so. NaN without a matched excited
    spin level."""
    d, m = fit.device_index, fit.model_index
    spin = (d > 0) & (d < n_spin)
    if not spin.any():
        return float("nan")
    dev = device.energies_meV[d[spin]] - device.energies_meV[0]
    mod = model_levels.energies_meV[m[spin]] - model_levels.energies_meV[0]
    band = max(float(device.energies_meV[n_spin - 1] - device.energies_meV[0]),
               SPIN_BAND_FLOOR_MEV)
    return float(np.sqrt(np.mean((mod - dev) ** 2)) / band)
