"""The paper's figures of the layouts, potentials, SVM and tables (Figs. 1, 2, 3, 4a).

Figs. 4 and 7 of the paper are diagrams of the method, not results, and are not drawn here.

Drawing only: the ``plot_*`` functions take the stored datasets and what :mod:`qdlib.plots.data`
computes from them and return a :class:`matplotlib.figure.Figure`;
:func:`qdlib.plots.style.save_png` writes one. The tuning's figures (Figs. 5, 6, 8, the validation,
lattices and samplers) are in :mod:`qdlib.plots.tuning_figures`. Every axis is labelled with its
unit and every title says what is shown. They cope with what small runs give (no accepted trial, an
empty class, a missing table) by plotting what exists and saying so in the title.

Figures are built on the Agg canvas directly (no pyplot state), so they are safe in workers and
tests and never need closing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from qdlib.plots.data import minima_row
from qdlib.plots.style import (
    ACCEPTED_COLOUR,
    CATEGORIES,
    CHOSEN_COLOUR,
    REJECTED_COLOUR,
    TARGET_COLOUR,
    empty_panel,
    format_voltages,
    gate_colours,
    image_extent,
    new_figure,
    styled,
)
from qdlib.tuning.loss import PENALTY, loss

__all__ = [
    "plot_fig1",
    "plot_fig2",
    "plot_fig3",
    "plot_fig4a",
]

_CATEGORY_COLOURS = {"TN": "tab:purple", "TP": "tab:orange", "FP": "tab:red", "FN": "tab:blue"}


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# Plot helpers
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# Fig. 1: designs, stack, potential
# ---------------------------------------------------------------------------------------------


@styled
def plot_fig1(
    designs: Mapping[str, xr.Dataset],
    potentials: Mapping[str, xr.DataArray],
    voltages: Mapping[str, Mapping[str, float]],
    *,
    radius_nm: float = 50.0,
) -> Figure:
    """Gate layouts, the heterostructure cross-section and the carrier potential (paper Fig. 1).

    One row a design: the gate coverage coloured by gate (shades of red plungers, blue
    barriers, green accumulation, grey screening) with names at the centroids and the dot
    centres; the potential energy at the 2DEG with the gates outlined and the cut line (red)
    through the minima; the potential along the cut. Right column: relative permittivity of the
    stack along ``z`` (x-z cut through the dots, gates in grey, 2DEG in red), from the first
    design.

    Parameters
    ----------
    designs
        Name -> design dataset (``coverage``, ``role``, ``dot_centre_nm``, ``eps_r`` ...).
    potentials
        Name -> full-plane carrier potential energy (meV), dims ``("y", "x")``.
    voltages
        Name -> all gate voltages (V) behind the potential, for the titles.
    radius_nm
        Disc searched for each dot's minimum (the cut goes through them).
    """
    names = list(designs)
    fig = new_figure(19, 4.6 * max(len(names), 1))
    if not names:
        empty_panel(fig.add_subplot(), "no designs configured", blank=True)
        return fig
    gs = fig.add_gridspec(len(names), 4, width_ratios=[1, 1.1, 1, 0.9])
    for r, name in enumerate(names):
        ds, V = designs[name], potentials[name]
        centres = ds["dot_centre_nm"].values
        gate_layout(fig.add_subplot(gs[r, 0]), ds, name)
        y_cut = minima_row(V, centres, radius_nm=radius_nm)
        potential_map(fig.add_subplot(gs[r, 1]), V, ds, y_cut, name)
        ax = fig.add_subplot(gs[r, 2])
        cut = V.transpose("y", "x").sel(y=y_cut)
        ax.plot(V["x"], cut, color="k")
        for cx, _ in centres:
            ax.axvline(cx, color="0.5", ls=":", lw=1)
        window = format_voltages(dict(list(voltages[name].items())[:5]))
        ax.set(xlabel="x (nm)", ylabel="V (meV)",
               title=f"{name}: V along the red cut, y = {y_cut:g} nm\n({window})")
        ax.grid(alpha=0.3)
    _stack_section(fig.add_subplot(gs[:, 3]), designs[names[0]])
    fig.suptitle("Fig. 1  Gate designs, heterostructure and carrier potential energy at the 2DEG")
    return fig


def gate_layout(ax: Axes, ds: xr.Dataset, name: str) -> None:
    x, y = ds["x"].values, ds["y"].values
    cov = ds["coverage"].transpose("gate", "y", "x").values
    roles = [str(r) for r in ds["role"].values]
    colours = gate_colours(roles)
    rgb = np.ones((*cov.shape[1:], 3))
    for c, col in zip(cov, colours, strict=True):
        rgb = rgb * (1 - c[..., None]) + np.asarray(col[:3]) * c[..., None]
    ax.imshow(rgb, origin="lower", extent=image_extent(x, y), interpolation="nearest")
    X, Y = np.meshgrid(x, y)
    centres = ds["dot_centre_nm"].values
    for g, c in zip(ds["gate"].values, cov, strict=True):
        w = c.sum()
        gx, gy = (c * X).sum() / w, (c * Y).sum() / w
        # A plunger's centroid is its dot centre: put the name above the gate, off the marker.
        if np.min(np.hypot(centres[:, 0] - gx, centres[:, 1] - gy)) < 20:
            gy = Y[c >= 0.5].max() + 8
        ax.text(gx, gy, str(g), ha="center", va="center", fontsize=8, fontweight="bold",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    ax.plot(centres[:, 0], centres[:, 1], "x", color="k", ms=9, mew=2.5)
    handles = [Patch(color=colours[roles.index(r)], label=r) for r in dict.fromkeys(roles)]
    handles.append(Line2D([], [], color="k", marker="x", ls="", mew=2, label="dot centre"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=3,
              fontsize=7)
    ax.set(xlabel="x (nm)", ylabel="y (nm)", aspect="equal",
           title=f"{name}: gate layout ({len(roles)} gates)")


def potential_map(
    ax: Axes, V: xr.DataArray, ds: xr.Dataset, y_cut: float | None, name: str
) -> None:
    V = V.transpose("y", "x")
    x, y = V["x"].values, V["y"].values
    im = ax.imshow(V.values, origin="lower", extent=image_extent(x, y), cmap="viridis",
                   interpolation="nearest")
    cov = ds["coverage"].transpose("gate", "y", "x")
    for c in cov.values:
        ax.contour(ds["x"].values, ds["y"].values, c, levels=[0.5], colors="white",
                   linewidths=0.6, alpha=0.7)
    if y_cut is not None:
        ax.axhline(y_cut, color="red", lw=1.5)
    centres = ds["dot_centre_nm"].values
    ax.plot(centres[:, 0], centres[:, 1], "wx", ms=7, mew=1.5)
    fig = ax.get_figure()
    fig.colorbar(im, ax=ax, label="carrier potential energy V (meV)", shrink=0.85)
    ax.set(xlabel="x (nm)", ylabel="y (nm)", aspect="equal",
           title=f"{name}: V at the 2DEG (white: gates"
                 + (", red: cut)" if y_cut is not None else ")"))


def _stack_section(ax: Axes, ds: xr.Dataset) -> None:
    x, z = ds["x"].values, ds["z"].values
    eps = np.broadcast_to(ds["eps_r"].values[:, None], (ds.sizes["z_mid"], x.size))
    hx = (x[1] - x[0]) / 2
    im = ax.pcolormesh(np.append(x - hx, x[-1] + hx), z, eps, cmap="cividis", shading="flat")
    ax.get_figure().colorbar(im, ax=ax, label="relative permittivity eps_r", shrink=0.85)
    # Gate metal on the x-z plane through the dots: the gate layer where a gate covers the node.
    y_dots = float(np.mean(ds["dot_centre_nm"].values[:, 1]))
    metal = ds["coverage"].sel(y=y_dots, method="nearest").sum("gate").values >= 0.5
    top = float(ds["layer_top_nm"].sel(layer=ds.attrs["gate_layer"]))
    thick = float(ds["layer_thickness_nm"].sel(layer=ds.attrs["gate_layer"]))
    for xi in x[metal]:
        ax.add_patch(Rectangle((xi - hx, top), 2 * hx, thick, color="0.6", lw=0))
    depth = float(ds.attrs["two_deg_depth_nm"])
    ax.axhline(depth, color="red", lw=2)
    for name, t0, th, e in zip(ds["layer"].values, ds["layer_top_nm"].values,
                               ds["layer_thickness_nm"].values, ds["layer_eps_r"].values,
                               strict=True):
        ax.text(x[-1] + hx, t0 + th / 2, f"{name} ({th:g} nm, eps_r {e:g}) ", va="center",
                ha="right", fontsize=8, color="white" if e < 8 else "black")
    ax.text(x[0], depth, " 2DEG", va="bottom", ha="left", fontsize=8, color="red")
    ax.set(xlabel="x (nm)", ylabel="depth z (nm)", ylim=(z[-1], z[0]),
           title=f"stack along z at y = {y_dots:g} nm (grey: gates)")


# ---------------------------------------------------------------------------------------------
# Fig. 2: the SVM filter
# ---------------------------------------------------------------------------------------------


@styled
def plot_fig2(
    cuts: xr.DataArray,
    planes: Sequence[xr.DataArray],
    learning: xr.Dataset,
    *,
    metrics: Mapping[str, Any] | None = None,
    max_lines: int = 12,
    title: str = "",
) -> Figure:
    """Accepted vs rejected potentials, SVM maps and the learning curve (paper Fig. 2).

    Parameters
    ----------
    cuts
        Potential cuts (sample, x) in meV of the SVM's held-out samples, with a ``category``
        coordinate on ``sample`` (``TN``, ``TP``, ``FP``, ``FN``; see
        :func:`~qdlib.plots.data.classification_categories`).
    planes
        Decision-value maps from :func:`~qdlib.plots.data.svm_plane` (accepted where > 0).
    learning
        ``learning_curve.nc``: scores and ``accepted_fraction`` over ``train_size``.
    metrics
        ``svm_metrics.json`` of the final filter, for the title.
    max_lines
        Cuts drawn a category (evenly picked); the grey band spans all held-out cuts.
    title
        Prefix of the figure title (e.g. the design name).
    """
    fig = new_figure(20, 9)
    gs = fig.add_gridspec(2, 4)
    _category_cuts([fig.add_subplot(gs[0, k]) for k in range(4)], cuts, max_lines)
    for k in range(2):
        ax = fig.add_subplot(gs[1, k])
        if k < len(planes):
            _svm_map(ax, planes[k])
        else:
            empty_panel(ax, "no plane to show", blank=True)
    _learning_curve(fig.add_subplot(gs[1, 2]), fig.add_subplot(gs[1, 3]), learning)
    head = f"Fig. 2  {title}: SVM filter of the window voltages"
    if metrics:
        head += (f"  (held-out n = {metrics['n_test']}: accuracy {metrics['accuracy']:.3f}, "
                 f"rejection success {metrics['rejection_success']:.3f}, acceptance success "
                 f"{_fmt_score(metrics['acceptance_success'])})")
    fig.suptitle(head)
    return fig


def _fmt_score(value: float | None) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.3f}"


def _category_cuts(axes: Sequence[Axes], cuts: xr.DataArray, max_lines: int) -> None:
    x = cuts["x"].values
    V = cuts.transpose("sample", "x").values
    cat = cuts["category"].values if cuts.sizes["sample"] else np.array([], str)
    if V.size:
        lo, hi = np.nanpercentile(V, [2, 98], axis=0)
        span = np.nanpercentile(V, [0.5, 99.5])
        ylim = (span[0] - 0.05 * np.ptp(span), span[1] + 0.05 * np.ptp(span))
    for ax, (key, label) in zip(axes, CATEGORIES.items(), strict=True):
        rows = np.flatnonzero(cat == key)
        if V.size:
            ax.fill_between(x, lo, hi, color="0.85", label="2-98 % of all held-out cuts")
        ax.set(xlabel="x along the dot axis (nm)", ylabel="V (meV)",
               title=f"{label} ({key}): {rows.size} of {len(cat)}")
        if rows.size == 0:
            empty_panel(ax, f"no {label} sample in the held-out set")
        else:
            pick = rows[np.unique(np.linspace(0, rows.size - 1, max_lines).round().astype(int))]
            for r in pick:
                ax.plot(x, V[r], color=_CATEGORY_COLOURS[key], lw=0.9, alpha=0.8)
            ax.plot([], [], color=_CATEGORY_COLOURS[key], label=f"{pick.size} shown")
        if V.size:
            ax.set_ylim(ylim)
            ax.legend(loc="lower right", fontsize=7)
        ax.grid(alpha=0.3)


def _svm_map(ax: Axes, plane: xr.DataArray) -> None:
    gy, gx = plane.dims
    x, y = plane[gx].values, plane[gy].values
    cmap = ListedColormap([REJECTED_COLOUR, ACCEPTED_COLOUR])
    accepted = (plane.values > 0).astype(float)
    ax.pcolormesh(x, y, accepted, cmap=cmap, vmin=0, vmax=1, shading="nearest")
    if 0 < accepted.mean() < 1:
        ax.contour(x, y, plane.values, levels=[0], colors="white", linewidths=1)
    base = plane.attrs["base_V"]
    ax.plot(base[gx], base[gy], "*", color=CHOSEN_COLOUR, ms=14, mec="k")
    others = {g: v for g, v in base.items() if g not in (gx, gy)}
    share = f"accepted ({100 * accepted.mean():.1f} % of the plane)"
    ax.legend(handles=[Patch(color=ACCEPTED_COLOUR, label=share),
                       Patch(color=REJECTED_COLOUR, label="rejected"),
                       Line2D([], [], color=CHOSEN_COLOUR, marker="*", mec="k", ms=12, ls="",
                              label="accepted sample the plane passes through")],
              loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=7)
    ax.set(xlabel=f"{gx} (V)", ylabel=f"{gy} (V)",
           title=f"SVM verdict on the {gx}-{gy} plane\n({format_voltages(others)})")


def _learning_curve(ax_frac: Axes, ax_score: Axes, lc: xr.Dataset) -> None:
    n = lc["train_size"].values
    ax_frac.plot(n, 100 * lc["accepted_fraction"].values, "o-", color="k",
                 label="predicted accepted")
    ax_frac.axhline(100 * float(lc["true_accepted_fraction"]), color=TARGET_COLOUR, ls="--",
                    label="truly accepted (test labels)")
    ax_frac.set(xlabel="training-set size", ylabel="accepted share of test samples (%)",
                title="accepted fraction vs training-set size", ylim=(0, None))
    ax_frac.legend(fontsize=8)
    ax_frac.grid(alpha=0.3)
    for key, label in (("accuracy", "accuracy"), ("rejection_success", "rejection success"),
                       ("acceptance_success", "acceptance success (recall)"),
                       ("precision", "precision"), ("balanced_accuracy", "balanced accuracy")):
        ax_score.plot(n, lc[key].values, "o-", label=label)
    ax_score.set(xlabel="training-set size", ylabel="score on the test split",
                 title=f"SVM scores vs training-set size (n_test = {lc.attrs.get('n_test', '?')})",
                 ylim=(-0.02, 1.05))
    ax_score.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize=7)
    ax_score.grid(alpha=0.3)


# ---------------------------------------------------------------------------------------------
# Fig. 3: Hubbard tables
# ---------------------------------------------------------------------------------------------


@styled
def plot_fig3(
    pitch_tables: Mapping[str, xr.Dataset], barrier_tables: Mapping[str, xr.Dataset | None]
) -> Figure:
    """``U/|t|`` vs pitch (geometry variants as lines) and ``|t|`` vs barrier voltage (Fig. 3).

    One column a design: top ``hubbard_vs_pitch.nc``, bottom ``hubbard_vs_barrier.nc`` (a
    note when the design has none). Points marked invalid (no two separate wells) are left out.
    """
    names = list(pitch_tables)
    fig = new_figure(6.5 * max(len(names), 1), 9)
    if not names:
        empty_panel(fig.add_subplot(), "no Hubbard tables configured", blank=True)
        return fig
    gs = fig.add_gridspec(2, len(names))
    for k, name in enumerate(names):
        _u_over_t(fig.add_subplot(gs[0, k]), pitch_tables[name], name)
        ax = fig.add_subplot(gs[1, k])
        table = barrier_tables.get(name)
        if table is None:
            empty_panel(ax, f"{name}: no |t| vs barrier table configured", blank=True)
            ax.set(title=f"{name}: |t| vs barrier voltage")
        else:
            _t_vs_barrier(ax, table, name)
    fig.suptitle("Fig. 3  Hubbard parameters vs dot pitch a and barrier voltage "
                 f"({pitch_tables[names[0]].attrs.get('method', '?')}; legends: how the pitch "
                 "is realised)")
    return fig


_PITCH_WORDS = {"replaced": "gates re-placed", "translation": "translation"}


def _u_over_t(ax: Axes, ds: xr.Dataset, name: str) -> None:
    a = ds["pitch"].values
    drawn = 0
    methods = (ds["variant_pitch_method"].values if "variant_pitch_method" in ds.coords
               else [ds.attrs.get("pitch_method", "translation")] * ds.sizes["variant"])
    for variant, method in zip(ds["variant"].values, methods, strict=True):
        for b in ds["bond"].values:
            sel = ds.sel(variant=variant, bond=b)
            ok = sel["valid"].values.astype(bool) & np.isfinite(sel["U_over_t"].values)
            label = (f"{variant} ({_PITCH_WORDS.get(str(method), method)})"
                     + (f", bond {b}" if ds.sizes["bond"] > 1 else ""))
            line, = ax.plot(a[ok], np.abs(sel["U_over_t"].values[ok]), "o-", label=label)
            drawn += int(ok.sum())
            if variant == ds["variant"].values[0] and "U_screened_over_t" in sel:
                # the same bond with U in the device's electrostatics (qdlib.hubbard.screening)
                screened = np.abs(sel["U_screened_over_t"].values)
                shown = ok & np.isfinite(screened)
                if shown.any():
                    # within a few % of the bare line on this log scale: the legend says how far
                    ratio = screened[shown] / np.abs(sel["U_over_t"].values[shown])
                    ax.plot(a[shown], screened[shown], "--", color=line.get_color(),
                            label=f"{label}, screened U ({ratio.min():.3f}-{ratio.max():.3f}x)")
    if drawn:
        ax.set_yscale("log")
        ax.legend(fontsize=8, title="geometry")
    else:
        empty_panel(ax, "no valid point")
    ax.set(xlabel="dot pitch a (nm)", ylabel="U / |t|", title=f"{name}: U/|t| vs pitch")
    ax.grid(alpha=0.3, which="both")


def _t_vs_barrier(ax: Axes, ds: xr.Dataset, name: str) -> None:
    gate = ds.attrs.get("barrier_gate", "barrier")
    v = ds["barrier_voltage"].values
    drawn = 0
    for a in ds["pitch"].values:
        sel = ds.sel(pitch=a, bond=ds["bond"].values[0])
        t = sel["abs_t"].values
        ok = sel["valid"].values.astype(bool) & np.isfinite(t) & (t > 0) if "valid" in sel \
            else np.isfinite(t) & (t > 0)
        ax.plot(v[ok], t[ok], "o-", label=f"a = {a:g} nm")
        drawn += int(ok.sum())
    if drawn:
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        empty_panel(ax, "no valid point")
    ax.set(xlabel=f"middle barrier voltage {gate} (V)", ylabel="|t| (meV)",
           title=f"{name}: |t| vs {gate} for several pitches "
                 f"({_PITCH_WORDS.get(ds.attrs.get('pitch_method', 'translation'), '?')})")
    ax.grid(alpha=0.3, which="both")


# ---------------------------------------------------------------------------------------------
# Fig. 4a: the loss
# ---------------------------------------------------------------------------------------------


@styled
def plot_fig4a(*, decades: tuple[float, float] = (-4.0, 1.0), magnify: float = 50.0) -> Figure:
    """The BO loss ``f = |log10((|t/t~| + 1)/2)|`` vs ``g = log10(|t|/t~)`` (paper Fig. 4a).

    Left: both against ``g``, ``f`` magnified as in the paper. Right: ``f`` on its own scale
    with the penalty of rejected points: ours, ``+log10 2`` (the value of ``f`` at ``t -> 0``),
    and the paper's printed ``log10(1/2)``, which lies below every accepted loss.
    """
    g = np.linspace(*decades, 501)
    f = loss(10.0**g, 1.0)
    f_tex = r"$f = |\log_{10}((|t/\tilde{t}| + 1)/2)|$"
    g_tex = r"$g = \log_{10}(|t|/\tilde{t})$"
    x_tex = r"$\log_{10}(|t|/\tilde{t})$"
    fig = new_figure(13, 4.8)
    ax, ax2 = fig.subplots(1, 2)
    ax.plot(g, g, color="tab:blue", label=g_tex)
    ax.plot(g, magnify * f, color="k", ls="--", label=f"{magnify:g} x f")
    ax.set(xlabel=x_tex, ylabel=f"g, and f magnified {magnify:g} times",
           title="g varies fast where t << t~, f slowly")
    ax.legend()
    ax.grid(alpha=0.3)
    ax2.plot(g, f, color="k", label=f"{f_tex} (accepted X)")
    ax2.axhline(PENALTY, color=TARGET_COLOUR,
                label=rf"penalty used: $+\log_{{10}} 2$ = {PENALTY:.3f}")
    ax2.axhline(-PENALTY, color=TARGET_COLOUR, ls=":",
                label=rf"paper's printed $C = \log_{{10}}(1/2)$ = {-PENALTY:.3f}")
    ax2.axvline(0, color="0.5", lw=0.8)
    ax2.set(xlabel=x_tex, ylabel="f", title="f on its own scale; rejected X score the penalty")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"Fig. 4a  BO loss {f_tex} vs {g_tex}")
    return fig


# ---------------------------------------------------------------------------------------------
# Fig. 5: loss landscape and GP
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# Fig. 6 and 8: studies, chains and chosen potentials
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# Checks: translation and LCHO validation, samplers
# ---------------------------------------------------------------------------------------------


