"""Benchmark: labelled training samples per second at the paper-like default geometry.

The model design (gates B0 P0 B1 P1 B2) on the default grid (h = 5 nm, 600 x 400 nm, stack
dz = 2 nm), samples uniform in [-2, 2]^5 V, the paper's label parameters. The samples are
split into one shard per worker process, as Snakemake runs shards, each process with one
BLAS thread.

Run: ``.venv/bin/python benchmarks/trainset.py [--samples 2000] [--workers 2]
[--unit results/model/unit_potentials.nc]`` (``--unit``: the default run's unit potentials
instead of a new Poisson solve). The samples are the first ``--samples`` rows of the seeded
stream, so with ``--seed 0`` the default run's first samples.
"""

from __future__ import annotations

import os

# One BLAS thread per process, set before NumPy loads (see qdlib.states.schrodinger for why).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from qdlib.electrostatics.poisson import PoissonProblem  # noqa: E402
from qdlib.electrostatics.unit_potentials import unit_potentials  # noqa: E402
from qdlib.io import load  # noqa: E402
from qdlib.layouts.gates import LateralGrid  # noqa: E402
from qdlib.layouts.heterostructure import Heterostructure, Layer  # noqa: E402
from qdlib.layouts.shapes import model_design  # noqa: E402
from qdlib.states.trainset import compute_shard, gather  # noqa: E402

GATES = ("B0", "P0", "B1", "P1", "B2")


def default_unit_potentials(path: str | None = None) -> tuple[xr.Dataset, np.ndarray]:
    """Unit potentials and dot centres (nm) of the paper-like default model design, solved,
    or read from ``path`` (a default run's ``results/model/unit_potentials.nc``)."""
    grid = LateralGrid.from_size(5.0, (600.0, 400.0))
    design = model_design(grid)
    if path is not None:
        unit = load(path)
        if list(unit["gate"].values) != list(GATES) or unit.sizes["x"] != grid.x_nm.size:
            raise ValueError(f"{path} is not the default model design's unit potentials")
        return unit, design.dot_centres_nm
    stack = Heterostructure(
        (Layer("vacuum", 30, 1), Layer("gates", 10, 10), Layer("spacer", 30, 10),
         Layer("well", 130, 16)),
        "gates", 70.0,
    ).grid(2.0)
    return unit_potentials(PoissonProblem(design, stack)), design.dot_centres_nm


def run_shard(unit: xr.Dataset, centres: np.ndarray, n_total: int, seed: int, shard: int,
              n_shards: int) -> tuple[xr.Dataset, float, float]:
    """One worker: label its shard; return it, its wall time and its CPU time in s."""
    start, cpu = time.perf_counter(), time.process_time()
    ds = compute_shard(
        unit, n_total=n_total, bounds_V=[(-2.0, 2.0)] * len(GATES), seed=seed, shard=shard,
        n_shards=n_shards, window_gates=GATES, centres_nm=centres, progress=shard == 0,
    )
    return ds, time.perf_counter() - start, time.process_time() - cpu


def share(flags: xr.DataArray) -> str:
    """Mean of a 0/1 variable with its binomial standard error, in percent."""
    n = flags.size
    p = float(flags.mean())
    return f"{100 * p:.2f}% +- {100 * np.sqrt(p * (1 - p) / n):.2f}%"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--unit", help="unit_potentials.nc of the default model design")
    args = parser.parse_args()

    start = time.perf_counter()
    unit, centres = default_unit_potentials(args.unit)
    print(f"unit potentials: {time.perf_counter() - start:.1f} s")

    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [
            pool.submit(run_shard, unit, centres, args.samples, args.seed, k, args.workers)
            for k in range(args.workers)
        ]
        results = [f.result() for f in futures]
    wall = time.perf_counter() - start
    ds = gather([r[0] for r in results])

    n = ds.sizes["sample"]
    print(f"window: {ds.attrs['window_x_nm']} x {ds.attrs['window_y_nm']} nm, "
          f"h = {ds.attrs['spacing_nm']} nm")
    for k, (shard, seconds, cpu) in enumerate(results):
        print(f"worker {k}: {shard.sizes['sample']} samples in {seconds:.1f} s wall "
              f"({shard.sizes['sample'] / seconds:.1f} samples/s), {cpu:.1f} s CPU "
              f"({shard.sizes['sample'] / cpu:.1f} samples per CPU second)")
    print(f"total: {n} samples in {wall:.1f} s on {args.workers} workers = "
          f"{n / wall:.1f} samples/s (incl. process start-up)")
    # Other jobs on a shared machine take CPU from the workers: the CPU-time rate is what
    # the same workers reach with a core each to themselves.
    cpu_rate = sum(r[0].sizes["sample"] / r[2] for r in results)
    print(f"projected with a free core per worker: {cpu_rate:.1f} samples/s")
    print(f"settled by the min V shortcut: {share(ds['shortcut'])}")
    print(f"accepted, strict label: {share(ds['label_strict'])}")
    print(f"accepted, paper label:  {share(ds['label_paper'])}")
    print(f"accepted, model label:  {share(ds['label_model'])}")
    checked = ds.where(ds["model_checked"] == 1, drop=True)
    if checked.sizes["sample"]:
        print(f"strict-accepted samples without an N-site model: "
              f"{share(1 - checked['model_valid'])} of {checked.sizes['sample']}")
    solved = ds.where(ds["shortcut"] == 0, drop=True)
    print(f"E_n0 <= mu among solved samples: "
          f"{share(solved['levels'].isel(level=-1) <= ds.attrs['mu_meV'])}")


if __name__ == "__main__":
    main()
