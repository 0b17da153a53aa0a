"""How the results page writes numbers and tables: significant figures, percentages,
durations and Markdown tables."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "MISSING",
    "duration",
    "fmt",
    "markdown_table",
    "percent",
]


MISSING = "—"
"""What a cell shows for a value that is absent (None, NaN)."""


def is_missing(x: Any) -> bool:
    return x is None or (isinstance(x, float | np.floating) and not math.isfinite(float(x)))


def fmt(x: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant figures.

    Parameters
    ----------
    x
        A number (int, float, numpy scalar, bool) or None.
    digits
        Significant figures of a float.

    Returns
    -------
    str
        ``MISSING`` for None or NaN, ``yes``/``no`` for a bool, an int as is, a float in the
        ``g`` format (``-0.04002``, ``105``, ``5.143e-09``).
    """
    if is_missing(x):
        return MISSING
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    return f"{float(x):.{digits}g}"


def percent(x: Any, digits: int = 3, *, signed: bool = False) -> str:
    """A fraction as a percentage with ``digits`` significant figures.

    Parameters
    ----------
    x
        The fraction (``0.0123``) or None.
    digits
        Significant figures.
    signed
        Whether to print the sign of a positive value (relative errors).

    Returns
    -------
    str
        ``"1.23 %"`` (``"+1.23 %"`` when ``signed``; trailing zeros kept: ``"98.0 %"``),
        ``MISSING`` for None or NaN.
    """
    if is_missing(x):
        return MISSING
    sign = "+" if signed else ""
    # The alternate form keeps trailing zeros (98.0 %), a bare trailing point dropped (100 %).
    text = f"{100.0 * float(x):{sign}#.{digits}g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa.rstrip('.')}{e}{exponent} %"


def values_text(xs: Any, digits: int = 4, *, collapse: bool = False) -> str:
    """Comma-separated :func:`fmt` of a sequence (a scalar: itself); ``collapse``: one value
    when all are equal."""
    if xs is None:
        return MISSING
    if np.ndim(xs) == 0:
        return fmt(xs, digits)
    items = [None if is_missing(x) else x for x in np.ravel(np.asarray(xs, dtype=object))]
    if not items:
        return MISSING
    if collapse and all(x == items[0] for x in items):
        return fmt(items[0], digits)
    return ", ".join(fmt(x, digits) for x in items)


def duration(seconds: float) -> str:
    """A wall time: seconds below 2 min, minutes below 2 h, else hours (3 figures)."""
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


def markdown_table(columns: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table.

    Parameters
    ----------
    columns
        Header cells.
    rows
        Cells of each row, as text (``|`` is escaped).

    Returns
    -------
    str
        The table, one line per row, ending in a newline.
    """

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    out = [line(columns), "|" + "---|" * len(columns)]
    out += [line(row) for row in rows]
    return "\n".join(out) + "\n"
