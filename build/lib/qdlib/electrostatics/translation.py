"""Dot pitch by translation: realise pitch ``a`` from the potential of the nominal geometry.

Paper section III (``docs/design.md``, "Hubbard parameters"): rather than re-solving Poisson for
every pitch, the single-dot parts of the nominal potential are moved apart or together. With dot
centres ``c_1 < ... < c_N`` along ``x`` (nominal pitches ``a_k = c_{k+1} - c_k``) and new
pitches ``a'_k``:

1. the plane is split at the nominal midpoints ``m_k = (c_k + c_{k+1}) / 2`` into strips, one
   a dot (the outer ones reach the window edges);
2. strip ``j`` moves rigidly with its dot, ``d_j = c'_j - c_j``; the new centres keep the
   nominal centroid, ``mean c' = mean c`` (so a symmetric pair sits at ``+-a'/2`` like the
   exact model design at pitch ``a'``);
3. the strips are joined at the new midpoints ``m'_k``:

   .. math::

       V'(x, y) = V\\big(\\mathrm{clip}(x - d_j,\\; m_{j-1},\\; m_j),\\, y\\big),
       \\qquad m'_{j-1} \\le x < m'_j .

   For ``a'_k < a_k`` the strips overlap and the join cuts the barrier top away (the paper's
   kink, at ``c_k + a'_k/2`` of the left strip and ``c_{k+1} - a'_k/2`` of the right); for
   ``a'_k > a_k`` the clip holds the barrier-top column ``V(m_k, y)`` across the widened gap.

Joins between nodes. Where the strips do not meet continuously, ``V'`` jumps at ``m'_k`` by
``Delta_k = V_{k+1}(m'_k) - V_k(m'_k)``. The node whose cell ``[x - h/2, x + h/2)`` holds
``m'_k`` takes the strips in proportion to the cell's share on either side,
``V_k + s Delta_k`` with ``s`` the share right of the join. So a join on a node takes the mean
of the two strips (a mirror-symmetric input stays mirror-symmetric whichever side the node
would fall to), and a node's value is continuous in ``a'`` as the join crosses it (a point
sample of the jump would switch strips there). Where the strips meet continuously,
``Delta_k = 0`` and nothing changes.

Continuity. For ``a' >= a`` the result is continuous (the hold equals both strip edges). A cut
joins ``V(c_k + a'/2, y)`` to ``V(c_{k+1} - a'/2, y)``: equal for a mirror-symmetric barrier,
otherwise a step no larger than the variation of ``V`` over the removed section. Beyond the
window edge the outer strips hold the edge column (the edges are far from the dots and
``psi = 0`` there anyway).

Sub-grid shifts. The output stays on the input grid; ``V`` is sampled at ``x - d_j`` by a
not-a-knot cubic spline along ``x`` (O(h^4) interpolation error, C2 in the shift). Restricting
pitches to whole grid steps would make ``t(a)`` a staircase, and linear interpolation would put
a kink in ``t(a)`` at every grid step, both bad for a Gaussian-process surrogate. Samples that
fall on a node (zero or whole-step shifts) copy the node value, so ``a' = a`` returns the
nominal potential bit for bit.

Translation is linear in ``V`` (interpolation, clipping and selection all are), so the
translated potential of ``V(Z) = q (phi_0 + sum_g Z_g phi_g)`` is the same superposition of
the translated unit potentials.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from qdlib.electrostatics.potential import grid_spacing_nm

__all__ = ["TranslatedPotential", "new_centres_x", "pitches", "sample_columns", "translate_pitch"]

# A sample within this fraction of h of a node takes the node value: keeps zero and whole-step
# shifts exact although x - d is rounded.
_ON_NODE_RTOL = 1e-9


class TranslatedPotential(NamedTuple):
    """Potential at the new pitch and the dot centres that go with it.

    Attributes
    ----------
    potential
        ``V'`` (meV), dims ``("y", "x")``, on the input grid with the input attributes.
    centres_nm
        ``(N, 2)`` new centres ``(x, y)`` (nm); ``y`` is unchanged.
    """

    potential: xr.DataArray
    centres_nm: np.ndarray


def translate_pitch(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    pitch_nm: float | Sequence[float],
    *,
    min_pitch_fraction: float = 0.5,
) -> TranslatedPotential:
    """Realise dot pitch ``pitch_nm`` by translating the single-dot strips of ``potential``.

    See the module docstring for the construction.

    Parameters
    ----------
    potential
        Nominal potential energy ``V`` (meV), dims ``("y", "x")``, uniform square grid (nm).
    centres_nm
        ``(N, 2)`` nominal dot centres ``(x, y)`` (nm), ``N >= 2``, strictly increasing in
        ``x``: the chain runs along ``x``.
    pitch_nm
        New pitch ``a'`` (nm): one value for every bond, or ``N - 1`` values, bond ``k``
        joining dots ``k`` and ``k + 1``.
    min_pitch_fraction
        Smallest allowed ``a'_k / a_k``, in ``(0, 1]``. Below half the nominal pitch the cut
        reaches into the wells themselves (for the model design it would cut through the
        plunger footprints), which is no longer a translation of intact dots.

    Returns
    -------
    TranslatedPotential
        ``V'`` on the same grid and the new centres.

    Raises
    ------
    ValueError
        Malformed potential or centres; a pitch that is not finite, not > 0, or below
        ``min_pitch_fraction`` of its nominal pitch; the wrong number of pitches; a new
        centre outside the window.
    """
    h = grid_spacing_nm(potential)
    V = potential.transpose("y", "x")
    x = np.asarray(V.coords["x"].values, dtype=float)
    centres = np.asarray(centres_nm, dtype=float)
    if centres.ndim != 2 or centres.shape[1] != 2 or centres.shape[0] < 2:
        raise ValueError(f"centres_nm must have shape (N, 2) with N >= 2, got {centres.shape}")
    if not np.all(np.isfinite(centres)):
        raise ValueError(f"centres_nm must be finite, got {centres.tolist()}")
    nominal = np.diff(centres[:, 0])
    if not np.all(nominal > 0):
        raise ValueError(
            f"centres_nm must be strictly increasing in x (the chain axis), got x = "
            f"{centres[:, 0].tolist()}"
        )
    if not 0 < min_pitch_fraction <= 1:
        raise ValueError(f"min_pitch_fraction must be in (0, 1], got {min_pitch_fraction!r}")
    pitch = pitches(pitch_nm, nominal.size)
    too_small = pitch < min_pitch_fraction * nominal
    if np.any(too_small):
        k = int(np.argmax(too_small))
        raise ValueError(
            f"pitch {pitch[k]} nm of bond {k} is below {min_pitch_fraction} x its nominal "
            f"{nominal[k]} nm: the strips would overlap into the wells"
        )

    new_x = new_centres_x(centres[:, 0], pitch)
    outside = (new_x < x[0]) | (new_x > x[-1])
    if np.any(outside):
        raise ValueError(
            f"new dot centres x = {new_x[outside].tolist()} nm lie outside the window "
            f"[{x[0]}, {x[-1]}] nm"
        )
    shift = new_x - centres[:, 0]
    mid = 0.5 * (centres[1:, 0] + centres[:-1, 0])
    new_mid = 0.5 * (new_x[1:] + new_x[:-1])

    lower = np.concatenate([[-np.inf], mid])
    upper = np.concatenate([mid, [np.inf]])

    def source(at: np.ndarray, strip: np.ndarray) -> np.ndarray:
        return np.clip(np.clip(at - shift[strip], lower[strip], upper[strip]), x[0], x[-1])

    strip = np.searchsorted(new_mid, x, side="right")
    k = np.arange(new_mid.size)
    at = np.concatenate([source(x, strip), source(new_mid, k), source(new_mid, k + 1)])
    samples = _sample_columns(V.values, x, at, h)
    out = np.ascontiguousarray(samples[:, : x.size])
    # Each join's jump, spread over the cell that holds it (see the module docstring).
    jump = samples[:, x.size + k.size :] - samples[:, x.size : x.size + k.size]
    jump[:, pitch >= nominal] = 0.0  # held gap: the strips meet by construction (not by round-off)
    node = np.clip(np.rint((new_mid - x[0]) / h).astype(int), 0, x.size - 1)
    right_share = np.clip((x[node] + h / 2 - new_mid) / h, 0.0, 1.0)
    out[:, node] += (right_share - (strip[node] > k)) * jump
    return TranslatedPotential(
        potential=V.copy(data=out),
        centres_nm=np.column_stack([new_x, centres[:, 1]]),
    )


def new_centres_x(centres_x_nm: np.ndarray, pitch_nm: np.ndarray) -> np.ndarray:
    """Dot centres ``x`` (nm) at the bond pitches ``pitch_nm``, keeping the centroid."""
    new_x = np.concatenate([[0.0], np.cumsum(pitch_nm)])
    return new_x + (np.mean(centres_x_nm) - new_x.mean())


def sample_columns(V: np.ndarray, x: np.ndarray, source: np.ndarray) -> np.ndarray:
    """``V(source_j, y)`` for every column ``j`` of ``V`` (``(ny, nx)`` on the uniform ``x``),
    ``source`` clipped into the window: node copies where possible, else the not-a-knot cubic
    spline along ``x``."""
    h = float(x[1] - x[0])
    return _sample_columns(V, x, np.clip(source, x[0], x[-1]), h)


def pitches(pitch_nm: float | Sequence[float], n_bonds: int) -> np.ndarray:
    """One pitch a bond (nm): ``pitch_nm`` broadcast to ``n_bonds``; refuses the wrong count
    and pitches that are not finite and > 0."""
    p = np.asarray(pitch_nm, dtype=float)
    if p.ndim == 0:
        p = np.full(n_bonds, float(p))
    if p.shape != (n_bonds,):
        raise ValueError(f"need one pitch or {n_bonds} (one a bond), got shape {p.shape}")
    if not np.all(np.isfinite(p) & (p > 0)):
        raise ValueError(f"pitches must be finite and > 0 nm, got {p.tolist()}")
    return p


def _sample_columns(V: np.ndarray, x: np.ndarray, source: np.ndarray, h: float) -> np.ndarray:
    """``V(source_j, y)`` for every column ``j``: node copies where possible, else a spline."""
    node = np.clip(np.rint((source - x[0]) / h).astype(int), 0, x.size - 1)
    on_node = np.abs(source - x[node]) <= _ON_NODE_RTOL * h
    out = V[:, node]
    if not np.all(on_node):
        spline = CubicSpline(x, V, axis=1)
        out[:, ~on_node] = spline(source[~on_node])
    return out
