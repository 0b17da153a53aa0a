"""Rule `hubbard_vs_barrier`: unit potentials -> hubbard_vs_barrier.nc."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import read_units
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.sweeps import table_vs_barrier

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, cfg = sm.params.tables, sm.params.hubbard
design = io.load(sm.input.design)
ds = table_vs_barrier(
    read_units(sm.input.unit, getattr(sm.input, "stack", None)),
    design_record(design).voltages(tables["voltages_V"]),
    tables["barrier_gate"],
    tables["barrier_V"],
    tables["barrier_pitches_nm"],
    centres_nm=design["dot_centre_nm"].values,
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(cfg),
)
log.info("%d valid points of %d", int(ds["valid"].sum()), ds["valid"].size)
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
