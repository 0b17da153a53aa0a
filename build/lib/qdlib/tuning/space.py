"""The search space of a study: the tuned gates' voltage box and the pitch interval."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from numpy.typing import ArrayLike

__all__ = [
    "PITCH",
    "SearchSpace",
]

PITCH = "a"
"""Optuna parameter name of the dot pitch (nm); gate names must differ from it."""


@dataclass(frozen=True)
class SearchSpace:
    """Box of ``X = (window voltages, pitch)``.

    Attributes
    ----------
    gates
        Names of the optimised gates, in the order of the voltage vector.
    low_V, high_V
        Voltage bounds per gate (V), ``low < high``.
    pitch_nm
        Pitch bounds ``(low, high)`` (nm), ``0 < low <= high``. ``low == high`` fixes the
        pitch (:attr:`fixed_pitch`): it is then no parameter of the study, for a design whose
        pitch cannot vary or a study at the pitch as drawn.
    """

    gates: tuple[str, ...]
    low_V: tuple[float, ...]
    high_V: tuple[float, ...]
    pitch_nm: tuple[float, float]

    def __post_init__(self) -> None:
        gates = tuple(str(g) for g in self.gates)
        low = tuple(float(v) for v in self.low_V)
        high = tuple(float(v) for v in self.high_V)
        pitch = tuple(float(v) for v in self.pitch_nm)
        if not gates or len(set(gates)) != len(gates) or PITCH in gates:
            raise ValueError(f"gates must be non-empty, unique and not {PITCH!r}, got {gates}")
        if not len(low) == len(high) == len(gates):
            raise ValueError(
                f"{len(gates)} gates but {len(low)} low and {len(high)} high voltage bounds"
            )
        for g, lo, hi in zip(gates, low, high, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"gate {g}: voltage bounds need finite low < high, got {lo, hi}")
        if len(pitch) != 2 or not (0 < pitch[0] <= pitch[1] < math.inf):
            raise ValueError(
                f"pitch_nm must be (low, high) with 0 < low <= high (low = high: fixed), got "
                f"{pitch}"
            )
        object.__setattr__(self, "gates", gates)
        object.__setattr__(self, "low_V", low)
        object.__setattr__(self, "high_V", high)
        object.__setattr__(self, "pitch_nm", pitch)

    @classmethod
    def box(
        cls,
        gates: Sequence[str],
        *,
        voltage_bounds_V: ArrayLike = (-2.0, 2.0),
        pitch_bounds_nm: ArrayLike,
    ) -> SearchSpace:
        """Space from ``(low, high)`` for every gate, or ``(n_gates, 2)`` bounds, in V."""
        b = np.asarray(voltage_bounds_V, dtype=float)
        if b.shape == (2,):
            b = np.broadcast_to(b, (len(gates), 2))
        if b.shape != (len(gates), 2):
            raise ValueError(
                f"voltage_bounds_V must have shape (2,) or ({len(gates)}, 2), got {b.shape}"
            )
        return cls(tuple(gates), tuple(b[:, 0]), tuple(b[:, 1]), tuple(np.ravel(pitch_bounds_nm)))

    @property
    def fixed_pitch(self) -> bool:
        """The pitch is fixed (``low == high``) and no parameter."""
        return self.pitch_nm[0] == self.pitch_nm[1]

    @property
    def names(self) -> tuple[str, ...]:
        """Optuna parameter names: the gates, then :data:`PITCH` unless it is fixed."""
        return self.gates if self.fixed_pitch else (*self.gates, PITCH)

    @property
    def low(self) -> np.ndarray:
        """Lower bounds of all parameters, in the order of :attr:`names` (V..., nm)."""
        return np.array([*self.low_V, *self.pitch_nm[:1 - self.fixed_pitch]])

    @property
    def high(self) -> np.ndarray:
        """Upper bounds of all parameters, in the order of :attr:`names` (V..., nm)."""
        return np.array([*self.high_V, *self.pitch_nm[1:2 - self.fixed_pitch]])

    def split(self, x: ArrayLike) -> tuple[np.ndarray, float]:
        """``(voltages_V, pitch_nm)`` of a parameter vector in the order of :attr:`names`."""
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.names),):
            raise ValueError(f"expected {len(self.names)} parameters, got shape {x.shape}")
        if self.fixed_pitch:
            return x, self.pitch_nm[0]
        return x[:-1], float(x[-1])

    def params(self, point: Mapping[str, float]) -> dict[str, float]:
        """A point ``{gate: V, "a": pitch}`` as the study's parameters (the pitch dropped when
        fixed, once checked); a point outside the space is a ``ValueError``."""
        if set(point) - {PITCH} != set(self.gates) or (
            PITCH not in point and not self.fixed_pitch
        ):
            raise ValueError(
                f"a point has keys {sorted(point)}, the space {list(self.names)}"
            )
        self.check([point[g] for g in self.gates], point.get(PITCH, self.pitch_nm[0]))
        return {name: float(point[name]) for name in self.names}

    def suggest(self, trial: optuna.Trial) -> tuple[np.ndarray, float]:
        """Ask ``trial`` for ``X``: ``(voltages_V, pitch_nm)``."""
        voltages = np.array(
            [
                trial.suggest_float(g, lo, hi)
                for g, lo, hi in zip(self.gates, self.low_V, self.high_V, strict=True)
            ]
        )
        if self.fixed_pitch:
            return voltages, self.pitch_nm[0]
        return voltages, trial.suggest_float(PITCH, *self.pitch_nm)

    def check(self, voltages_V: ArrayLike, pitch_nm: float) -> tuple[np.ndarray, float]:
        """``(voltages_V, pitch_nm)`` as arrays, or a ``ValueError`` naming what lies outside."""
        v = np.asarray(voltages_V, dtype=float)
        if v.shape != (len(self.gates),):
            raise ValueError(f"expected {len(self.gates)} voltages, got shape {v.shape}")
        outside = [
            f"{g} = {x!r} V not in [{lo}, {hi}]"
            for g, x, lo, hi in zip(self.gates, v.tolist(), self.low_V, self.high_V, strict=True)
            if not lo <= x <= hi
        ]
        if not self.pitch_nm[0] <= pitch_nm <= self.pitch_nm[1]:
            outside.append(f"{PITCH} = {pitch_nm!r} nm not in {list(self.pitch_nm)}")
        if outside:
            raise ValueError("outside the search space: " + "; ".join(outside))
        return v, float(pitch_nm)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form, stored with a study."""
        return {
            "gates": list(self.gates),
            "low_V": list(self.low_V),
            "high_V": list(self.high_V),
            "pitch_nm": list(self.pitch_nm),
        }
