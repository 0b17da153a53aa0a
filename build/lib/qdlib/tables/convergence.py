"""How converged t is: the Schrodinger grid and the LCHO basis at a fixed potential.

For an operating point's window potential ``V`` (on the Poisson grid, spacing ``h0``),
:func:`t_convergence` refines ``V`` by a bicubic spline to spacings ``h0, h0/2, h0/4`` and computes
``t`` on each with the 5-point grid Hamiltonian, with 5-point LCHO at several ``n_shell`` and with
the configured settings (basis ``default``: method, ``n_shell`` and ``fd_order`` of the ``hubbard``
block). The reference is the Richardson extrapolation of the grid method's two finest spacings,
``t_ref = (4 t(h/2) - t(h)) / 3`` for its O(h^2) error; the extrapolation from the two coarsest is
kept beside it (``t_reference_coarse``), and their agreement says whether the O(h^2) law holds. The
potential itself (the Poisson spacing) is not refined here.

:func:`poisson_convergence` is the other half: the potential. It solves the design's unit
potentials again with the Poisson grid refined laterally (spacing ``h_P / 2``, and ``2 h_P`` when
that is still a whole refinement of the design grid) and vertically (``dz / 2``, ``dz / 4``),
keeps the design grid's nodes and the configured Hubbard settings, and extrapolates each axis by
Richardson's rule for an O(h^2) error. The two errors add (they come from different links of
the finite-volume operator), so the reference is

``t_ref = t + 4/3 (t(h_P/2) - t) + [t(dz/4) + (t(dz/4) - t(dz/2)) / 3 - t]``

with ``t`` at the configured ``(h_P, dz)``. The ratios of successive differences are stored
beside it (4 for an O(h^2) error) to say whether the law holds, and so is ``t`` of the unit
potentials extrapolated from the default, ``h_P/2`` and ``dz/2`` solves
(:func:`qdlib.electrostatics.richardson.extrapolated`, ``poisson.richardson`` over the whole box)
and, with a ``patch_margin_nm``, of those extrapolated on the patch around the dots
(:func:`qdlib.electrostatics.richardson.richardson_unit_potentials`, the workflow's default),
against the same reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy.interpolate import RectBivariateSpline

from qdlib.electrostatics.richardson import extrapolated, richardson_unit_potentials
from qdlib.electrostatics.unit_potentials import unit_potentials_at
from qdlib.hubbard.model import hubbard_parameters
from qdlib.io import Variable, build_dataset
from qdlib.layouts.gates import GateDesign
from qdlib.layouts.heterostructure import StackGrid
from qdlib.material import Material
from qdlib.states.sites import DEFAULT_SETTINGS, HubbardSettings
from qdlib.states.window import potential_at_pitch

__all__ = ["poisson_convergence", "refined", "t_convergence"]

_VARIABLES = {
    "t": Variable(("case", "basis", "spacing"), "meV", "hopping t of bond 0"),
    "U": Variable(("case", "basis", "spacing"), "meV", "on-site U, mean over the dots (Fourier)"),
    "t_rel_error": Variable(
        ("case", "basis", "spacing"), "1", "t / t_reference - 1 (t_reference: grid, h -> 0)"
    ),
    "t_reference": Variable(
        ("case",), "meV", "Richardson h -> 0 of the grid method's two finest spacings"
    ),
    "t_reference_coarse": Variable(
        ("case",), "meV", "Richardson h -> 0 of the grid method's two coarsest spacings"
    ),
    "case": Variable(("case",), "1", "operating point (index)"),
    "basis": Variable(
        ("basis",), "1", "grid (5-point), lcho with n_shell (5-point), or the default settings"
    ),
    "spacing": Variable(("spacing",), "nm", "Schrodinger grid spacing h"),
}


def refined(potential: xr.DataArray, factor: int) -> xr.DataArray:
    """``potential`` (dims ``y``, ``x``) on a grid ``factor`` times finer, by a bicubic
    spline through its nodes (the same window)."""
    V = potential.transpose("y", "x")
    x, y = V["x"].values, V["y"].values
    if factor == 1:
        return V
    spline = RectBivariateSpline(y, x, V.values, kx=3, ky=3)
    xf = np.linspace(x[0], x[-1], (x.size - 1) * factor + 1)
    yf = np.linspace(y[0], y[-1], (y.size - 1) * factor + 1)
    return xr.DataArray(spline(yf, xf), dims=("y", "x"), coords={"y": yf, "x": xf}, attrs=V.attrs)


def t_convergence(
    windows: Sequence[xr.DataArray],
    centres_nm: Sequence[ArrayLike],
    *,
    material: Material,
    n_shells: Sequence[int] = (4, 6, 8),
    factors: Sequence[int] = (1, 2, 4),
    settings: HubbardSettings = DEFAULT_SETTINGS,
) -> xr.Dataset:
    """``t`` and ``U`` of each window on refined grids, per basis, against ``t_reference``.

    Parameters
    ----------
    windows
        Window potentials (meV), one per case (:func:`qdlib.states.window.potential_at_pitch`).
    centres_nm
        ``(N, 2)`` dot centres of each case.
    material
        Units.
    n_shells
        LCHO bases to compare with the grid method.
    factors
        Refinements of the window's spacing, increasing; the last two give ``t_reference``,
        the first two ``t_reference_coarse``.
    settings
        The configured Hubbard settings (basis ``default``); the other bases keep its well
        width and projection-weight threshold and set ``method``, ``n_shell`` and
        ``fd_order = 2``. ``U`` is always the Fourier quadrature.

    Raises
    ------
    qdlib.states.lcho.WellError
        A case holds no valid model (choose another operating point).
    """
    bases = (
        [replace(settings, method="grid", fd_order=2)]
        + [replace(settings, method="lcho", n_shell=int(n), fd_order=2) for n in n_shells]
        + [settings]
    )
    t = np.full((len(windows), len(bases), len(factors)), np.nan)
    U = np.full_like(t, np.nan)
    spacings = None
    for c, (window, centres) in enumerate(zip(windows, centres_nm, strict=True)):
        grids = [refined(window, int(f)) for f in factors]
        spacings = [float(g["x"].values[1] - g["x"].values[0]) for g in grids]
        for b, basis in enumerate(bases):
            these = replace(basis, coulomb="fourier")
            for s, V in enumerate(grids):
                hp = hubbard_parameters(V, centres_nm=centres, material=material, settings=these)
                t[c, b, s], U[c, b, s] = hp.t_meV[0, 1], float(np.mean(hp.U_meV))
    ratio = (factors[-1] / factors[-2]) ** 2
    coarse = (factors[1] / factors[0]) ** 2
    reference = (ratio * t[:, 0, -1] - t[:, 0, -2]) / (ratio - 1)
    reference_coarse = (coarse * t[:, 0, 1] - t[:, 0, 0]) / (coarse - 1)
    data = {
        "t": t,
        "U": U,
        "t_rel_error": t / reference[:, None, None] - 1,
        "t_reference": reference,
        "t_reference_coarse": reference_coarse,
        "case": np.arange(len(windows)),
        "basis": ["grid"] + [f"lcho{n}" for n in n_shells] + ["default"],
        "spacing": np.asarray(spacings),
    }
    attrs = {
        "potential": "bicubic refinement of the Poisson-grid window; Poisson not refined",
        "default_method": settings.method,
        "default_n_shell": int(settings.n_shell),
        "default_fd_order": int(settings.fd_order),
    }
    return build_dataset(_VARIABLES, data, attrs=attrs)


_POISSON_VARIABLES = {
    "t": Variable(("case", "setting"), "meV", "hopping t of bond 0"),
    "U": Variable(("case", "setting"), "meV", "on-site U, mean over the dots (Fourier)"),
    "t_rel_error": Variable(
        ("case", "setting"), "1", "t / t_reference - 1 (t_reference: Poisson h, dz -> 0)"
    ),
    "t_reference": Variable(
        ("case",), "meV", "t with both Poisson spacings extrapolated to 0 (Richardson)"
    ),
    "lateral_share": Variable(
        ("case",), "1", "t_reference share of the lateral extrapolation, over t_reference"
    ),
    "dz_share": Variable(
        ("case",), "1", "t_reference share of the vertical extrapolation, over t_reference"
    ),
    "lateral_ratio": Variable(
        ("case",), "1", "(t - t(2 h)) / (t(h/2) - t): 4 for an O(h^2) error (nan: no 2 h)"
    ),
    "dz_ratio": Variable(
        ("case",), "1", "(t(dz/2) - t) / (t(dz/4) - t(dz/2)): 4 for an O(dz^2) error"
    ),
    "t_richardson": Variable(
        ("case",), "meV", "t of the unit potentials extrapolated from default, h/2, dz/2"
    ),
    "t_richardson_rel_error": Variable(
        ("case",), "1", "t_richardson / t_reference - 1 (poisson.richardson over the whole box)"
    ),
    "t_patch": Variable(
        ("case",), "meV", "t of the unit potentials extrapolated on the patch around the dots"
    ),
    "t_patch_rel_error": Variable(
        ("case",), "1", "t_patch / t_reference - 1 (poisson.richardson_margin_nm)"
    ),
    "poisson_spacing": Variable(("setting",), "nm", "lateral spacing of the Poisson grid"),
    "dz": Variable(("setting",), "nm", "vertical target spacing of the Poisson grid"),
    "n_nodes": Variable(("setting",), "1", "Poisson grid nodes"),
    "solve_seconds": Variable(("setting",), "s", "wall time of the setting's unit potentials"),
    "case": Variable(("case",), "1", "operating point (index)"),
    "setting": Variable(
        ("setting",), "1", "Poisson grid: default, h/2, 2h (lateral), dz/2, dz/4 (vertical)"
    ),
}


def poisson_convergence(
    rasterise: Callable[[int], GateDesign],
    stack: StackGrid,
    voltages: Sequence[Mapping[str, float]],
    *,
    refine: int,
    dz_nm: float,
    material: Material,
    settings: HubbardSettings = DEFAULT_SETTINGS,
    rtol: float = 1e-8,
    max_iter: int = 200,
    workers: int = 1,
    patch_margin_nm: float | None = None,
    log: Callable[[str], None] | None = None,
) -> xr.Dataset:
    """``t`` and ``U`` of each operating point on refined Poisson grids, against ``t_reference``.

    Parameters
    ----------
    rasterise
        ``rasterise(r)``: the design on its lateral grid refined ``r`` times
        (:func:`qdlib.layouts.design.build_design`); ``r = 1`` is the design grid, where ``t`` is
        computed.
    stack
        The design's vertical grid (target spacing ``dz_nm``); every cell is split in 2 and 4
        for ``dz/2`` and ``dz/4`` (:meth:`qdlib.layouts.heterostructure.StackGrid.refined`).
    voltages
        One gate-voltage mapping (V) per case.
    refine, dz_nm
        The configured Poisson grid (``poisson.lateral_refine``, ``heterostructure.dz_nm``);
        ``dz_nm`` only labels the settings.
    material, settings
        Units and the configured Hubbard settings; ``U`` is the Fourier quadrature.
    rtol, max_iter, workers
        Poisson solver settings (:func:`qdlib.electrostatics.unit_potentials.unit_potentials`).
    patch_margin_nm
        Also ``t_patch``: the Richardson extrapolation on the patch reaching this far beyond
        the dot centres (``poisson.richardson_margin_nm``).
    log
        Called with one line per solved setting.

    Raises
    ------
    qdlib.states.lcho.WellError
        A case holds no valid model on some grid (choose another operating point).
    """
    # setting -> (lateral refinement, vertical cell split)
    grids = {"default": (refine, 1), "h/2": (2 * refine, 1)}
    if refine % 2 == 0:
        grids["2h"] = (refine // 2, 1)
    grids |= {"dz/2": (refine, 2), "dz/4": (refine, 4)}
    nodes = rasterise(1)
    these = replace(settings, coulomb="fourier")

    def t_and_U(unit: xr.Dataset) -> np.ndarray:
        out = []
        for v in voltages:
            moved = potential_at_pitch(
                unit, v, centres_nm=nodes.dot_centres_nm, material=material,
                margin_nm=these.margin_nm,
            )
            hp = hubbard_parameters(
                moved.potential, centres_nm=moved.centres_nm, material=material, settings=these
            )
            out.append((hp.t_meV[0, 1], float(np.mean(hp.U_meV))))
        return np.asarray(out)

    t = np.full((len(voltages), len(grids)), np.nan)
    U = np.full_like(t, np.nan)
    seconds, n_nodes, spacing, units = [], [], [], {}
    for s, (name, (r, split)) in enumerate(grids.items()):
        start = time.perf_counter()
        fine, planes = rasterise(r), stack.refined(split)
        units[name] = unit_potentials_at(
            fine, planes, nodes.grid, rtol=rtol, max_iter=max_iter, workers=workers
        )
        seconds.append(time.perf_counter() - start)
        n_nodes.append(int(np.prod(fine.grid.shape)) * planes.nz)
        spacing.append(fine.grid.spacing_nm)
        t[:, s], U[:, s] = t_and_U(units[name]).T
        if log is not None:
            log(f"{name}: h = {spacing[-1]:g} nm, dz = {dz_nm / split:g} nm, {n_nodes[-1]} nodes, "
                f"{seconds[-1]:.1f} s, t = {np.round(t[:, s], 5).tolist()} meV")
    shares = _extrapolation(t, list(grids))
    reference = shares["t_reference"]
    t_richardson = t_and_U(extrapolated(units["default"], units["h/2"], units["dz/2"]))[:, 0]
    patch = {}
    if patch_margin_nm is not None:
        t_patch = t_and_U(richardson_unit_potentials(
            rasterise(refine), rasterise(2 * refine), stack, nodes.grid,
            margin_nm=patch_margin_nm, rtol=rtol, max_iter=max_iter, workers=workers,
        ))[:, 0]
        patch = {"t_patch": t_patch, "t_patch_rel_error": t_patch / reference - 1}
        if log is not None:
            log(f"patch ({patch_margin_nm:g} nm): t = {np.round(t_patch, 5).tolist()} meV")
    data = {
        "t": t,
        "U": U,
        "t_rel_error": t / reference[:, None] - 1,
        **shares,
        "t_richardson": t_richardson,
        "t_richardson_rel_error": t_richardson / reference - 1,
        **patch,
        "poisson_spacing": np.asarray(spacing),
        "dz": np.asarray([dz_nm / split for _, split in grids.values()]),
        "n_nodes": np.asarray(n_nodes),
        "solve_seconds": np.asarray(seconds),
        "case": np.arange(len(voltages)),
        "setting": list(grids),
    }
    attrs = {
        "grid_spacing_nm": float(nodes.grid.spacing_nm),
        "lateral_refine": int(refine),
        "dz_nm": float(dz_nm),
        "default_method": settings.method,
        "default_n_shell": int(settings.n_shell),
        "default_fd_order": int(settings.fd_order),
    }
    if patch_margin_nm is not None:
        attrs["patch_margin_nm"] = float(patch_margin_nm)
    return build_dataset(_POISSON_VARIABLES, data, attrs=attrs)


def _extrapolation(t: np.ndarray, settings: list[str]) -> dict[str, np.ndarray]:
    """The ``h, dz -> 0`` reference of :func:`poisson_convergence` from its ``(case,
    setting)`` table of ``t``: ``t_ref = t + (4/3)(t_{h/2} - t) + (t_{dz/4} + (t_{dz/4} -
    t_{dz/2})/3 - t)``, each part's share of it, and the refinement ratios (4 for
    ``O(h^2)``)."""
    col = {name: t[:, i] for i, name in enumerate(settings)}
    base = col["default"]
    lateral = 4.0 / 3.0 * (col["h/2"] - base)
    vertical = col["dz/4"] + (col["dz/4"] - col["dz/2"]) / 3.0 - base
    reference = base + lateral + vertical
    return {
        "t_reference": reference,
        "lateral_share": lateral / reference,
        "dz_share": vertical / reference,
        "lateral_ratio": (base - col["2h"]) / (col["h/2"] - base) if "2h" in col
        else np.nan * base,
        "dz_ratio": (col["dz/2"] - base) / (col["dz/4"] - col["dz/2"]),
    }
