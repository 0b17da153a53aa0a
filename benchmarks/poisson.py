"""Poisson benchmark: geometric multigrid (batched), AMG and red-black SOR on the paper grid.

The paper's grid (150 x 150 x 127 nodes: 4 nm laterally, 1 nm vertically) with the model
design (5 gates). Every solver reaches the same relative residual ||b - A x|| / ||b|| = 1e-8,
checked on the true residual. Prints seconds per gate (GMG: the batched solve of all gates
divided by their number), the ratios against SOR per gate and all-in, the wall time for all
unit potentials and peak memory.

    python benchmarks/poisson.py                  # paper grid (~3 min, SOR dominates)
    python benchmarks/poisson.py --grid default   # config/config.yaml's grid (h 5, dz 2)
    python benchmarks/poisson.py --grid quick     # 75 x 75 x 64 nodes, for a smoke run
    python benchmarks/poisson.py --profile        # also cProfile the batched GMG solve
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import resource
import time

import numpy as np

from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure, Layer
from qdlib.layouts.shapes import model_design


def peak_rss_gb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1e6  # ru_maxrss is in kB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", choices=["paper", "default", "quick"], default="paper")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--workers", type=int, default=2, help="GMG threads (unit_potentials)")
    parser.add_argument("--profile", action="store_true", help="cProfile the GMG solve")
    parser.add_argument("--no-sor", action="store_true", help="skip the (slow) SOR baseline")
    args = parser.parse_args()
    # (lateral spacing, box, vertical spacing, substrate thickness), nm
    h, size, dz, well = {
        "paper": (4.0, (596.0, 596.0), 1.0, 56.0),
        "default": (5.0, (600.0, 400.0), 2.0, 130.0),
        "quick": (8.0, (592.0, 592.0), 2.0, 56.0),
    }[args.grid]
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    # --- GMG, everything included: assembly, hierarchy, all gates at once.
    start = time.perf_counter()
    grid = LateralGrid.from_size(h, size)
    design = model_design(grid)
    layers = (
        Layer("vacuum", 30, 1.0),
        Layer("gates", 10, 10.0),
        Layer("spacer", 30, 10.0),
        Layer("well", well, 16.0),
    )
    stack = Heterostructure(layers, "gates", 70.0).grid(dz)
    problem = PoissonProblem(design, stack)
    t_assemble = time.perf_counter() - start
    problem.gmg  # noqa: B018
    t_gmg_setup = time.perf_counter() - start - t_assemble
    ds = unit_potentials(problem, rtol=args.rtol, workers=args.workers)
    t_all = time.perf_counter() - start
    mem_gmg = peak_rss_gb()
    n_gates = len(design.names)
    print(
        f"grid {grid.x_nm.size} x {grid.y_nm.size} x {stack.nz} nodes, "
        f"{problem.A.shape[0]:,} unknowns, {n_gates} gates, rtol {args.rtol:g}"
    )
    print(problem.gmg)
    print(f"assembly {t_assemble:.1f} s, GMG set-up {t_gmg_setup:.1f} s")
    print(
        f"all {n_gates} unit potentials (GMG, {args.workers} threads), everything included: "
        f"{t_all:.1f} s; peak memory {mem_gmg:.2f} GB"
    )

    # --- GMG solve alone (hierarchy built, buffers warm), 1 thread and `workers` threads.
    eye = np.eye(n_gates)
    gmg_s = {}
    for threads in sorted({1, args.workers}):
        prof = cProfile.Profile() if args.profile and threads == 1 else None
        if prof:
            prof.enable()
        t0 = time.perf_counter()
        res = problem.solve_many(eye, rtol=args.rtol, threads=threads)
        gmg_s[threads] = (time.perf_counter() - t0) / n_gates
        if prof:
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(12)
        its = [r.n_iter for r in res]
        factor = np.mean([r.residual ** (1 / r.n_iter) for r in res])
        print(
            f"GMG-CG, {n_gates} gates batched, {threads} thread(s): {gmg_s[threads]:.2f} s a "
            f"gate; iterations {its}, residuals <= {max(r.residual for r in res):.1e}, "
            f"mean reduction {factor:.3f} an iteration"
        )

    # --- AMG, one gate (the middle barrier), same operator and tolerance.
    Z = eye[design.index("B1")]
    t0 = time.perf_counter()
    problem.amg  # noqa: B018
    t_amg_setup = time.perf_counter() - t0
    amg = problem.solve(Z, method="amg", rtol=args.rtol)
    gmg_b1 = res[design.index("B1")]
    print(
        f"AMG set-up {t_amg_setup:.1f} s; AMG-CG per gate: {amg.seconds:.2f} s "
        f"({amg.n_iter} iterations); max |phi_AMG - phi_GMG| = "
        f"{np.abs(amg.phi - gmg_b1.phi).max():.1e} V"
    )
    print(
        f"ratio AMG / GMG per gate: {amg.seconds / gmg_s[1]:.1f}x (1 thread), "
        f"{amg.seconds / gmg_s[args.workers]:.1f}x ({args.workers} threads)"
    )

    if not args.no_sor:
        # --- SOR on the same gate.
        t0 = time.perf_counter()
        rho = problem.jacobi_spectral_radius()
        omega = 2.0 / (1.0 + np.sqrt(1.0 - rho * rho))
        t_omega = time.perf_counter() - t0
        sor = problem.solve(Z, method="sor", rtol=args.rtol, omega=omega, max_iter=1_000_000)
        diff = np.abs(sor.phi - gmg_b1.phi).max()
        print(
            f"SOR (omega = {omega:.5f} from rho_J = {rho:.6f}, found in {t_omega:.1f} s): "
            f"{sor.seconds:.1f} s, {sor.n_iter} sweeps; max |phi_SOR - phi_GMG| = {diff:.1e} V"
        )
        print(f"ratio SOR / AMG-CG per gate: {sor.seconds / amg.seconds:.1f}x")
        print(
            f"ratio SOR / GMG per gate: {sor.seconds / gmg_s[1]:.1f}x (1 thread), "
            f"{sor.seconds / gmg_s[args.workers]:.1f}x ({args.workers} threads)"
        )
        print(
            f"ratio SOR for all gates / GMG all-in wall time: {n_gates * sor.seconds / t_all:.1f}x"
        )
    print(f"unit potentials residuals <= {ds.residual.values.max():.1e}")
    print(f"peak memory: {peak_rss_gb():.2f} GB (GMG all-in alone: {mem_gmg:.2f} GB)")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
