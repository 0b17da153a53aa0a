"""Small helpers shared by the stage modules."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def attrs(units: str, long_name: str) -> dict[str, str]:
    """The ``units`` and ``long_name`` attributes every qdlib NetCDF variable carries."""
    return {"units": units, "long_name": long_name}


def read_only(a: ArrayLike) -> np.ndarray:
    """A float copy of ``a`` that cannot be written to (for frozen result dataclasses)."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def freeze_vectors(obj: object, names: tuple[str, ...]) -> None:
    """Set each field ``names`` of a frozen dataclass to a read-only 1D float array.

    Scalars become length-1 arrays; anything of higher rank is a ``ValueError``.
    """
    for name in names:
        a = read_only(np.atleast_1d(np.asarray(getattr(obj, name), dtype=float)))
        if a.ndim != 1:
            raise ValueError(f"{name} must be a scalar or 1D, got shape {a.shape}")
        object.__setattr__(obj, name, a)
