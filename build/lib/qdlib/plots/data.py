"""What the paper's figures show: the computations they need beyond the stored results.

Figs. 1 and 2 draw a little more than the workflow's datasets hold: the carrier potential along a
cut for many voltage vectors, the single-particle levels of a chosen potential, the SVM verdict on a
voltage plane, the BO loss on a plane or along a line, a Gaussian-process refit to a study's trials.
The functions here compute them from numpy arrays and xarray datasets and return
:class:`xarray.Dataset` / :class:`xarray.DataArray` objects with units, or plain values;
:mod:`qdlib.plots.figures` draws them. What the tuning's figures (5, 6, 8, samplers, lattices) need
is in :mod:`qdlib.plots.tuning_data`. Nothing here reads or writes files or draws, so all of it is
testable without a canvas.
"""

from __future__ import annotations

import itertools
import logging
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.material import Material
from qdlib.states.schrodinger import solve_states
from qdlib.states.svm import VoltageFilter, train_test_rows
from qdlib.tuning.loss import PENALTY, Evaluation, loss

__all__ = [
    "GP_DESCRIPTION",
    "HeldOut",
    "ReferencePotential",
    "TwoDotWindow",
    "classification_categories",
    "dot_axis_cut",
    "fig2_data",
    "gp_line",
    "held_out_verdicts",
    "levels_on_cut",
    "loss_scan",
    "minima_row",
    "pick_accepted_sample",
    "potential_cuts",
    "reference_potential",
    "reference_voltages",
    "svm_plane",
]

_log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# Building blocks: cuts, verdicts, losses and levels
# ---------------------------------------------------------------------------------------------

GP_DESCRIPTION = (
    "GP refit with scikit-learn (Matern-5/2 ARD + white noise, X scaled to the box), "
    "not Optuna's own GP"
)
"""What :func:`gp_line` fits; the figure says it."""


def reference_voltages(
    window: Sequence[str],
    table_V: Mapping[str, float] | None,
    trainset: xr.Dataset,
    *,
    label: str = "strict",
) -> tuple[dict[str, float], str]:
    """A sample voltage vector of the window gates and where it comes from.

    The design's table voltages when configured (the point of the Hubbard tables), else the
    first accepted training sample, else the first training sample.

    Returns
    -------
    voltages, origin
        Window gate -> V, and a few words naming the source for titles.
    """
    if table_V:
        return {g: float(table_V[g]) for g in window}, "tables.voltages_V"
    accepted = np.flatnonzero(trainset[f"label_{label}"].values == 1)
    row = int(accepted[0]) if accepted.size else 0
    origin = f"training sample {row}" + ("" if accepted.size else " (none accepted)")
    sample = trainset["voltage"].isel(sample=row)
    return {g: float(sample.sel(gate=g)) for g in window}, origin


def minima_row(potential: xr.DataArray, centres_nm: ArrayLike, *, radius_nm: float = 50.0) -> float:
    """``y`` (nm) of the grid row through the dots' potential minima.

    For each dot the lowest node within ``radius_nm`` of its centre; the row nearest the mean
    ``y`` of those minima (the dots' mean ``y`` when a disc holds no node).
    """
    c = np.asarray(centres_nm, dtype=float)
    x, y = potential["x"].values, potential["y"].values
    V = potential.transpose("y", "x").values
    X, Y = np.meshgrid(x, y)
    ys = []
    for cx, cy in c:
        disc = (X - cx) ** 2 + (Y - cy) ** 2 <= radius_nm**2
        if disc.any():
            flat = np.flatnonzero(disc)
            ys.append(Y.ravel()[flat[np.argmin(V.ravel()[flat])]])
        else:
            ys.append(cy)
    return float(y[np.argmin(np.abs(y - np.mean(ys)))])


def potential_cuts(
    unit: xr.Dataset,
    voltages: ArrayLike,
    gates: Sequence[str],
    *,
    fixed_V: Mapping[str, float],
    y_nm: float,
    material: Material,
    x_range_nm: tuple[float, float] | None = None,
) -> xr.DataArray:
    """Carrier potential energy along ``y = y_nm`` for many voltage vectors (meV).

    ``V = q (phi_0 + sum_g Z_g phi_g)`` on the grid row nearest ``y_nm``, as
    :func:`qdlib.electrostatics.potential.potential_energy_meV` but for a whole ``(sample, gate)``
    matrix.

    Parameters
    ----------
    unit
        Unit potentials ``phi`` (gate, y, x) V/V, ``phi0`` (y, x) V.
    voltages
        ``(n, len(gates))`` voltages (V) of ``gates``.
    gates
        Names of the voltage columns; every other gate of ``unit`` takes ``fixed_V`` (0 V if
        absent).
    fixed_V
        Voltages of the gates outside ``gates`` (V).
    y_nm
        Cut position (nm).
    material
        Fixes the carrier sign.
    x_range_nm
        Keep ``x`` in this closed range (nm); default the whole row.

    Returns
    -------
    xarray.DataArray
        ``V`` (sample, x) in meV.
    """
    Z = np.atleast_2d(np.asarray(voltages, dtype=float))
    names = [str(g) for g in unit["gate"].values]
    if Z.shape[1] != len(gates):
        raise ValueError(f"voltages have {Z.shape[1]} columns for {len(gates)} gates")
    row = unit.sel(y=y_nm, method="nearest")
    x = row["x"].values
    keep = np.ones(x.size, bool) if x_range_nm is None else (
        (x >= x_range_nm[0]) & (x <= x_range_nm[1]))
    phi = row["phi"].transpose("gate", "x").values[:, keep]
    base = row["phi0"].values[keep] + sum(
        float(fixed_V.get(g, 0.0)) * phi[k] for k, g in enumerate(names) if g not in gates
    )
    cols = [names.index(g) for g in gates]
    V = material.charge_sign * 1e3 * (base[None, :] + Z @ phi[cols])
    return xr.DataArray(
        V,
        dims=("sample", "x"),
        coords={"x": ("x", x[keep], {"units": "nm", "long_name": "position x"})},
        attrs={"units": "meV", "long_name": f"carrier potential energy at y = {float(row.y):g} nm",
               "y_nm": float(row.y)},
    )


def classification_categories(y_true: ArrayLike, y_pred: ArrayLike) -> np.ndarray:
    """``"TN"``, ``"TP"``, ``"FP"`` or ``"FN"`` for each (true, predicted) 0/1 label pair."""
    t, p = np.asarray(y_true).astype(bool), np.asarray(y_pred).astype(bool)
    return np.where(t, np.where(p, "TP", "FN"), np.where(p, "FP", "TN"))


def pick_accepted_sample(y_true: ArrayLike, y_pred: ArrayLike, decision: ArrayLike) -> int:
    """Index of the most confidently correct accepted sample (the SVM planes pass through it).

    The true positive with the largest decision value; failing that the truly accepted sample
    with the largest one; failing that the sample with the largest decision value.
    """
    t, p = np.asarray(y_true).astype(bool), np.asarray(y_pred).astype(bool)
    d = np.asarray(decision, dtype=float)
    for mask in (t & p, t, np.ones_like(t)):
        if mask.any():
            rows = np.flatnonzero(mask)
            return int(rows[np.argmax(d[rows])])
    raise ValueError("no samples to pick from")


def svm_plane(
    model: VoltageFilter,
    base_V: Mapping[str, float],
    x_gate: str,
    y_gate: str,
    bounds_V: tuple[float, float],
    *,
    n: int = 121,
) -> xr.DataArray:
    """SVM decision value on the ``(x_gate, y_gate)`` voltage plane through ``base_V``.

    Parameters
    ----------
    model
        The fitted filter; ``base_V`` must name its gates.
    base_V
        Voltages (V) of the filter's gates; the two scanned ones are replaced.
    x_gate, y_gate
        Scanned gates.
    bounds_V
        Scan range of both (V).
    n
        Points along each axis.

    Returns
    -------
    xarray.DataArray
        Decision value (> 0: accepted), dims ``(y_gate, x_gate)`` with coordinates in V;
        ``attrs["base_V"]`` holds the base point.
    """
    gates = list(model.gates_)
    v = np.linspace(*bounds_V, n)
    gx, gy = np.meshgrid(v, v)
    X = np.tile([float(base_V[g]) for g in gates], (gx.size, 1))
    X[:, gates.index(x_gate)] = gx.ravel()
    X[:, gates.index(y_gate)] = gy.ravel()
    d = model.decision_function(X, gates=gates).reshape(gx.shape)
    return xr.DataArray(
        d,
        dims=(y_gate, x_gate),
        coords={g: (g, v, {"units": "V", "long_name": f"voltage of {g}"})
                for g in (x_gate, y_gate)},
        attrs={"units": "1", "long_name": "SVM decision value (> 0: accepted)",
               "base_V": {g: float(base_V[g]) for g in gates}},
    )


def loss_scan(
    evaluate: Callable[[np.ndarray, float], Evaluation],
    base_V: ArrayLike,
    gates: Sequence[str],
    pitch_nm: float,
    t_target_meV: float,
    scan: Mapping[str, ArrayLike],
    *,
    bond: int = 0,
) -> xr.Dataset:
    """BO loss and verdict on a grid of one or two scanned gates through ``base_V``.

    The loss is the study's: ``|log10((|t/t~| + 1)/2)|`` (:func:`qdlib.tuning.loss.loss`) where
    ``evaluate`` accepts, :data:`qdlib.tuning.loss.PENALTY` where it rejects.

    Parameters
    ----------
    evaluate
        ``evaluate(voltages_V, pitch_nm) -> Evaluation``, e.g. the study's
        :class:`qdlib.tuning.physics.TwoDotObjective`.
    base_V
        Voltages (V) of ``gates``, in that order.
    gates
        Names of the voltage vector's entries.
    pitch_nm
        Dot pitch held fixed (nm).
    t_target_meV
        Target ``|t|`` of ``bond`` (meV).
    scan
        Scanned gate -> voltages (V); the dims of the result, in this order.
    bond
        Bond whose ``t`` enters the loss.

    Returns
    -------
    xarray.Dataset
        ``loss`` (1), ``accepted`` (0/1) and ``abs_t`` (meV, NaN where rejected) over the
        scanned gates; attrs ``base_V``, ``pitch_nm``, ``t_target_meV``.
    """
    base = np.asarray(base_V, dtype=float)
    names = list(scan)
    axes = [np.asarray(scan[g], dtype=float) for g in names]
    shape = tuple(a.size for a in axes)
    f, ok, t = np.full(shape, PENALTY), np.zeros(shape, np.int8), np.full(shape, np.nan)
    for idx in np.ndindex(*shape):
        z = base.copy()
        for g, a, i in zip(names, axes, idx, strict=True):
            z[list(gates).index(g)] = a[i]
        ev = evaluate(z, pitch_nm)
        if ev.accepted:
            ok[idx], t[idx] = 1, abs(ev.t_meV[bond])
            f[idx] = loss(t[idx], t_target_meV)
    coords = {g: (g, a, {"units": "V", "long_name": f"voltage of {g}"})
              for g, a in zip(names, axes, strict=True)}
    return xr.Dataset(
        {
            "loss": (names, f, {"units": "1", "long_name": "BO loss f"}),
            "accepted": (names, ok, {"units": "1", "long_name": "accepted (0/1)"}),
            "abs_t": (names, t, {"units": "meV", "long_name": "|t|"}),
        },
        coords=coords,
        attrs={"base_V": dict(zip(gates, base.tolist(), strict=True)),
               "pitch_nm": float(pitch_nm), "t_target_meV": float(t_target_meV)},
    )


def gp_line(
    study: xr.Dataset, gate: str, values_V: ArrayLike, *, trial: int, seed: int = 0
) -> xr.Dataset:
    """Posterior of a GP refitted to a study's losses, along one gate through one trial.

    A scikit-learn :class:`~sklearn.gaussian_process.GaussianProcessRegressor` with a constant
    times Matern-5/2 kernel (one length scale per input) plus white noise, on ``X = (voltages,
    pitch)`` scaled to the study's box ``[0, 1]^d`` and standardised losses, hyperparameters by
    maximum likelihood. Optuna's ``GPSampler`` fits the same kind of model, but its internals
    are private, so this is a refit (:data:`GP_DESCRIPTION`), not the sampler's GP.

    Parameters
    ----------
    study
        A study dataset (``voltage`` (trial, gate), ``pitch``, ``loss``, bounds).
    gate
        The gate varied along the line.
    values_V
        Its voltages (V).
    trial
        Optuna number of the trial the line passes through.
    seed
        Seeds the optimiser restarts.

    Returns
    -------
    xarray.Dataset
        ``gp_mean`` and ``gp_sd`` (1) over ``gate``; attrs ``kernel`` (fitted) and
        ``n_trials``.
    """
    low = np.append(study["voltage_low"].values, float(study["pitch_low"]))
    high = np.append(study["voltage_high"].values, float(study["pitch_high"]))
    X = np.column_stack([study["voltage"].transpose("trial", "gate").values,
                         study["pitch"].values])
    if high[-1] == low[-1]:  # a fixed pitch is no input of the model
        X, low, high = X[:, :-1], low[:-1], high[:-1]
    y = study["loss"].values
    d = X.shape[1]
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(
        length_scale=np.full(d, 0.3), length_scale_bounds=(1e-2, 1e2), nu=2.5
    ) + WhiteKernel(1e-4, (1e-8, 1e0))
    gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=3,
                                  random_state=seed)
    # A few dozen trials put some length scales at their bounds: harmless for a picture.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit((X - low) / (high - low), y)
    v = np.asarray(values_V, dtype=float)
    centre = np.append(study["voltage"].sel(trial=trial).values,
                       float(study["pitch"].sel(trial=trial)))[: X.shape[1]]
    line = np.tile(centre, (v.size, 1))
    line[:, list(study["gate"].values).index(gate)] = v
    mean, sd = gp.predict((line - low) / (high - low), return_std=True)
    coord = {gate: (gate, v, {"units": "V", "long_name": f"voltage of {gate}"})}
    return xr.Dataset(
        {"gp_mean": (gate, mean, {"units": "1", "long_name": "GP posterior mean of the loss"}),
         "gp_sd": (gate, sd, {"units": "1", "long_name": "GP posterior standard deviation"})},
        coords=coord,
        attrs={"kernel": str(gp.kernel_), "n_trials": len(y)},
    )


def levels_on_cut(
    potential: xr.DataArray,
    centres_nm: ArrayLike,
    *,
    material: Material,
    n_states: int = 6,
    radius_nm: float = 50.0,
) -> xr.Dataset:
    """Potential along the row through the minima and the lowest levels, split by dot.

    Solves the 2D window (:func:`qdlib.states.schrodinger.solve_states`) and attributes each state
    to the dots: the share of its density in each dot's strip (the plane split at the midpoints
    between consecutive centres), so that a level can be drawn in the well(s) it lives in.

    Parameters
    ----------
    potential
        Windowed carrier potential energy (meV), dims ``("y", "x")`` in nm.
    centres_nm
        ``(N, 2)`` dot centres (nm), increasing in ``x``.
    material
        Effective mass (and units) of the carrier.
    n_states
        Number of levels.
    radius_nm
        Disc around each centre searched for its minimum (see :func:`minima_row`).

    Returns
    -------
    xarray.Dataset
        ``V`` (x) meV along ``y = attrs["y_nm"]``; ``energy`` (level) meV; ``share`` (level,
        dot) of each state's density; ``centre_x`` (dot) nm.
    """
    c = np.asarray(centres_nm, dtype=float)
    res = solve_states(potential, material=material, n_states=n_states)
    y_cut = minima_row(potential, c, radius_nm=radius_nm)
    x = res.x_nm
    edges = np.concatenate([[-np.inf], 0.5 * (c[1:, 0] + c[:-1, 0]), [np.inf]])
    density = (res.states**2).sum(axis=1)  # (state, x): integrate over y
    share = np.stack([density[:, (x >= lo) & (x < hi)].sum(axis=1)
                      for lo, hi in itertools.pairwise(edges)], axis=1)
    share /= share.sum(axis=1, keepdims=True)
    return xr.Dataset(
        {
            "V": ("x", potential.transpose("y", "x").sel(y=y_cut).values,
                  {"units": "meV", "long_name": "carrier potential energy"}),
            "energy": ("level", res.energies_meV, {"units": "meV", "long_name": "level"}),
            "share": (("level", "dot"), share,
                      {"units": "1", "long_name": "share of the state's density in the dot"}),
            "centre_x": ("dot", c[:, 0], {"units": "nm", "long_name": "dot centre x"}),
        },
        coords={"x": ("x", x, {"units": "nm", "long_name": "position x"}),
                "level": ("level", np.arange(n_states), {"units": "1", "long_name": "level"}),
                "dot": ("dot", np.arange(len(c)), {"units": "1", "long_name": "dot"})},
        attrs={"y_nm": y_cut},
    )


# ---------------------------------------------------------------------------------------------
# What each figure shows, from the workflow's datasets
# ---------------------------------------------------------------------------------------------


class TwoDotWindow(NamedTuple):
    """The five gates of a two-dot window in their order along the dot axis: B P B P B.

    ``TwoDotWindow(*window)`` names the gates of a :func:`qdlib.layouts.design.window_spec` window.
    """

    b0: str
    p0: str
    b1: str
    p1: str
    b2: str


class ReferencePotential(NamedTuple):
    """A design's carrier potential at its reference voltages (:func:`reference_potential`)."""

    voltages_V: dict[str, float]
    """Every gate's voltage (V), the window gates first (Fig. 1 shows those in its titles)."""
    potential: xr.DataArray
    """Carrier potential energy (meV), dims ``("y", "x")`` in nm."""
    origin: str
    """Where the window voltages come from, for the log (see :func:`reference_voltages`)."""


def reference_potential(
    unit: xr.Dataset,
    trainset: xr.Dataset,
    *,
    window: Sequence[str],
    fixed_V: Mapping[str, float],
    table_V: Mapping[str, float] | None,
    material: Material,
    label: str = "strict",
) -> ReferencePotential:
    """The potential Fig. 1 shows for a design: the window at :func:`reference_voltages`.

    ``V = q (phi_0 + sum_g Z_g phi_g)``
    (:func:`qdlib.electrostatics.potential.potential_energy_meV`) with the
    window gates at the table or training-sample voltages and every other gate at ``fixed_V``.
    """
    window_V, origin = reference_voltages(window, table_V, trainset, label=label)
    voltages = {**window_V, **fixed_V}
    return ReferencePotential(
        voltages, potential_energy_meV(unit, voltages, material=material), origin
    )


class HeldOut(NamedTuple):
    """The SVM's verdicts on the held-out samples of its training set."""

    gates: list[str]
    """The filter's gates, the columns of ``voltages_V``."""
    voltages_V: np.ndarray
    """``(n, len(gates))`` voltages (V)."""
    y_true: np.ndarray
    """``(n,)`` labels, 1 for accepted."""
    y_pred: np.ndarray
    """``(n,)`` the filter's labels."""
    decision: np.ndarray
    """``(n,)`` the filter's decision values (> 0: accepted)."""


def held_out_verdicts(
    trainset: xr.Dataset, model: VoltageFilter, *, label: str, test_fraction: float, seed: int
) -> HeldOut:
    """The samples the filter was not trained on and its verdicts on them.

    The split is :func:`qdlib.states.svm.train_test_rows` with the labels, ``test_fraction`` and
    ``seed`` of the ``svm`` rule, so that Fig. 2 shows exactly the held-out samples its
    metrics are computed on.
    """
    gates = list(model.gates_)
    X = trainset["voltage"].sel(gate=gates).transpose("sample", "gate").values
    y = trainset[f"label_{label}"].values
    _, test = train_test_rows(y, test_fraction, seed)
    X, y = X[test], y[test]
    return HeldOut(gates, X, y, model.predict(X, gates=gates),
                   model.decision_function(X, gates=gates))


def dot_axis_cut(centres_nm: ArrayLike, margin_nm: float) -> tuple[float, tuple[float, float]]:
    """The line along the dots on which Fig. 2 cuts the potential.

    Returns
    -------
    y_nm, x_range_nm
        The dots' mean ``y`` (nm), and ``x`` from ``margin_nm`` before the first centre to
        ``margin_nm`` beyond the last (nm): the training window's extent along the dot axis.
    """
    c = np.asarray(centres_nm, dtype=float)
    return float(np.mean(c[:, 1])), (c[:, 0].min() - margin_nm, c[:, 0].max() + margin_nm)


def fig2_data(
    unit: xr.Dataset,
    centres_nm: ArrayLike,
    trainset: xr.Dataset,
    model: VoltageFilter,
    *,
    window: Sequence[str],
    fixed_V: Mapping[str, float],
    label: str,
    test_fraction: float,
    seed: int,
    margin_nm: float,
    bounds_V: tuple[float, float],
    material: Material,
) -> tuple[xr.DataArray, list[xr.DataArray]]:
    """The held-out potential cuts and the two SVM voltage planes of Fig. 2.

    Parameters
    ----------
    unit, centres_nm
        Unit potentials and ``(N, 2)`` dot centres (nm) of the design.
    trainset, model, label, test_fraction, seed
        The training set, the fitted filter and the ``svm`` rule's split
        (:func:`held_out_verdicts`).
    window, fixed_V
        The two-dot window (B P B P B) and the voltages (V) of every other gate.
    margin_nm
        The training window's margin beyond the outer dots (nm; :func:`dot_axis_cut`).
    bounds_V
        Scan range of the planes (V): the training box.
    material
        Fixes the carrier sign.

    Returns
    -------
    cuts
        :func:`potential_cuts` (sample, x) in meV of the held-out samples along
        :func:`dot_axis_cut`, with their :func:`classification_categories` as coordinate
        ``category``.
    planes
        :func:`svm_plane` on the ``P0``-``P1`` and ``P0``-``B1`` planes through the sample
        :func:`pick_accepted_sample` picks.
    """
    held = held_out_verdicts(trainset, model, label=label, test_fraction=test_fraction,
                             seed=seed)
    y_nm, x_range_nm = dot_axis_cut(centres_nm, margin_nm)
    cuts = potential_cuts(
        unit, held.voltages_V, held.gates, fixed_V=fixed_V, y_nm=y_nm, material=material,
        x_range_nm=x_range_nm,
    ).assign_coords(category=("sample", classification_categories(held.y_true, held.y_pred)))
    base = held.voltages_V[pick_accepted_sample(held.y_true, held.y_pred, held.decision)]
    base_V = dict(zip(held.gates, base.tolist(), strict=True))
    w = TwoDotWindow(*window)
    planes = [svm_plane(model, base_V, w.p0, w.p1, bounds_V),
              svm_plane(model, base_V, w.p0, w.b1, bounds_V)]
    return cuts, planes


# ---------------------------------------------------------------------------------------------
# Arrays: the lattice table's point
# ---------------------------------------------------------------------------------------------


