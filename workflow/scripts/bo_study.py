"""Rule `bo_study`: one (resumable) Optuna study -> {study}-{mode}-s{seed}.nc and .json."""

from qdlib import io, runlog
from qdlib.hubbard import HubbardSettings
from qdlib.material import Material
from qdlib.tuning.studies import StudyInputs, tune_study

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
_, dataset, summary = tune_study(
    StudyInputs.read(**sm.input),
    name=sm.wildcards.study,
    study=sm.params.study,
    bo=sm.params.bo,
    bounds_V=sm.params.bounds,
    label=sm.params.label,
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
    material=Material.from_config(sm.params.material),
    mode=sm.wildcards.mode,
    seed=int(sm.wildcards.seed),
    storage=sm.params.database,
    progress=True,
)
log.info("summary: %s", summary)
provenance = io.provenance(study=sm.params.study, seed=int(sm.wildcards.seed))
io.save(dataset, sm.output.dataset, provenance_json=provenance)
io.save_json(summary, sm.output.summary)
