"""Poisson benchmark: AMG-preconditioned CG against red-black SOR on the paper grid.

The paper's grid (150 x 150 x 127 nodes: 4 nm laterally, 1 nm vertically) with the model
design (5 gates). Both solvers reach the same relative residual ||b - A x|| / ||b|| = 1e-8.
Prints seconds per gate, the ratio, the wall time for all unit potentials and peak memory.

    python benchmarks/poisson.py                  # paper grid (~5 min, SOR dominates)
    python benchmarks/poisson.py --grid default   # config/config.yaml's grid (h 5, dz 2)
    python benchmarks/poisson.py --grid quick     # 75 x 75 x 64 nodes, for a smoke run
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from qdlib.gates import LateralGrid, model_design
from qdlib.heterostructure import Heterostructure, Layer
from qdlib.poisson import PoissonProblem, unit_potentials


def peak_rss_gb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1e6  # ru_maxrss is in kB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", choices=["paper", "default", "quick"], default="paper")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    # (lateral spacing, box, vertical spacing, substrate thickness), nm
    h, size, dz, well = {
        "paper": (4.0, (596.0, 596.0), 1.0, 56.0),
        "default": (5.0, (600.0, 400.0), 2.0, 130.0),
        "quick": (8.0, (592.0, 592.0), 2.0, 56.0),
    }[args.grid]

    start = time.perf_counter()
    grid = LateralGrid.from_size(h, size)
    design = model_design(grid)
    layers = (Layer("vacuum", 30, 1.0), Layer("gates", 10, 10.0), Layer("spacer", 30, 10.0),
              Layer("well", well, 16.0))
    stack = Heterostructure(layers, "gates", 70.0).grid(dz)
    problem = PoissonProblem(design, stack)
    t_assemble = time.perf_counter() - start
    problem.amg  # noqa: B018
    t_setup = time.perf_counter() - start - t_assemble
    ds = unit_potentials(problem, rtol=args.rtol, workers=args.workers)
    t_all = time.perf_counter() - start
    n_gates = len(design.names)
    print(f"grid {grid.x_nm.size} x {grid.y_nm.size} x {stack.nz} nodes, "
          f"{problem.A.shape[0]:,} unknowns, {n_gates} gates, rtol {args.rtol:g}")
    print(f"assembly {t_assemble:.1f} s, AMG set-up {t_setup:.1f} s")
    print(f"AMG-CG per gate: {ds.solve_seconds.values.mean():.2f} s "
          f"({ds.n_iter.values.mean():.0f} iterations)")
    print(f"all {n_gates} unit potentials ({args.workers} workers), everything included: "
          f"{t_all:.1f} s")

    # SOR on the most demanding gate (the middle barrier), same operator and tolerance.
    Z = np.eye(n_gates)[design.index("B1")]
    t0 = time.perf_counter()
    rho = problem.jacobi_spectral_radius()
    omega = 2.0 / (1.0 + np.sqrt(1.0 - rho * rho))
    t_omega = time.perf_counter() - t0
    sor = problem.solve(Z, method="sor", rtol=args.rtol, omega=omega, max_iter=1_000_000)
    amg = problem.solve(Z, method="amg", rtol=args.rtol)
    diff = np.abs(sor.phi - amg.phi).max()
    print(f"SOR (omega = {omega:.5f} from rho_J = {rho:.6f}, found in {t_omega:.1f} s): "
          f"{sor.seconds:.1f} s, {sor.n_iter} sweeps; max |phi_SOR - phi_AMG| = {diff:.1e} V")
    print(f"ratio SOR / AMG-CG per gate solve: {sor.seconds / amg.seconds:.1f}x")
    print(f"ratio SOR for all gates / our all-in wall time: "
          f"{n_gates * sor.seconds / t_all:.1f}x")
    print(f"peak memory: {peak_rss_gb():.2f} GB")


if __name__ == "__main__":
    main()
