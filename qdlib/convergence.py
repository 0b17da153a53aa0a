"""How converged t is: the Schrodinger grid and the LCHO basis at a fixed potential.

For an operating point's window potential ``V`` (on the Poisson grid, spacing ``h0``),
:func:`t_convergence` refines ``V`` by a bicubic spline to spacings ``h0, h0/2, h0/4`` and computes
``t`` on each with the 5-point grid Hamiltonian, with 5-point LCHO at several ``n_shell`` and with
the configured settings (basis ``default``: method, ``n_shell`` and ``fd_order`` of the ``hubbard``
block). The reference is the Richardson extrapolation of the grid method's two finest spacings,
``t_ref = (4 t(h/2) - t(h)) / 3`` for its O(h^2) error; the extrapolation from the two coarsest is
kept beside it (``t_reference_coarse``), and their agreement says whether the O(h^2) law holds. The
potential itself (the Poisson spacing) is not refined here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy.interpolate import RectBivariateSpline

from qdlib.hubbard import DEFAULT_SETTINGS, HubbardSettings, hubbard_parameters
from qdlib.io import Variable, build_dataset
from qdlib.material import Material

__all__ = ["refined", "t_convergence"]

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
        Window potentials (meV), one per case (:func:`qdlib.hubbard.potential_at_pitch`).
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
    qdlib.hubbard.WellError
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
