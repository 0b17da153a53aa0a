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
