"""Rule `hubbard_validation`: translation vs exact geometry, lcho vs grid."""

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.hubbard import translation_vs_exact
from qdlib.material import Material

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
spec, cfg = sm.params.spec, sm.params.hubbard
tables = spec["tables"]
exact = {
    float(a): io.load(p)
    for a, p in zip(tables["validation_pitches_nm"], sm.input.exact, strict=True)
}
nominal = io.load(sm.input.nominal)  # also the "exact" geometry at the nominal pitch
_, fixed = window_spec(spec, [str(g) for g in nominal["gate"].values])
ds = translation_vs_exact(
    exact.__getitem__,
    {**fixed, **tables["voltages_V"]},
    tables["validation_pitches_nm"],
    nominal_pitch_nm=float(spec["pitch_nm"]),
    material=Material.from_config(sm.params.material),
    n_shell=cfg["n_shell"],
    margin_nm=cfg["margin_nm"],
)
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
