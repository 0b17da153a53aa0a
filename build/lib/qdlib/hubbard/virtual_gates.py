"""Virtual gates from the layout: equal on-site energies by plunger correction, and the
Jacobian of the Hubbard parameters in the gate voltages.

The carrier Hamiltonian is affine in the gate voltages, ``H(Z) = T + q (phi_0 + sum_g Z_g
phi_g)``, so the lever arms ``A_ig = d e_i / d Z_g = <w_i| q phi_g |w_i>`` follow from the unit
potentials and the dot orbitals without another solve (:func:`qdlib.hubbard.levels.onsite_levels`).

Equalising (:func:`equalise_plungers`). The detuning ``e_i - e_j`` changes by ~0.2 meV per mV
of plunger, so a target of 0.05 meV is a ridge a quarter of a millivolt wide in a 4 V box: a
sampler cannot find it. Inside each trial, Newton steps on the plungers (one a dot) solve

.. math::

    (1 - \\tfrac{1}{N} \\mathbf{1}\\mathbf{1}^T)\\,(e + A_P\\,\\delta) = 0, \\qquad
    \\mathbf{1}^T \\delta = 0,

i.e. all on-site energies equal to their mean, with the plungers' mean level kept: the sampler
keeps choosing barriers, pitch and one common plunger level. While a dot's s-orbital is
outside the ``N`` lowest states (projection weight below the model's threshold) the Wannier
``e_i`` are not the dots' levels, so those steps use each dot's fitted ``(0, 0)`` oscillator
orbital instead (``source="oscillator"``), and the last steps the Wannier ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from qdlib.hubbard.levels import OnSite
from qdlib.states.lcho import WellError

__all__ = ["EqualiseError", "Equalised", "equalise_plungers", "newton_step"]


class EqualiseError(WellError):
    """The plungers cannot make the on-site energies equal here (inside the voltage box, in
    the allowed steps), or the levels are equal but the ``N``-site model does not hold there:
    the point has no ``N``-site model with equal levels."""


@dataclass(frozen=True, eq=False)
class Equalised:
    """Result of :func:`equalise_plungers`.

    Attributes
    ----------
    voltages_V
        The tuned voltages with the plungers corrected (V).
    levels
        :class:`~qdlib.hubbard.levels.OnSite` (Wannier) at those voltages.
    detuning_meV
        ``max_ij |e_i - e_j|`` there (meV).
    steps
        Newton steps taken (0: already equal).
    """

    voltages_V: np.ndarray
    levels: OnSite
    detuning_meV: float
    steps: int


def newton_step(e_meV: np.ndarray, arms_meV_per_V: np.ndarray) -> np.ndarray:
    """Plunger shifts ``delta`` (V) that make ``e + A delta`` equal on every dot with
    ``sum(delta) = 0``; ``arms_meV_per_V`` is ``(N, N)``: dot ``i``, plunger ``j``."""
    e = np.asarray(e_meV, dtype=float)
    A = np.asarray(arms_meV_per_V, dtype=float)
    n = e.size
    centre = np.eye(n) - np.full((n, n), 1.0 / n)
    M = np.vstack([centre @ A, np.ones((1, n))])
    rhs = np.concatenate([-centre @ e, [0.0]])
    delta, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    return delta


def equalise_plungers(
    levels: Callable[[np.ndarray, str], OnSite],
    voltages_V: Sequence[float],
    plungers: Sequence[int],
    *,
    bounds_V: tuple[float, float],
    tol_meV: float,
    max_steps: int = 10,
) -> Equalised:
    """Newton on the plungers until ``max_ij |e_i - e_j| <= tol_meV``.

    Parameters
    ----------
    levels
        ``(tuned voltages, source) -> OnSite`` with the arms of the ``plungers`` only, in
        their order (:func:`qdlib.hubbard.levels.onsite_levels`; ``source`` ``"wannier"`` or
        ``"oscillator"``; the wannier one raises :class:`WellError` where the model does not
        hold, and the step then uses the oscillator levels).
    voltages_V
        Start: the tuned voltages the sampler chose (V).
    plungers
        Index in ``voltages_V`` of each dot's plunger, in dot order.
    bounds_V
        Box every voltage must stay in (V).
    tol_meV
        Detuning to reach (meV), > 0.
    max_steps
        Newton steps at most.

    Raises
    ------
    EqualiseError
        Not equal after ``max_steps`` steps, a step leaving the box, or equal oscillator
        levels where the Wannier model is invalid (no plunger step can help there).
    WellError
        The wells are missing at some step.
    """
    v = np.array(voltages_V, dtype=float)
    idx = np.asarray(plungers, dtype=int)
    low, high = bounds_V
    invalid: WellError | None = None
    for step in range(max_steps + 1):
        try:
            onsite = levels(v, "wannier")
        except WellError as err:
            if err.projection_weight is None:
                raise
            invalid = err
            onsite = levels(v, "oscillator")
        detuning = float(np.ptp(onsite.e_meV))
        if detuning <= tol_meV:
            if onsite.source == "wannier":
                return Equalised(voltages_V=v, levels=onsite, detuning_meV=detuning, steps=step)
            # Equal oscillator levels and still no valid model: no plunger step helps.
            raise EqualiseError(
                f"the dots' oscillator levels are equal within {tol_meV} meV, but the N-site "
                f"model does not hold there: {invalid}",
                projection_weight=invalid.projection_weight,
            )
        if step == max_steps:
            break
        v_new = v.copy()
        v_new[idx] += newton_step(onsite.e_meV, onsite.arms_meV_per_V)
        if np.any(v_new[idx] < low - 1e-12) or np.any(v_new[idx] > high + 1e-12):
            raise EqualiseError(
                f"equal on-site energies need plungers at {np.round(v_new[idx], 4).tolist()} V, "
                f"outside the box [{low}, {high}] V (detuning {detuning:.3g} meV)"
            )
        v = v_new
    raise EqualiseError(
        f"on-site energies not equal within {tol_meV} meV after {max_steps} plunger steps "
        f"(detuning {detuning:.3g} meV, {onsite.source} levels)"
    )
