"""The many-body level diagram of each pick: the device's levels beside the card's, the
extended and the effective one-band model's (a card's ``many_body`` block,
:mod:`qdlib.tuning.many_body_card`).

Each column is a spectrum, each level a bar coloured by its spin ``S``, at its energy above the
spectrum's ground state on a symmetric-log axis, linear up to the top of the device's spin
levels, so the exchange splittings of the spin levels and the charge gap are both readable.
Device levels that are not one-band levels (orbital excitations) are drawn dashed. The title
gives the charge gaps and whether a one-band model holds.
"""

from __future__ import annotations

from collections.abc import Mapping
from math import comb
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from qdlib.plots.style import empty_panel, new_figure, styled

__all__ = ["level_diagram", "manybody_figure"]

_COLUMNS = (("device", "device (CI)"), ("card", "card's\nHubbard"),
            ("extended", "extended\n(Wannier)"), ("effective", "effective\n(fitted)"))
_SPIN_COLOURS = {0.0: "tab:blue", 0.5: "tab:blue", 1.0: "tab:red", 1.5: "tab:red",
                 2.0: "tab:green", 2.5: "tab:green"}
# The linear part of the axis never shrinks below this (meV): exchange splittings smaller
# than it are degenerate for any experiment.
_LINEAR_AT_LEAST_MEV = 1e-6


def _spectrum(block: Mapping[str, Any], key: str) -> tuple[np.ndarray, np.ndarray]:
    part = block if key == "device" else block[key]
    return np.asarray(part["levels_meV"], dtype=float), np.asarray(part["spin"], dtype=float)


def level_diagram(ax: Axes, block: Mapping[str, Any] | None, title: str) -> None:
    """One pick's levels (module docstring) on ``ax``; an empty panel without a block."""
    if block is None:
        empty_panel(ax, f"{title}\nno many-body certificate", blank=True)
        return
    n = int(block["n_electrons"])
    linear = max(float(block["levels_meV"][comb(n, n // 2) - 1]), _LINEAR_AT_LEAST_MEV)
    top = 1.6 * float(np.nanmax(block["levels_meV"]))
    weights = np.asarray(block["one_band_weight"], dtype=float)
    floor = float(block.get("min_one_band_weight", 0.5))
    for col, (key, _) in enumerate(_COLUMNS):
        levels, spin = _spectrum(block, key)
        for k, (e, s) in enumerate(zip(levels, spin, strict=True)):
            if e > top:
                break
            orbital = key == "device" and weights[k] < floor
            ax.hlines(e, col - 0.35, col + 0.35, colors=_SPIN_COLOURS.get(float(s), "k"),
                      linestyles="--" if orbital else "-", linewidth=1.6)
    ax.set_yscale("symlog", linthresh=linear)
    ax.set_ylim(-0.2 * linear, top)
    ax.set_xticks(range(len(_COLUMNS)), [label for _, label in _COLUMNS], fontsize=7)
    ax.set_ylabel("level above the ground state (meV)")
    holds = "one-band model holds" if block["one_band_holds"] else "no one-band model"
    gaps = (f"charge gap: device {block['charge_gap_meV']:.2f}, card "
            f"{block['card']['charge_gap_meV']:.2f}, effective "
            f"{block['effective']['charge_gap_meV']:.2f} meV")
    ax.set_title(f"{title}: {holds}\n{gaps}", fontsize=8)


@styled
def manybody_figure(blocks: Mapping[str, Mapping[str, Any] | None]) -> Figure:
    """A level diagram per pick (``{title: the card's many_body block or None}``)."""
    n = max(len(blocks), 1)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig = new_figure(4.6 * cols, 4.2 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, (title, block) in zip(axes, blocks.items(), strict=False):
        level_diagram(ax, block, title)
    for ax in axes[len(blocks):]:
        ax.set_axis_off()
    handles = [Line2D([], [], color=c, label=f"S = {s}") for s, c in
               (("0, 1/2", "tab:blue"), ("1, 3/2", "tab:red"), ("2, 5/2", "tab:green"))]
    handles.append(Line2D([], [], color="k", linestyle="--", label="orbital excitation"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    return fig
