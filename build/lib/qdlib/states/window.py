"""The potential energy the Schrodinger problem sees: at a pitch, cut to the dots' window."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from qdlib.electrostatics.pitch import Units, at_pitch
from qdlib.electrostatics.potential import Voltages, potential_energy_meV
from qdlib.electrostatics.translation import TranslatedPotential, translate_pitch
from qdlib.material import Material
from qdlib.states.schrodinger import crop_window
from qdlib.states.sites import DEFAULT_MARGIN_NM

__all__ = [
    "potential_at_pitch",
]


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

    ``V = q (phi_0 + sum_g Z_g phi_g)``
    (:func:`qdlib.electrostatics.potential.potential_energy_meV`) on the
    full plane at the pitch, then cut to the window reaching ``margin_nm`` beyond the new
    centres (:func:`qdlib.states.schrodinger.crop_window`). The pitch is realised by the gates
    re-placed there when ``unit`` is a :class:`qdlib.electrostatics.pitch.PitchStack` (its splined
    solves and centres), else by translating the one geometry's potential
    (:func:`qdlib.electrostatics.translation.translate_pitch`); ``pitch_nm=None`` is the design as
    drawn.

    Parameters
    ----------
    unit
        Unit potentials: ``phi`` (gate, y, x) V/V and ``phi0`` (y, x) V at the 2DEG, or a
        design's stack of them (:class:`qdlib.electrostatics.pitch.PitchStack`).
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
        See :func:`qdlib.electrostatics.translation.translate_pitch`.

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
