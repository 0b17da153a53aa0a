"""Rule `unit_potentials`: design.nc -> results/{design}/unit_potentials.nc."""

import time

from qdlib import io, runlog
from qdlib.design import from_dataset
from qdlib.poisson import PoissonProblem, at_nodes_of, unit_potentials

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.poisson
design_ds = io.load(sm.input[0])
design, stack_grid = from_dataset(design_ds, poisson=True)
nodes = from_dataset(design_ds)[0].grid
refine = int(cfg["lateral_refine"])
if abs(design.grid.spacing_nm * refine - nodes.spacing_nm) > 1e-9 * nodes.spacing_nm:
    raise ValueError(
        f"{sm.input[0]} holds a Poisson grid of {design.grid.spacing_nm} nm, not "
        f"grid.spacing_nm / poisson.lateral_refine = {nodes.spacing_nm / refine} nm: rerun "
        "its design rule"
    )
start = time.perf_counter()
problem = PoissonProblem(design, stack_grid)
log.info(
    "operator: %d free nodes, %d non-zeros (%.1f s)",
    problem.A.shape[0],
    problem.A.nnz,
    time.perf_counter() - start,
)
ds = unit_potentials(
    problem,
    rtol=float(cfg["rtol"]),
    max_iter=int(cfg["max_iter"]),
    workers=min(int(cfg["workers"]), sm.threads),
    progress=True,
)
for gate, n, r in zip(ds.gate.values, ds.n_iter.values, ds.residual.values, strict=True):
    log.info("gate %s: %d CG iterations, relative residual %.2e", gate, n, r)
log.info("all unit potentials in %.1f s", time.perf_counter() - start)
ds = at_nodes_of(ds, nodes)
io.save(
    ds,
    sm.output[0],
    provenance_json=io.provenance(poisson=cfg, design=design_ds.attrs.get("provenance", "")),
)
