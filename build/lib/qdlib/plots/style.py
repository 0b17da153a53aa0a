"""What every figure shares: colours, the matplotlib style, empty panels, PNG output."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import ParamSpec

import numpy as np
from matplotlib import colormaps, rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from qdlib.io import atomic_write

__all__ = [
    "save_png",
]


TARGET_COLOUR = "tab:red"


CHOSEN_COLOUR = "tab:green"


NEWTON_COLOUR = "tab:orange"


LEVEL_COLOUR = "tab:red"


# SVM maps: rejected purple, accepted yellow (the paper's convention).
REJECTED_COLOUR = "#440154"


ACCEPTED_COLOUR = "#fde725"


ROLE_COLOURMAPS = {
    "plunger": "Reds",
    "barrier": "Blues",
    "accumulation": "Greens",
    "screening": "Greys",
}


CATEGORIES = {
    "TN": "correctly rejected",
    "TP": "correctly accepted",
    "FP": "wrongly accepted",
    "FN": "wrongly rejected",
}


# Font sizes of every figure: panels are small, so titles and ticks a notch below the defaults.
_STYLE = {
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "figure.titlesize": 12,
}


_P = ParamSpec("_P")


def save_png(fig: Figure, path: str | os.PathLike, *, dpi: int = 150) -> Path:
    """Write ``fig`` as PNG atomically (temporary file in the same folder, then rename).

    Parent folders are created; an interrupted write never leaves a truncated PNG behind.
    """
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def styled(plot: Callable[_P, Figure]) -> Callable[_P, Figure]:
    """Build the figure under :data:`_STYLE` (text sizes are fixed when artists are made)."""

    @functools.wraps(plot)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> Figure:
        with rc_context(_STYLE):
            return plot(*args, **kwargs)

    return wrapper


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def image_extent(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """imshow extent of a node grid: each pixel centred on its node."""
    hx = (x[-1] - x[0]) / max(x.size - 1, 1) / 2
    hy = (y[-1] - y[0]) / max(y.size - 1, 1) / 2
    return (x[0] - hx, x[-1] + hx, y[0] - hy, y[-1] + hy)


def empty_panel(ax: Axes, message: str, *, blank: bool = False) -> None:
    """Say in the panel why it has no data; ``blank`` also drops the meaningless axes."""
    ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes,
            fontsize=10, color="0.35", wrap=True)
    if blank:
        ax.set_xticks([])
        ax.set_yticks([])


def gate_colours(roles: Sequence[str]) -> list[tuple[float, float, float, float]]:
    """One colour a gate: a shade of its role's colour map, distinct within the role."""
    out = []
    for k, role in enumerate(roles):
        same = [i for i, r in enumerate(roles) if r == role]
        shade = 0.45 + 0.4 * (same.index(k) / max(len(same) - 1, 1))
        out.append(colormaps[ROLE_COLOURMAPS.get(role, "Purples")](shade))
    return out


def format_voltages(voltages: Mapping[str, float]) -> str:
    return ", ".join(f"{g} {v:+.2f}" for g, v in voltages.items()) + " V"
