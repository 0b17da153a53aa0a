"""Figures of the tuning: the loss landscape (Fig. 5), levels (Fig. 6), chains (Fig. 8),
pitch validation, lattices and samplers."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from qdlib.plots.data import GP_DESCRIPTION
from qdlib.plots.figures import gate_layout, potential_map
from qdlib.plots.style import (
    ACCEPTED_COLOUR,
    CHOSEN_COLOUR,
    LEVEL_COLOUR,
    NEWTON_COLOUR,
    TARGET_COLOUR,
    empty_panel,
    format_voltages,
    new_figure,
    styled,
)
from qdlib.tuning.loss import PENALTY
from qdlib.tuning.results import median_trials

__all__ = [
    "plot_fig5",
    "plot_fig6",
    "plot_fig8",
    "plot_lattice",
    "plot_levels",
    "plot_samplers",
    "plot_validation",
]


_LEVEL_SHARE = 0.25  # a level is drawn in every well holding at least this share of its density


@styled
def plot_fig5(plane: xr.Dataset, line: xr.Dataset, *, title: str = "") -> Figure:
    """The loss on a plunger-plunger plane and the GP along a barrier line (paper Fig. 5).

    Parameters
    ----------
    plane
        :func:`~qdlib.plots.data.loss_scan` over two plungers (``attrs["base_V"]`` is the
        chosen trial).
    line
        :func:`~qdlib.plots.data.loss_scan` over one barrier merged with
        :func:`~qdlib.plots.data.gp_line` on the same voltages.
    title
        What the chosen trial is (study, trial number, whether it was accepted).
    """
    fig = new_figure(14, 5.5)
    ax, ax2 = fig.subplots(1, 2)
    gy, gx = plane["loss"].dims
    x, y = plane[gx].values, plane[gy].values
    # pcolormesh, not imshow: the scan may be non-uniform (it includes the chosen trial).
    ok = plane["accepted"].values == 1
    ax.pcolormesh(x, y, np.ma.masked_where(ok, np.ones(ok.shape)),
                  cmap=ListedColormap([ACCEPTED_COLOUR]), shading="nearest")
    im = ax.pcolormesh(x, y, np.ma.masked_where(~ok, plane["loss"].values), cmap="Blues_r",
                       vmin=0, vmax=PENALTY, shading="nearest")
    fig.colorbar(im, ax=ax, label="loss f (accepted points)")
    base = plane.attrs["base_V"]
    ax.plot(base[gx], base[gy], "*", color=CHOSEN_COLOUR, ms=14, mec="k")
    n_ok = int(ok.sum())
    ax.legend(handles=[Patch(color=ACCEPTED_COLOUR, label="rejected (penalty)"),
                       Line2D([], [], color=CHOSEN_COLOUR, marker="*", mec="k", ms=12, ls="",
                              label="chosen trial")],
              loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    others = {g: v for g, v in base.items() if g not in (gx, gy)}
    ax.set(xlabel=f"{gx} (V)", ylabel=f"{gy} (V)",
           title=f"loss on the {gx}-{gy} plane: {n_ok} of {ok.size} accepted\n"
                 f"({format_voltages(others)}, a = {plane.attrs['pitch_nm']:.1f} nm)")
    (g,) = line["loss"].dims
    v = line[g].values
    sd = line["gp_sd"].values
    ax2.fill_between(v, line["gp_mean"] - 2 * sd, line["gp_mean"] + 2 * sd, color="tab:blue",
                     alpha=0.25, label="GP mean +- 2 sd")
    ax2.plot(v, line["gp_mean"], color="tab:red", label="GP posterior mean")
    ax2.plot(v, line["loss"], "k.-", label="true loss f")
    ax2.axvline(line.attrs["base_V"][g], color=CHOSEN_COLOUR, ls="--", label="chosen trial")
    ax2.axhline(PENALTY, color="0.5", ls=":", lw=1, label="penalty")
    top = max(PENALTY, np.nanmax(line["loss"]), np.nanmax(line["gp_mean"] + 2 * sd))
    ax2.set_ylim(min(0.0, np.nanmin(line["gp_mean"] - 2 * sd)) - 0.02, top + 0.03)
    ax2.set(xlabel=f"{g} (V)", ylabel="loss f",
            title=f"true loss and GP posterior along {g}, fitted to "
                  f"{line.attrs.get('n_trials', '?')} trials\n"
                  + GP_DESCRIPTION.replace(", X scaled", ",\nX scaled"))
    ax2.title.set_fontsize(10)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"Fig. 5  BO loss landscape around the chosen trial\n{title}")
    return fig


def plot_levels(ax: Axes, levels: xr.Dataset, *, title: str) -> None:
    """Potential along the cut (black) with each level (red) in the well(s) it occupies.

    A level is drawn where the potential lies below it, in every dot's strip holding at least
    a quarter of the state's density, around that strip's lowest point.
    """
    x, V = levels["x"].values, levels["V"].values
    ax.plot(x, V, color="k", lw=1.5, label="V along the cut")
    c = levels["centre_x"].values
    for cx in c:
        ax.axvline(cx, color="0.5", ls=":", lw=1)
    edges = np.concatenate([[-np.inf], 0.5 * (c[1:] + c[:-1]), [np.inf]])
    for E, share in zip(levels["energy"].values, levels["share"].values, strict=True):
        for j in np.flatnonzero(share >= _LEVEL_SHARE):
            strip = np.flatnonzero((x >= edges[j]) & (x < edges[j + 1]))
            low = strip[np.argmin(V[strip])]
            inside = V <= E
            lo = hi = low
            while lo > strip[0] and inside[lo - 1]:
                lo -= 1
            while hi < strip[-1] and inside[hi + 1]:
                hi += 1
            ax.plot([x[lo], x[hi]] if hi > lo else [x[low] - 5, x[low] + 5], [E, E],
                    color=LEVEL_COLOUR, lw=1.2)
    ax.plot([], [], color=LEVEL_COLOUR, label=f"lowest {levels.sizes['level']} levels")
    # Zoom on the wells: the levels and some of the barriers, not the far window edges.
    E = levels["energy"].values
    span = max(E.max() - V.min(), 1.0)
    top = min(V.max(), E.max() + max(2 * span, 0.3 * (V.max() - V.min())))
    ax.set_ylim(V.min() - 0.1 * span, top + 0.05 * span)
    ax.set(xlabel="x (nm)", ylabel="energy (meV)", title=title)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)


@styled
def plot_fig6(
    studies: Mapping[str, xr.Dataset], chosen: Mapping[str, xr.Dataset | None]
) -> Figure:
    """``|t|`` vs iteration of each design's study and the chosen potential (paper Fig. 6).

    Parameters
    ----------
    studies
        Design name -> study dataset (``bo/{study}-{mode}-s{seed}.nc``).
    chosen
        Design name -> :func:`~qdlib.plots.data.levels_on_cut` of the chosen trial's potential
        (``None``: not computable; said in the panel).
    """
    names = list(studies)
    fig = new_figure(max(7 * len(names), 10), 13.5)
    if not names:
        empty_panel(fig.add_subplot(), "no BO study configured", blank=True)
        return fig
    gs = fig.add_gridspec(3, len(names), height_ratios=(1.0, 0.8, 1.0))
    for k, name in enumerate(names):
        ds = studies[name]
        _t_vs_iteration(fig.add_subplot(gs[0, k]), ds, bond=0, name=name)
        _errors_vs_iteration(fig.add_subplot(gs[1, k]), ds, name=name)
        ax = fig.add_subplot(gs[2, k])
        sel = _selected(ds)
        what = ("no trial" if sel is None else
                f"trial {int(ds['trial'][sel])}, a = {float(ds['pitch'][sel]):.1f} nm"
                + ("" if ds["accepted"][sel] else " (rejected: lowest-loss trial)"))
        levels = chosen.get(name)
        if levels is None:
            empty_panel(ax, "chosen potential not available", blank=True)
            ax.set(title=f"{name}: chosen potential ({what})")
        else:
            where = f"y = {levels.attrs['y_nm']:g} nm"
            plot_levels(ax, levels, title=f"{name}: chosen potential at {where}\n{what}")
    fig.suptitle("Fig. 6  BO: |t| of the accepted trials vs iteration, their t and U errors,\n"
                 "and the chosen potential with its single-particle levels")
    return fig


def _selected(ds: xr.Dataset) -> int | None:
    """Position of the study's selected trial (None for an empty study)."""
    if ds.sizes["trial"] == 0 or "selected_trial" not in ds.attrs:
        return None
    return int(np.flatnonzero(ds["trial"].values == int(ds.attrs["selected_trial"]))[0])


def _errors_vs_iteration(ax: Axes, ds: xr.Dataset, *, name: str) -> None:
    """Relative errors of ``t`` (loss bond) and ``U`` of the accepted trials, each with its
    tolerance: the approach to the whole model's targets, sampler and Newton trials apart."""
    it = ds["iteration"].values
    ok = ds["accepted"].values == 1
    newton = (ds["newton_from"].values >= 0 if "newton_from" in ds
              else np.zeros(len(it), dtype=bool))
    bond = int(ds.attrs.get("loss_bond", 0))
    t_err = np.abs(np.abs(ds["t"].isel(bond=bond).values)
                   / float(ds["t_target"].isel(bond=bond)) - 1)
    series = [("t", t_err, ds.attrs.get("tolerance"), "k")]
    if "U_tolerance" in ds.attrs and "U_rel_error" in ds:
        series.append(("U", ds["U_rel_error"].values, ds.attrs["U_tolerance"], "tab:blue"))
    shown = False
    for label, err, tol, colour in series:
        good = ok & np.isfinite(err) & (err > 0)
        shown |= bool(good.any())
        ax.plot(it[good & ~newton], err[good & ~newton], "o", color=colour, ms=3,
                label=f"|{label}/{label}~ - 1|, sampler")
        if (good & newton).any():
            ax.plot(it[good & newton], err[good & newton], "^", color=colour, ms=5,
                    mfc="none", label=f"|{label}/{label}~ - 1|, Newton")
        if tol is not None:
            ax.axhline(tol, color=colour, ls="--", lw=1, label=f"{label} tolerance {100 * tol:g} %")
    if not shown:
        empty_panel(ax, "no accepted trial")
    ax.set_yscale("log")
    ax.set_ylim(1e-4, 10)
    ax.set(xlabel="iteration", ylabel="relative error", xlim=(0, max(len(it), 1) + 1),
           title=f"{name}: errors against the t and U targets")
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax.grid(alpha=0.3, which="both")


def _t_vs_iteration(ax: Axes, ds: xr.Dataset, *, bond: int, name: str) -> None:
    it = ds["iteration"].values
    ok = ds["accepted"].values == 1
    t = np.abs(ds["t"].isel(bond=bond).values)
    target = float(ds["t_target"].isel(bond=bond))
    good = ok & np.isfinite(t) & (t > 0)
    newton = (ds["newton_from"].values >= 0 if "newton_from" in ds
              else np.zeros(len(it), dtype=bool))
    ax.plot(it[good & ~newton], t[good & ~newton], "o", color="k", ms=4,
            label="accepted trial (sampler)")
    if newton.any():
        ax.plot(it[good & newton], t[good & newton], "^", color=NEWTON_COLOUR, ms=6,
                mfc="none", label="accepted trial (Newton, virtual gates)")
    ax.axhline(target, color=TARGET_COLOUR, label=f"target t~ = {target:g} meV")
    tol = ds.attrs.get("tolerance")
    if tol is not None:
        ax.axhspan(target * (1 - tol), target * (1 + tol), color=TARGET_COLOUR, alpha=0.2,
                   label=f"tolerance {100 * tol:g} %")
    sel = _selected(ds)
    if sel is not None and good[sel]:
        ax.plot(it[sel], t[sel], "o", color=CHOSEN_COLOUR, ms=10, mec="k", label="chosen")
    ax.set_yscale("log")
    ax.set(xlabel="iteration", ylabel="|t| (meV)", xlim=(0, max(len(it), 1) + 1))
    status = f"{int(ok.sum())} of {len(it)} trials accepted"
    if not good.any():
        status += ": no accepted trial to show"
        ax.set_ylim(target / 100, target * 10)
    ax.set_title(f"{name}: {ds.attrs.get('study_name', '')} ({ds.attrs.get('mode', '')}, "
                 f"{ds.attrs.get('sampler', '')})\n{status}")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3, which="both")


@styled
def plot_fig8(chain: xr.Dataset, final: xr.Dataset | None, *, title: str = "") -> Figure:
    """The iterative chain (paper Fig. 8): ``|t_k|`` vs iteration per step, final potential.

    Step ``k`` optimises bond ``k`` (black); the bonds fixed earlier are shown in blue. The
    polish (``polish`` = 1, every barrier free) targets every bond, one colour a bond.

    Parameters
    ----------
    chain
        ``chain_bo.nc``.
    final
        :func:`~qdlib.plots.data.levels_on_cut` of the final chain potential (``None``: not
        computable).
    title
        Figure title prefix (e.g. the chain name).
    """
    n_step = chain.sizes["step"]
    fig = new_figure(6 * (n_step + 1), 5.2)
    axes = fig.subplots(1, n_step + 1)
    gates = [str(g) for g in chain["gate"].values]
    for k in range(n_step):
        ax = axes[k]
        step = chain.isel(step=k)
        polish = bool(step["polish"])
        bond = min(k, chain.sizes["bond"] - 1)
        n = int(step["n_trials"])
        it = np.arange(1, n + 1)
        ok = step["accepted"].values[:n] == 1
        drawn = 0
        for b in range(bond + 1):
            t = np.abs(step["t"].isel(bond=b).values[:n])
            good = ok & np.isfinite(t) & (t > 0)
            if polish:
                colour, role = f"C{b}", ""
            else:
                colour = "k" if b == bond else "tab:blue"
                role = " (optimised)" if b == bond else " (earlier bond)"
            ax.plot(it[good], t[good], "o", ms=4, color=colour, label=f"|t_{b}|{role}")
            drawn += int(good.sum())
        target = float(chain["t_target"].isel(bond=bond))
        ax.axhline(target, color=TARGET_COLOUR, label=f"target {target:g} meV")
        pick = int(step["selected"])
        t_pick = abs(float(step["t"].isel(bond=bond, trial=pick)))
        if ok[pick] and np.isfinite(t_pick) and t_pick > 0:
            ax.plot(pick + 1, t_pick, "o", color=CHOSEN_COLOUR, ms=10, mec="k", label="chosen")
        free = [g for g, f in zip(gates, step["free"].values, strict=True) if f]
        tied = [f"{g} = {gates[int(src)]}"
                for g, src in zip(gates, step["tied_to"].values, strict=True) if src >= 0]
        frozen = "; ".join([*tied, "rest frozen"])
        status = f"{int(ok.sum())} of {n} accepted" + ("" if drawn else ": nothing to show")
        if not drawn:
            ax.set_ylim(target / 100, target * 10)
        ax.set_yscale("log")
        ax.set(xlabel="iteration", ylabel="|t| (meV)", xlim=(0, n + 1),
               title=f"{'polish' if polish else f'step {k}'}: free {', '.join(free)} "
                     f"({frozen})\n{status}")
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3, which="both")
    ax = axes[-1]
    ft = np.abs(chain["final_t"].values)
    reached = "within tolerance" if chain.attrs.get("within_tolerance") else "NOT within tolerance"
    if np.isfinite(ft).any():
        t_text = ", ".join("n/a" if not np.isfinite(v) else f"{v:.3g}" for v in ft)
        what = f"|t| = {t_text} meV ({reached})"
    else:
        what = "no |t|: no accepted chain trial"
    if final is None:
        empty_panel(ax, "final potential not available", blank=True)
        ax.set(title=f"final chain potential\n{what}")
    else:
        plot_levels(ax, final, title=f"final chain potential, y = {final.attrs['y_nm']:g} nm\n"
                                     f"{what}")
    fig.suptitle(f"Fig. 8  {title}: iterative BO of a {chain.sizes['dot']}-dot chain")
    return fig


@styled
def plot_validation(validations: Mapping[str, xr.Dataset]) -> Figure:
    """The pitch methods against the design re-solved at each pitch, and LCHO vs grid.

    One row a design (``hubbard_validation.nc``): ``|t|`` vs pitch for every pitch method
    (``translation``, ``moved`` gates, ``interpolated`` from the stack's re-placed solves,
    ``replaced``: the direct solve) and source; the relative errors ``t_rel_error`` (method /
    replaced - 1) and ``lcho_error`` (lcho / grid - 1) in percent, with the stack's solved
    pitches dotted.
    """
    names = list(validations)
    fig = new_figure(13, 4.8 * max(len(names), 1))
    if not names:
        empty_panel(fig.add_subplot(), "no validation table (model designs with "
                                  "tables.validation_pitches_nm)", blank=True)
        return fig
    axes = np.atleast_2d(fig.subplots(len(names), 2))
    styles = {"translation": "--", "moved": "-.", "interpolated": "-", "replaced": ":"}
    for (ax, ax2), name in zip(axes, names, strict=True):
        ds = validations[name]
        a = ds["pitch"].values
        b = ds["bond"].values[0]
        for method in ds["realisation"].values:
            for source, marker in zip(ds["source"].values, ("o", "s"), strict=False):
                t = np.abs(ds["t"].sel(realisation=method, source=source, bond=b).values)
                ax.plot(a, t, ls=styles.get(str(method), "-"), marker=marker,
                        label=f"{method}, {source}")
        knots = np.atleast_1d(ds.attrs.get("stack_pitches_nm", []))
        for axis in (ax, ax2):
            for knot in knots:
                axis.axvline(float(knot), color="0.6", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set(xlabel="dot pitch a (nm)", ylabel="|t| (meV)",
               title=f"{name}: |t| at the validation pitches (dotted: solved pitches)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
        error_method = ds.attrs.get("error_method", "")
        for method in ds["compared"].values:
            ax2.plot(a, 100 * ds["t_rel_error"].sel(compared=method, bond=b), "o-",
                     label=f"{method} / replaced - 1 ({error_method})")
        ax2.plot(a, 100 * ds["lcho_error"].sel(realisation="replaced", bond=b), "s--",
                 label="LCHO / grid - 1 (replaced)")
        ax2.axhline(0, color="k", lw=0.8)
        for level in (-2, 2):
            ax2.axhline(level, color="0.5", lw=0.8, ls="--")
        ax2.set_yscale("symlog", linthresh=2.0)
        ax2.set(xlabel="dot pitch a (nm)", ylabel="relative error of t (%)",
                title=f"{name}: error against the re-solved design (dashed: +-2 %)")
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    fig.suptitle("Pitch by translation and by re-placed gates (splined) against a direct solve "
                 "at the pitch; LCHO basis against the grid")
    return fig


@styled
def plot_lattice(
    design: xr.Dataset,
    potential: xr.DataArray,
    table: xr.Dataset,
    point: int | None,
    *,
    name: str,
    pick: xr.Dataset | None = None,
    pick_label: str = "",
) -> Figure:
    """An array design and its Hubbard model on the lattice (``hubbard_lattice.nc``).

    Panels: the gate layout; ``V`` at the 2DEG at row ``point`` of the table; the lattice at
    that point (``e`` and ``U`` on the sites, ``|t|`` on the bonds, line width growing with
    it, the diagonals dashed); ``|t|`` of every bond and diagonal and ``U/|t|`` against the
    swept barrier voltage. ``point=None`` (no valid row) leaves the two middle panels saying so.
    With ``pick`` (a study's tuned model, :func:`qdlib.plots.tuning_data.card_lattice`;
    ``potential``
    then its ``V``) the middle panels show the pick, titled ``pick_label``, and the last marks
    its ``|t|`` at each bond's barrier voltage.
    """
    fig = new_figure(20, 5.2)
    ax_layout, ax_V, ax_lattice, ax_t = fig.subplots(1, 4)
    gate_layout(ax_layout, design, name)
    centres = design["dot_centre_nm"].values
    barrier = table["barrier_voltage"].values
    if pick is not None:
        potential_map(ax_V, potential, design, None, f"{name}, {pick_label}")
        _lattice_graph(ax_lattice, pick, centres)
        ax_lattice.set_title(f"{pick_label}: e, U on sites, |t| on bonds (meV)")
        ax_t.plot(pick["barrier_V"].values, np.abs(pick["t"].values), "*", ms=12,
                  color=TARGET_COLOUR, mec="k", label=f"|t| {pick_label}", zorder=5)
    elif point is None:
        for ax in (ax_V, ax_lattice):
            empty_panel(ax, "no valid point in the table: no N-site model", blank=True)
    else:
        row = table.isel(barrier_voltage=point)
        at = f"barriers {barrier[point]:g} V"
        potential_map(ax_V, potential, design, None, f"{name}, {at}")
        _lattice_graph(ax_lattice, row, centres)
        ax_lattice.set_title(f"{name}, {at}: e, U (meV) on the sites, |t| (meV) on the bonds")
    valid = table["valid"].values.astype(bool)
    for b in range(table.sizes["bond"]):
        t = np.abs(table["t"].isel(bond=b).values)
        ax_t.plot(barrier[valid], t[valid], "o-", color=f"C{b}",
                  label=f"|t| {table['bond_barrier'].values[b]!s}")
    for k in range(table.sizes["diagonal"]):
        t = np.abs(table["t_diagonal"].isel(diagonal=k).values)
        ax_t.plot(barrier[valid], t[valid], "x--", color="0.4",
                  label="|t| diagonals" if k == 0 else None)
    if not valid.any():
        empty_panel(ax_t, "no valid point in the table")
    else:
        ax_t.set_yscale("log")
        twin = ax_t.twinx()
        U = table["U"].values[valid].mean(axis=1)
        t_mean = np.abs(table["t"].values[valid]).mean(axis=1)
        twin.plot(barrier[valid], U / t_mean, "s:", color=TARGET_COLOUR, label="U / |t| (means)")
        twin.set_yscale("log")
        twin.set_ylabel("U / |t|", color=TARGET_COLOUR)
        lines = ax_t.get_legend_handles_labels()
        extra = twin.get_legend_handles_labels()
        ax_t.legend(lines[0] + extra[0], lines[1] + extra[1], fontsize=7, ncol=3,
                    loc="upper center", bbox_to_anchor=(0.5, -0.15))
    failed = int((~valid).sum())
    ax_t.set(xlabel="bond barrier voltage (V)", ylabel="|t| (meV)",
             title=f"{name}: |t| vs the bond barriers"
                   + (f" ({failed} invalid)" if failed else ""))
    ax_t.grid(alpha=0.3, which="both")
    fig.suptitle(f"{name}: {' x '.join(str(n) for n in table.attrs['shape'])} array, its "
                 "Hubbard model on the lattice")
    return fig


def _lattice_graph(ax: Axes, row: xr.Dataset, centres: np.ndarray) -> None:
    """Sites at the dot centres coloured by ``e``; bonds and diagonals labelled with ``|t|``."""
    t = np.abs(row["t"].values)
    width = 1 + 5 * t / max(float(t.max()), 1e-12)
    for (i, j), tb, w in zip(row["bond_dots"].values, t, width, strict=True):
        (x0, y0), (x1, y1) = centres[i], centres[j]
        ax.plot([x0, x1], [y0, y1], "-", color="tab:blue", lw=w, zorder=1)
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"{tb:.3g}", ha="center", va="center",
                fontsize=8, bbox={"fc": "white", "ec": "none", "alpha": 0.8}, zorder=3)
    for (i, j), td in zip(row["diagonal_dots"].values, np.abs(row["t_diagonal"].values),
                          strict=True):
        (x0, y0), (x1, y1) = centres[i], centres[j]
        ax.plot([x0, x1], [y0, y1], "--", color="0.6", lw=1, zorder=0)
        ax.text(0.75 * x0 + 0.25 * x1, 0.75 * y0 + 0.25 * y1, f"{td:.2g}", fontsize=7,
                color="0.35", ha="center", va="center", zorder=3)
    e = row["e"].values
    # Colour range at least 0.1 mean |t|, the detuning a plaquette target allows: rounding-level
    # differences of symmetric dots stay white instead of filling the scale.
    span = max(float(np.abs(e - e.mean()).max()), 0.1 * float(t.mean()))
    sc = ax.scatter(centres[:, 0], centres[:, 1], c=e - e.mean(), s=900, cmap="coolwarm",
                    vmin=-span, vmax=span, edgecolors="k", zorder=2)
    for j, (x, y) in enumerate(centres):
        ax.text(x, y, f"{j}\nU {row['U'].values[j]:.2f}", ha="center", va="center",
                fontsize=7, zorder=4)
    ax.get_figure().colorbar(sc, ax=ax, label="e - mean(e) (meV)", shrink=0.85)
    pad = 0.6 * float(np.ptp(centres, axis=0).max() or 100.0)
    ax.set(xlim=(centres[:, 0].min() - pad, centres[:, 0].max() + pad),
           ylim=(centres[:, 1].min() - pad, centres[:, 1].max() + pad), aspect="equal",
           xlabel="x (nm)", ylabel="y (nm)")


@styled
def plot_samplers(rows: Sequence[Mapping[str, Any]], *, tolerance: float) -> Figure:
    """Trials to reach the target per sampler configuration (GP / TPE / random, mode).

    Parameters
    ----------
    rows
        One a study: ``config`` (label, e.g. ``"gp-penalty"``), ``trials_to_target`` (None if
        never reached) and ``trials_used``.
    tolerance
        The relative tolerance on ``|t|`` that counts as reaching the target.
    """
    configs = list(dict.fromkeys(str(r["config"]) for r in rows))
    fig = new_figure(max(8.0, 1.7 * len(configs)), 5)
    ax = fig.add_subplot()
    if not configs:
        empty_panel(ax, "no study to compare", blank=True)
    ticks = []
    for k, config in enumerate(configs):
        mine = [r for r in rows if str(r["config"]) == config]
        hit = [int(r["trials_to_target"]) for r in mine if r["trials_to_target"] is not None]
        miss = [int(r["trials_used"]) for r in mine if r["trials_to_target"] is None]
        # Spread the seeds sideways so that equal counts stay visible.
        jitter = np.linspace(-0.15, 0.15, len(mine)) if len(mine) > 1 else np.zeros(1)
        ax.plot(k + jitter[: len(hit)], hit, "o", color="tab:green", ms=7)
        ax.plot(k + jitter[len(hit):], miss, "^", color="tab:red", mfc="none", ms=8)
        median = median_trials([r["trials_to_target"] for r in mine])
        if median is not None:
            ax.plot([k - 0.25, k + 0.25], [median] * 2, color="k", lw=2)
        ticks.append(f"{config.replace(': ', chr(10))}\n{len(hit)}/{len(mine)} reached")
    ax.legend(handles=[Line2D([], [], color="tab:green", marker="o", ls="", label="reached"),
                       Line2D([], [], color="tab:red", marker="^", mfc="none", ls="",
                              label="not reached (trials spent)"),
                       Line2D([], [], color="k", lw=2,
                              label="median over seeds (when half reached)")],
              loc="lower right")
    ax.set_xticks(range(len(configs)), ticks)
    ax.set_xlim(-0.6, max(len(configs), 1) - 0.4)
    top = max([int(r["trials_used"]) for r in rows], default=1)
    ax.set(xlabel="study: sampler-mode", ylabel="trials to target", ylim=(0, 1.1 * top),
           title=f"trials until | |t|/t~ - 1 | <= {tolerance:g}, one point a study (seed)")
    ax.grid(alpha=0.3, axis="y")
    return fig
