"""Rule `unit_potentials`: design.nc -> results/{design}/unit_potentials.nc."""

from qdlib import io, runlog
from qdlib.electrostatics.richardson import richardson_unit_potentials
from qdlib.electrostatics.unit_potentials import unit_potentials_at
from qdlib.layouts.design import build_design, from_dataset, read_design_files

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.poisson
design_ds = io.load(sm.input.design)
design, stack_grid = from_dataset(design_ds, poisson=True)
nodes = from_dataset(design_ds)[0].grid
refine = int(cfg["lateral_refine"])
if abs(design.grid.spacing_nm * refine - nodes.spacing_nm) > 1e-9 * nodes.spacing_nm:
    raise ValueError(
        f"{sm.input.design} holds a Poisson grid of {design.grid.spacing_nm} nm, not "
        f"grid.spacing_nm / poisson.lateral_refine = {nodes.spacing_nm / refine} nm: rerun "
        "its design rule"
    )
solver = {"rtol": float(cfg["rtol"]), "max_iter": int(cfg["max_iter"]),
          "workers": min(int(cfg["workers"]), sm.threads), "progress": True, "log": log.info}
if cfg["richardson"]:
    spec = sm.params.spec
    finer = build_design(spec, sm.params.grid, refine=2 * refine,
                         **read_design_files(spec, dict(sm.input.items())))
    ds = richardson_unit_potentials(design, finer, stack_grid, nodes,
                                    margin_nm=cfg["richardson_margin_nm"], **solver)
else:
    ds = unit_potentials_at(design, stack_grid, nodes, **solver)
io.save(
    ds,
    sm.output[0],
    provenance_json=io.provenance(poisson=cfg, design=design_ds.attrs.get("provenance", "")),
)
