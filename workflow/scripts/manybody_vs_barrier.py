"""Rule `manybody_vs_barrier`: unit potentials -> manybody_vs_barrier.nc."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import read_units
from qdlib.hubbard.certificate import ManyBodySettings
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.many_body import effective_vs_barrier

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, design = sm.params.tables, io.load(sm.input.design)
ds = effective_vs_barrier(
    read_units(sm.input.unit, getattr(sm.input, "stack", None)),
    design_record(design).voltages(tables["voltages_V"]),
    tables["barrier_gate"],
    tables["barrier_V"],
    tables["barrier_pitches_nm"],
    centres_nm=design["dot_centre_nm"].values,
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(sm.params.hubbard),
    manybody=ManyBodySettings.from_config(sm.params.manybody),
)
log.info("U effective / card:\n%s", (ds["U_effective"] / ds["U_card"]).round(3).to_series())
io.save(ds, sm.output[0], provenance_json=io.provenance(
    tables=tables, hubbard=sm.params.hubbard, manybody=sm.params.manybody))
