"""Rule `poisson_convergence`: the design re-solved on finer Poisson grids -> t vs h_P, dz."""

from qdlib import io, runlog
from qdlib.layouts.design import build_design, design_record, from_dataset, read_design_files
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.convergence import poisson_convergence

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
spec, tables, cfg = sm.params.spec, sm.params.tables, sm.params.poisson
files = read_design_files(spec, dict(sm.input.items()))
design_ds = io.load(sm.input.design)
record, stack = design_record(design_ds), from_dataset(design_ds, poisson=True)[1]
gate, values = tables["barrier_gate"], tables["convergence_barrier_V"]
log.info("Poisson convergence at %s = %s V", gate, values)
ds = poisson_convergence(
    lambda r: build_design(spec, sm.params.grid, refine=r, **files),
    stack,
    [record.voltages({**tables["voltages_V"], gate: v}) for v in values],
    refine=int(cfg["lateral_refine"]),
    dz_nm=float(sm.params.heterostructure["dz_nm"]),
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(sm.params.hubbard),
    rtol=float(cfg["rtol"]),
    max_iter=int(cfg["max_iter"]),
    workers=min(int(cfg["workers"]), sm.threads),
    patch_margin_nm=cfg["richardson_margin_nm"] if cfg["richardson"] else None,
    log=log.info,
)
# which column's potentials the workflow itself uses
ds.attrs["workflow_potentials"] = (
    ("richardson" if cfg["richardson_margin_nm"] is None else "patch")
    if cfg["richardson"] else "default")
ds["barrier_voltage"] = ("case", list(values), {"units": "V", "long_name": f"voltage on {gate}"})
log.info("t_rel_error (case, setting):\n%s", ds["t_rel_error"].round(4).to_series())
io.save(ds, sm.output[0], provenance_json=io.provenance(
    design=spec, tables=tables, poisson=cfg, heterostructure=sm.params.heterostructure,
    hubbard=sm.params.hubbard))
