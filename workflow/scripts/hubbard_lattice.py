"""Rule `hubbard_lattice`: unit potentials of an array -> hubbard_lattice.nc."""

from qdlib import io, runlog
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.lattice import lattice_vs_barrier, swept_barriers

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
spec, cfg = sm.params.spec, sm.params.hubbard
table = spec["lattice_table"]
ds = lattice_vs_barrier(
    io.load(sm.input.unit),
    table["voltages_V"],
    swept_barriers(spec),
    table["barrier_V"],
    shape=spec["shape"],
    centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(cfg),
    seed=int(sm.params.seed),
    equalise_tol_meV=table["equalise_tol_meV"],
    bounds_V=tuple(sm.params.bounds),
)
log.info("%d valid points of %d; failures: %s", int(ds["valid"].sum()), ds["valid"].size,
         ds.attrs["failures"] or "none")
io.save(
    ds,
    sm.output[0],
    provenance_json=io.provenance(table=table, hubbard=cfg, bounds_V=list(sm.params.bounds)),
)
