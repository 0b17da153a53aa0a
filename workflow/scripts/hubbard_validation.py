"""Rule `hubbard_validation`: translation vs exact geometry, lcho vs grid."""

from qdlib import io, runlog
from qdlib.design import design_record
from qdlib.hubbard import HubbardSettings, translation_vs_exact
from qdlib.material import Material

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, cfg = sm.params.tables, sm.params.hubbard
record = design_record(io.load(sm.input.design))
exact = {
    float(a): io.load(p)
    for a, p in zip(tables["validation_pitches_nm"], sm.input.exact, strict=True)
}
ds = translation_vs_exact(
    exact.__getitem__,
    record.voltages(tables["voltages_V"]),
    tables["validation_pitches_nm"],
    nominal_pitch_nm=record.nominal_pitch_nm,
    material=Material.from_config(sm.params.material),
    settings=HubbardSettings.from_config(cfg),
)
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
