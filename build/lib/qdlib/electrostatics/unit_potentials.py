"""Unit potentials of a design: one Poisson solve per gate, kept on the design's nodes.

:func:`unit_potentials` solves ``phi_g`` (gate ``g`` at 1 V, all others at 0) for every gate
of a :class:`~qdlib.electrostatics.poisson.PoissonProblem`, in parallel worker processes that
share one operator, and returns them at the 2DEG as a Dataset (``phi`` (gate, y, x) V/V,
``phi0``, residuals and iteration counts). :func:`unit_potentials_at` builds the problem of a
design on a finer Poisson grid and keeps the design's nodes (:func:`at_nodes_of`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import scipy.sparse.linalg  # noqa: F401 -- sp.linalg
import xarray as xr

from qdlib.electrostatics.poisson import Method, PoissonProblem, PoissonResult
from qdlib.io import Variable, build_dataset
from qdlib.layouts.gates import GateDesign, LateralGrid, subgrid_stride
from qdlib.layouts.heterostructure import StackGrid

# The variables of unit_potentials' dataset. The long names of phi_xz, n_iter and
# solve_seconds are completed per call (cut position, solver), see _unit_potential_table.
_UNIT_POTENTIAL_VARIABLES = {
    "phi": Variable(
        ("gate", "y", "x"),
        "V/V",
        "electrostatic potential at the 2DEG per volt on the gate (others at 0 V)",
    ),
    "phi0": Variable(
        ("y", "x"), "V", "zero-voltage background potential at the 2DEG (no fixed charge)"
    ),
    "phi_xz": Variable(("gate", "z", "x"), "V/V", "potential per volt on the vertical cut"),
    "residual": Variable(("gate",), "1", "final relative residual of the solve"),
    "n_iter": Variable(("gate",), "1", "iterations"),
    "solve_seconds": Variable(("gate",), "s", "wall time of the solve"),
    "gate": Variable(("gate",), "1", "gate name"),
    "y": Variable(("y",), "nm", "lateral position y"),
    "x": Variable(("x",), "nm", "lateral position x"),
    "z": Variable(("z",), "nm", "depth below the top of the stack"),
}


# One gate's solution: gate index, 2DEG plane, vertical cut, residual, iterations, seconds.
_GateSolution = tuple[int, np.ndarray, np.ndarray, float, int, float]


_SHARED_PROBLEM: PoissonProblem | None = None


def _solve_gate(args: tuple[int, str, float, int | None, int, int]) -> _GateSolution:
    """Worker: solve gate ``g`` at 1 V on the problem inherited from the parent process."""
    g, method, rtol, max_iter, k_2deg, j_cut = args
    problem = _SHARED_PROBLEM
    assert problem is not None
    res = problem.solve(
        np.eye(len(problem.design.names))[g], method=method, rtol=rtol, max_iter=max_iter
    )
    return g, res.phi[k_2deg], res.phi[:, j_cut, :], res.residual, res.n_iter, res.seconds


def unit_potentials(
    problem: PoissonProblem,
    *,
    rtol: float = 1e-8,
    max_iter: int | None = None,
    cut_y_nm: float | None = None,
    workers: int = 1,
    progress: bool = False,
    method: Method = "gmg",
) -> xr.Dataset:
    """Solve every gate at 1 V (others 0 V) and return the fields at the 2DEG.

    ``method="gmg"`` (default) solves all gates together with
    :meth:`PoissonProblem.solve_many`, its kernels on ``workers`` threads (the fields do
    not depend on the thread count, bit for bit). ``"amg"`` and ``"sor"`` solve gate by
    gate; with ``workers > 1`` in forked processes that share the operator and its
    hierarchy (built once, before forking) copy-on-write.

    Returns
    -------
    xarray.Dataset
        ``phi`` (gate, y, x) in V per V at the 2DEG plane; ``phi0`` (y, x) the zero-voltage
        background (zero: no fixed charge is modelled); ``phi_xz`` (gate, z, x) the vertical
        cut at ``y = cut_y_nm`` (default: the dots' mean y); solver diagnostics per gate.
        ``V(Z) = q (phi0 + sum_g Z_g phi_g)`` for any voltages ``Z``.
    """
    j_cut = _cut_index(problem, cut_y_nm)
    if method == "gmg":
        fields = _solve_batched(problem, rtol, max_iter, workers, progress)
        solutions = _gate_solutions(problem, fields, j_cut)
    else:
        solutions = _solve_units_by_gate(problem, method, rtol, max_iter, j_cut, workers, progress)
    return _unit_potential_dataset(problem, solutions, j_cut, method)


def unit_potentials_at(
    design: GateDesign,
    stack: StackGrid,
    nodes: LateralGrid,
    *,
    rtol: float = 1e-8,
    max_iter: int | None = None,
    workers: int = 1,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> xr.Dataset:
    """:func:`unit_potentials` of ``design`` (rasterised on its Poisson grid) over ``stack``,
    kept at the nodes of ``nodes`` (:func:`at_nodes_of`); ``log`` gets the operator's size and
    each gate's iterations and residual."""
    return unit_potentials_logged(
        design, stack, nodes, rtol=rtol, max_iter=max_iter, workers=workers,
        progress=progress, log=log,
    )[0]


def unit_potentials_logged(
    design: GateDesign,
    stack: StackGrid,
    nodes: LateralGrid,
    *,
    rtol: float,
    max_iter: int | None,
    workers: int,
    progress: bool,
    log: Callable[[str], None] | None,
) -> tuple[xr.Dataset, list[PoissonResult]]:
    """:func:`unit_potentials_at`, also returning each gate's whole field."""
    start = time.perf_counter()
    problem = PoissonProblem(design, stack)
    if log is not None:
        log(f"operator: {problem.A.shape[0]} free nodes, {problem.A.nnz} non-zeros "
            f"(h = {design.grid.spacing_nm:g} nm, {stack.nz} planes; "
            f"{time.perf_counter() - start:.1f} s)")
    j_cut = _cut_index(problem, None)
    fields = _solve_batched(problem, rtol, max_iter, workers, progress)
    ds = _unit_potential_dataset(problem, _gate_solutions(problem, fields, j_cut), j_cut, "gmg")
    if log is not None:
        for gate, n, r in zip(ds.gate.values, ds.n_iter.values, ds.residual.values, strict=True):
            log(f"gate {gate}: {n} CG iterations, relative residual {r:.2e}")
        log(f"all unit potentials in {time.perf_counter() - start:.1f} s")
    return at_nodes_of(ds, nodes), fields


def at_nodes_of(units: xr.Dataset, grid: LateralGrid) -> xr.Dataset:
    """Unit potentials solved on a finer Poisson grid, sampled at the nodes of ``grid``.

    ``grid`` is the design's lateral grid and the Poisson grid holds each of its nodes
    (``poisson.lateral_refine``, :func:`qdlib.layouts.design.lateral_grid`): sampling, not
    averaging, keeps ``phi`` the solution at those points, O(h_Poisson^2) accurate. The
    Schrodinger stage needs no finer lateral sampling: ``phi`` varies on the 30 nm depth of
    the 2DEG, and t converges in the Schrodinger spacing at 5 nm (``docs/design.md``). The
    attribute ``poisson_spacing_nm`` records the solve's spacing.
    """
    fine = LateralGrid(x_nm=units["x"].values.astype(float), y_nm=units["y"].values.astype(float))
    r = subgrid_stride(fine, grid)
    out = units.isel(x=slice(None, None, r), y=slice(None, None, r))
    out = out.assign_coords(x=grid.x_nm, y=grid.y_nm)
    for name in ("x", "y"):
        out[name].attrs = units[name].attrs
    out.attrs = {**units.attrs, "poisson_spacing_nm": fine.spacing_nm}
    return out


def _cut_index(problem: PoissonProblem, cut_y_nm: float | None) -> int:
    """Row of the lateral grid nearest ``cut_y_nm`` (default: the dots' mean y, else 0)."""
    if cut_y_nm is None:
        centres = problem.design.dot_centres_nm
        cut_y_nm = float(np.mean(centres[:, 1])) if len(centres) else 0.0
    return int(np.argmin(np.abs(problem.design.grid.y_nm - cut_y_nm)))


def _solve_batched(
    problem: PoissonProblem, rtol: float, max_iter: int | None, threads: int, progress: bool
) -> list[PoissonResult]:
    """All gates at 1 V as one block of right-hand sides (``gmg``)."""
    from tqdm.auto import tqdm

    n_gates = len(problem.design.names)
    with tqdm(total=n_gates, desc="Poisson: unit potentials", disable=not progress) as bar:
        solved = problem.solve_many(np.eye(n_gates), rtol=rtol, max_iter=max_iter, threads=threads)
        bar.update(n_gates)
    return solved


def _gate_solutions(
    problem: PoissonProblem, solved: list[PoissonResult], j_cut: int
) -> list[_GateSolution]:
    k = problem.stack.k_2deg
    return [
        (g, res.phi[k], res.phi[:, j_cut, :], res.residual, res.n_iter, res.seconds)
        for g, res in enumerate(solved)
    ]


def _solve_units_by_gate(
    problem: PoissonProblem,
    method: Method,
    rtol: float,
    max_iter: int | None,
    j_cut: int,
    workers: int,
    progress: bool,
) -> list[_GateSolution]:
    """Gate by gate (``amg``, ``sor``); with ``workers > 1`` in forked processes."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    global _SHARED_PROBLEM
    n_gates = len(problem.design.names)
    jobs = [(g, method, rtol, max_iter, problem.stack.k_2deg, j_cut) for g in range(n_gates)]
    if method == "amg":
        problem.amg  # noqa: B018 -- build the hierarchy once, before any fork
    _SHARED_PROBLEM = problem
    try:
        if workers > 1 and n_gates > 1:
            with ProcessPoolExecutor(
                max_workers=min(workers, n_gates), mp_context=mp.get_context("fork")
            ) as pool:
                return list(
                    tqdm(
                        pool.map(_solve_gate, jobs),
                        total=n_gates,
                        desc="Poisson: unit potentials",
                        disable=not progress,
                    )
                )
        return [
            _solve_gate(job)
            for job in tqdm(jobs, desc="Poisson: unit potentials", disable=not progress)
        ]
    finally:
        _SHARED_PROBLEM = None


def _unit_potential_dataset(
    problem: PoissonProblem, solutions: list[_GateSolution], j_cut: int, method: Method
) -> xr.Dataset:
    """The dataset of :func:`unit_potentials` from the per-gate solutions."""
    design, stack = problem.design, problem.stack
    grid = design.grid
    n_gates = len(design.names)
    plane = np.empty((n_gates, *grid.shape))
    cut = np.empty((n_gates, stack.nz, grid.x_nm.size))
    residual = np.empty(n_gates)
    n_iter = np.empty(n_gates, dtype=np.int64)
    seconds = np.empty(n_gates)
    for g, p, c, r, n, s in solutions:
        plane[g], cut[g], residual[g], n_iter[g], seconds[g] = p, c, r, n, s
    data = {
        "phi": plane,
        "phi0": np.zeros(grid.shape),
        "phi_xz": cut,
        "residual": residual,
        "n_iter": n_iter,
        "solve_seconds": seconds,
        "gate": list(design.names),
        "y": grid.y_nm,
        "x": grid.x_nm,
        "z": stack.z_nm,
    }
    cut_y_nm = float(grid.y_nm[j_cut])
    attrs = {"two_deg_depth_nm": float(stack.z_nm[stack.k_2deg]), "cut_y_nm": cut_y_nm}
    return build_dataset(_unit_potential_table(cut_y_nm, method), data, attrs=attrs)


def _unit_potential_table(cut_y_nm: float, method: Method) -> dict[str, Variable]:
    """:data:`_UNIT_POTENTIAL_VARIABLES` with the long names naming the cut and the solver."""
    table = _UNIT_POTENTIAL_VARIABLES
    sweeps = "red-black sweeps" if method == "sor" else "CG iterations"
    share = " (its share of the batched solve)" if method == "gmg" else ""
    return {
        **table,
        "phi_xz": replace(
            table["phi_xz"], long_name=f"{table['phi_xz'].long_name} y = {cut_y_nm:.1f} nm"
        ),
        "n_iter": replace(
            table["n_iter"], long_name=f"{table['n_iter'].long_name} ({method}: {sweeps})"
        ),
        "solve_seconds": replace(
            table["solve_seconds"], long_name=table["solve_seconds"].long_name + share
        ),
    }
