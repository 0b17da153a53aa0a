"""Rule `hubbard_validation`: translation and the stack's spline vs gates re-placed at each
validation pitch; lcho vs grid."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import PitchStack
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.validation import pitch_validation

sm = snakemake  # noqa: F821 -- injected by Snakemake
stack = getattr(sm.input, "stack", None)  # a design whose pitch is its gates re-placed
log = runlog.setup(sm.log[0])
tables, cfg = sm.params.tables, sm.params.hubbard
record = design_record(io.load(sm.input.design))
exact = {
    float(a): io.load(p)
    for a, p in zip(tables["validation_pitches_nm"], sm.input.exact, strict=True)
} | {record.nominal_pitch_nm: io.load(sm.input.nominal)}
ds = pitch_validation(
    exact.__getitem__,
    record.voltages(tables["voltages_V"]),
    tables["validation_pitches_nm"],
    nominal_pitch_nm=record.nominal_pitch_nm,
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(cfg),
    stack=None if stack is None else PitchStack.read(stack),
)
for method in ds["compared"].values:
    log.info("t error of %s: %s", method, ds["t_rel_error"].sel(compared=method).values.ravel())
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
