"""Rule `hubbard_vs_barrier`: unit potentials -> hubbard_vs_barrier.nc."""

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.hubbard import table_vs_barrier
from qdlib.material import Material

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
spec, cfg = sm.params.spec, sm.params.hubbard
tables = spec["tables"]
unit = io.load(sm.input.unit)
_, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
ds = table_vs_barrier(
    unit,
    {**fixed, **tables["voltages_V"]},
    tables["barrier_gate"],
    tables["barrier_V"],
    tables["barrier_pitches_nm"],
    centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
    material=Material.from_config(sm.params.material),
    method=cfg["method"],
    n_shell=cfg["n_shell"],
    margin_nm=cfg["margin_nm"],
)
log.info("%d valid points of %d", int(ds["valid"].sum()), ds["valid"].size)
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
