"""Dot pitch by re-placed gates: unit potentials solved at a few pitches, splined in between.

A model design re-drawn at pitch ``a`` (its gates re-placed,
:func:`qdlib.layouts.shapes.model_design`) is solved by Poisson at the knots ``a_1 < ... <
a_K`` that span the BO's pitch box (:meth:`qdlib.layouts.pitches.PitchPlan.knots`). Between
them every node's unit potential is a not-a-knot cubic spline in ``a``:

.. math::

    \\phi_g(x, y; a) = S_{g, x, y}(a), \\qquad S(a_k) = \\phi_g(x, y; a_k),

C2 in ``a`` (the GP's surrogate of the loss is smooth in ``a``, and the Newton step's finite
differences in ``(voltages, a)`` meet no kink), exact at the knots, with an error that falls as
the fourth power of the knot spacing where the solves are smooth in ``a`` (with 4 or more
knots; 3 give the parabola, 2 the line; ``docs/design.md``, "Pitch by re-placed gates"). The
dot centres are
splined the same way (a model design's are linear in ``a``, which the spline reproduces).

Unlike translation (:mod:`qdlib.electrostatics.translation`), the barrier between the dots is the
one of gates
actually at that pitch. There is one pitch for all bonds: a stack cannot give a chain a pitch
per bond.

Translation is linear in the potential and so is the spline: the potential of ``V(Z) =
q (phi_0 + sum_g Z_g phi_g)`` at ``a`` is the same superposition of the splined unit potentials.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from qdlib.electrostatics.translation import new_centres_x, pitches, sample_columns

__all__ = [
    "MovedGates",
    "PitchStack",
    "Units",
    "at_pitch",
    "gate_names",
    "read_units",
    "realisation",
]

_FIELDS = ("phi", "phi0")
# A pitch within this many nm of a knot takes the knot's solve itself (bit for bit).
_ON_KNOT_NM = 1e-9
_CACHE_SIZE = 8


@dataclass(frozen=True, eq=False)
class PitchStack:
    """Unit potentials of one design solved with its gates re-placed at several pitches.

    Attributes
    ----------
    units
        ``phi`` (pitch, gate, y, x) V/V and ``phi0`` (pitch, y, x) V at the 2DEG, and
        ``dot_centre_nm`` (pitch, dot, xy): every knot on the same lateral grid, pitches
        increasing (:meth:`from_solves` builds it).
    """

    units: xr.Dataset
    method: ClassVar[str] = "replaced"
    """How it realises a pitch (:func:`realisation`)."""
    _splines: dict[str, CubicSpline] = field(init=False, repr=False)
    _cache: dict[float, tuple[xr.Dataset, np.ndarray]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if "nominal_pitch_nm" not in self.units.attrs:
            raise ValueError("a stack needs the attribute nominal_pitch_nm (the design's own)")
        a = self.pitches_nm
        if a.size < 2 or not np.all(np.diff(a) > 0):
            raise ValueError(f"a stack needs >= 2 increasing pitches, got {a.tolist()}")
        missing = [v for v in (*_FIELDS, "dot_centre_nm") if v not in self.units]
        if missing:
            raise ValueError(f"a stack needs the variables {missing}")
        # Not-a-knot needs 4 knots; with 3 scipy fits the parabola, with 2 the line.
        splines = {
            name: CubicSpline(a, self.units[name].transpose("pitch", ...).values, axis=0)
            for name in (*_FIELDS, "dot_centre_nm")
        }
        object.__setattr__(self, "_splines", splines)
        object.__setattr__(self, "_cache", {})

    @classmethod
    def from_solves(
        cls,
        pitches_nm: ArrayLike,
        units: Sequence[xr.Dataset],
        centres_nm: Sequence[ArrayLike],
        *,
        nominal_pitch_nm: float,
    ) -> PitchStack:
        """Stack the unit potentials (``phi``, ``phi0`` of
        :func:`qdlib.electrostatics.unit_potentials.unit_potentials`)
        and dot centres ``(N, 2)`` solved at each pitch (nm), in any order; the design's own
        pitch is ``nominal_pitch_nm`` (what ``pitch_nm=None`` means, see :func:`at_pitch`).

        Raises ``ValueError`` where the solves do not share gates and lateral grid.
        """
        a = np.asarray(pitches_nm, dtype=float)
        if a.ndim != 1 or len(units) != a.size or len(centres_nm) != a.size:
            raise ValueError("need one unit-potential set and one centre array a pitch")
        first = units[0]
        for pitch, unit in zip(a, units, strict=True):
            for coord in ("gate", "y", "x"):
                if not np.array_equal(unit[coord].values, first[coord].values):
                    raise ValueError(
                        f"the solve at {pitch:g} nm has other {coord!r} than at {a[0]:g} nm: "
                        "a stack's solves share gates and grid"
                    )
        order = np.argsort(a)
        ds = xr.Dataset(
            {
                "phi": xr.concat([units[i]["phi"].transpose("gate", "y", "x") for i in order],
                                 dim="pitch"),
                "phi0": xr.concat([units[i]["phi0"].transpose("y", "x") for i in order],
                                  dim="pitch"),
                "dot_centre_nm": (
                    ("pitch", "dot", "xy"),
                    np.stack([np.asarray(centres_nm[i], dtype=float) for i in order]),
                    {"units": "nm", "long_name": "dot centre at the pitch"},
                ),
            },
            coords={
                "pitch": ("pitch", a[order], {"units": "nm", "long_name": "solved dot pitch"}),
                "dot": ("dot", np.arange(len(centres_nm[0])), {"units": "1", "long_name": "dot"}),
                "xy": ("xy", ["x", "y"], {"units": "1", "long_name": "centre coordinate"}),
            },
        )
        ds["phi"].attrs = dict(first["phi"].attrs)
        ds["phi0"].attrs = dict(first["phi0"].attrs)
        # How the knots were solved (each knot's own patch extent is in its own file).
        solver = {k: v for k, v in first.attrs.items()
                  if k == "poisson_spacing_nm"
                  or (k.startswith("richardson") and not k.startswith("richardson_patch"))}
        ds.attrs = {
            "pitch_method": "replaced",
            "long_name": "unit potentials with the gates re-placed at each pitch",
            "nominal_pitch_nm": float(nominal_pitch_nm),
            **solver,
        }
        return cls(ds)

    @classmethod
    def read(cls, path: str | os.PathLike) -> PitchStack:
        """The stack of ``unit_potentials_vs_pitch.nc`` (rule ``pitch_stack``)."""
        from qdlib import io

        return cls(io.load(path))

    @property
    def pitches_nm(self) -> np.ndarray:
        """The solved pitches (nm), increasing."""
        return np.asarray(self.units["pitch"].values, dtype=float)

    @property
    def nominal_pitch_nm(self) -> float:
        """The design's own pitch (nm)."""
        return float(self.units.attrs["nominal_pitch_nm"])

    @property
    def bounds_nm(self) -> tuple[float, float]:
        """The pitches it covers (nm): there is no extrapolation."""
        return float(self.pitches_nm[0]), float(self.pitches_nm[-1])

    def at(self, pitch_nm: float) -> tuple[xr.Dataset, np.ndarray]:
        """Unit potentials (``phi`` (gate, y, x), ``phi0`` (y, x)) and the ``(N, 2)`` dot
        centres at ``pitch_nm``: the knot's own solve on a knot, else the spline.

        Raises ``ValueError`` for a pitch outside :attr:`bounds_nm` or one per bond.
        """
        a = np.asarray(pitch_nm, dtype=float)
        if a.ndim != 0:
            if a.size > 1 and np.ptp(a) > 0:
                raise ValueError(
                    f"pitches {a.tolist()} nm differ between bonds: gates re-placed at one "
                    "pitch give every bond the same (use bo.pitch_method: translation)"
                )
            a = a.ravel()[0]
        a = float(a)
        low, high = self.bounds_nm
        if not low - _ON_KNOT_NM <= a <= high + _ON_KNOT_NM:
            raise ValueError(
                f"pitch {a} nm lies outside the solved pitches [{low}, {high}] nm"
            )
        hit = self._cache.get(a)
        if hit is not None:
            return hit
        k = int(np.argmin(np.abs(self.pitches_nm - a)))
        if abs(self.pitches_nm[k] - a) <= _ON_KNOT_NM:
            knot = self.units.isel(pitch=k)
            values = {name: knot[name].values for name in (*_FIELDS, "dot_centre_nm")}
        else:
            values = {name: spline(a) for name, spline in self._splines.items()}
        coords = {name: self.units[name] for name in ("gate", "y", "x")}
        unit = xr.Dataset(
            {
                "phi": (("gate", "y", "x"), values["phi"], self.units["phi"].attrs),
                "phi0": (("y", "x"), values["phi0"], self.units["phi0"].attrs),
            },
            coords=coords,
            attrs={"pitch_nm": a, "pitch_method": "replaced"},
        )
        out = (unit, np.asarray(values["dot_centre_nm"], dtype=float))
        if len(self._cache) >= _CACHE_SIZE:
            self._cache.pop(next(iter(self._cache)))
        self._cache[a] = out
        return out

    @property
    def gates(self) -> list[str]:
        """The gate names, in the unit potentials' order."""
        return [str(g) for g in self.units["gate"].values]


@dataclass(frozen=True, eq=False)
class MovedGates:
    """Pitch by moving every gate's own unit potential with the gate (a model chain).

    One solve, many pitches, one a bond: gate ``g`` moved by ``d_g`` along the chain,

    .. math::

        \\phi'_g(x, y) = \\phi_g(x - d_g, y),

    with plunger ``P_j`` moving with dot ``j`` (the new centres keep the centroid, as in
    :func:`qdlib.electrostatics.translation.translate_pitch`), an inner barrier ``B_k`` staying
    midway
    between dots ``k - 1`` and ``k``, and the outer barriers half their bond's pitch beyond the
    outer dots, as :func:`qdlib.layouts.shapes.model_design` draws them. It neglects how the other
    gates' metal, moved too, screens each gate differently; ``hubbard_validation.nc``
    measures that against the design re-solved at the pitch.

    Attributes
    ----------
    unit
        Unit potentials of the model chain ``B0 P0 ... B{N}`` at its nominal pitch.
    centres_nm
        ``(N, 2)`` its nominal dot centres, increasing in ``x``.
    """

    method: ClassVar[str] = "moved"
    """How it realises a pitch (:func:`realisation`)."""
    unit: xr.Dataset
    centres_nm: np.ndarray

    def __post_init__(self) -> None:
        names = [str(g) for g in self.unit["gate"].values]
        n = len(np.asarray(self.centres_nm).reshape(-1, 2))
        expected = [f"{role}{k}" for k in range(n + 1) for role in ("B", "P")][:-1]
        if names != expected:
            raise ValueError(f"moved gates need the model chain's gates {expected}, got {names}")

    @property
    def gates(self) -> list[str]:
        """The gate names, in the unit potentials' order."""
        return [str(g) for g in self.unit["gate"].values]

    def shifts_nm(self, pitch_nm: float | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``(d_g per gate, new centres (N, 2))`` for one pitch or one a bond (nm)."""
        centres = np.asarray(self.centres_nm, dtype=float)
        x = centres[:, 0]
        a = pitches(pitch_nm, len(x) - 1)
        new_x = new_centres_x(x, a)
        old_bars = np.concatenate([[x[0] - (x[1] - x[0]) / 2], (x[1:] + x[:-1]) / 2,
                                   [x[-1] + (x[-1] - x[-2]) / 2]])
        new_bars = np.concatenate([[new_x[0] - a[0] / 2], (new_x[1:] + new_x[:-1]) / 2,
                                   [new_x[-1] + a[-1] / 2]])
        shift = np.empty(2 * len(x) + 1)
        shift[0::2], shift[1::2] = new_bars - old_bars, new_x - x
        return shift, np.column_stack([new_x, centres[:, 1]])

    def at(self, pitch_nm: float | Sequence[float]) -> tuple[xr.Dataset, np.ndarray]:
        """Unit potentials (``phi``, ``phi0``) with every gate moved, and the new centres."""
        shift, centres = self.shifts_nm(pitch_nm)
        phi = self.unit["phi"].transpose("gate", "y", "x")
        x = np.asarray(phi["x"].values, dtype=float)
        moved = np.stack([
            sample_columns(phi.values[g], x, x - d) if d != 0 else phi.values[g]
            for g, d in enumerate(shift)
        ])
        unit = xr.Dataset(
            {"phi": (("gate", "y", "x"), moved, phi.attrs), "phi0": self.unit["phi0"]},
            coords={name: self.unit[name] for name in ("gate", "y", "x")},
            attrs={"pitch_method": "moved"},
        )
        return unit, centres


Units = xr.Dataset | PitchStack | MovedGates
"""Unit potentials of one geometry (pitch by translation), a design's stack (re-placed), or
one geometry whose gates move with the pitch."""


def gate_names(unit: Units) -> list[str]:
    """The gates of unit potentials, a stack or moved gates, in order."""
    return [str(g) for g in unit["gate"].values] if isinstance(unit, xr.Dataset) else unit.gates


def at_pitch(
    unit: Units, centres_nm: ArrayLike, pitch_nm: float | Sequence[float] | None
) -> tuple[xr.Dataset, np.ndarray, float | Sequence[float] | None]:
    """``(unit potentials, dot centres, pitch left to translate)`` for a pitch.

    A stack gives its potentials and centres at ``pitch_nm`` (its nominal pitch for
    ``None``), the first ``len(centres_nm)`` centres, and nothing left to translate; moved
    gates the same (``None``: as drawn); unit
    potentials of one geometry come back as they are, with ``centres_nm`` and ``pitch_nm``
    for :func:`qdlib.electrostatics.translation.translate_pitch`.
    """
    centres = np.asarray(centres_nm, dtype=float)
    if isinstance(unit, xr.Dataset):
        return unit, centres, pitch_nm
    if isinstance(unit, MovedGates):
        if pitch_nm is None:
            return unit.unit, centres, None
        ds, at = unit.at(pitch_nm)
        return ds, at[: len(centres)], None
    ds, at = unit.at(unit.nominal_pitch_nm if pitch_nm is None else pitch_nm)
    return ds, at[: len(centres)], None


def read_units(unit: str | os.PathLike, stack: str | os.PathLike | None = None) -> Units:
    """A design's pitch stack where it has one (``stack``), else its unit potentials
    (``unit_potentials.nc``: pitch by translation)."""
    from qdlib import io

    return io.load(unit) if stack is None else PitchStack.read(stack)


PITCH_REALISATION = {
    "translation": "translation of the nominal potential (qdlib.electrostatics.translation)",
    "replaced": (
        "gates re-placed at the pitch: Poisson solves splined in the pitch "
        "(qdlib.electrostatics.pitch)"
    ),
    "moved": (
        "each gate's unit potential moved with the gate (qdlib.electrostatics.pitch.MovedGates)"
    ),
}


def realisation(unit: Units) -> str:
    """How ``unit`` realises a pitch: its ``method`` (``"replaced"`` for a
    :class:`PitchStack`, ``"moved"`` for :class:`MovedGates`), ``"translation"`` for the unit
    potentials of one geometry; the key of :data:`PITCH_REALISATION`."""
    return "translation" if isinstance(unit, xr.Dataset) else unit.method
