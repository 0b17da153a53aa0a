"""Rule `design`: gate masks, stack and grid -> results/{design}/design.nc."""

from qdlib import io, runlog
from qdlib.layouts.design import build_design, design_dataset, read_design_files, resolve_record
from qdlib.layouts.heterostructure import Heterostructure

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
spec = sm.params.spec
files = read_design_files(spec, dict(sm.input.items()))
design = build_design(spec, sm.params.grid, **files)
refine = int(sm.params.poisson_refine)
poisson_design = None
if refine > 1:
    poisson_design = build_design(spec, sm.params.grid, refine=refine, **files)
stack = Heterostructure.from_config(sm.params.heterostructure)
stack_grid = stack.grid(float(sm.params.heterostructure["dz_nm"]))
log.info(
    "design %s: gates %s, dots at %s nm, grid %s x %s nodes",
    sm.wildcards.design,
    list(design.names),
    design.dot_centres_nm.tolist(),
    design.grid.shape,
    stack_grid.nz,
)
if poisson_design is not None:
    log.info("Poisson grid %s x %s nodes (lateral_refine %d)", *poisson_design.grid.shape, refine)
io.save(
    design_dataset(design, stack, stack_grid, resolve_record(spec, design), poisson_design),
    sm.output[0],
    provenance_json=io.provenance(
        design=spec,
        grid=sm.params.grid,
        heterostructure=sm.params.heterostructure,
        poisson_refine=refine,
    ),
)
