"""Rules `bo_study` and `lattice_study`: one (resumable) Optuna study -> {study}-{mode}-s{seed}.nc
and .json; a study of an array (its inputs hold the lattice `table`) is tuned on its lattice.

A database made with other settings or inputs is set aside (renamed .db.stale-<UTC time>,
with a warning in the log) and the study started afresh: Snakemake reran the job because
they changed.
"""

from qdlib import io, runlog
from qdlib.hubbard.certificate import ManyBodySettings
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tuning.settings import BOSettings, StudySpec
from qdlib.tuning.studies import StudyContext, read_inputs, tune

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
context = StudyContext(
    bounds_V=sm.params.bounds,
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
    material=Material.from_config(sm.params.material),
    storage=sm.params.database,
    label=getattr(sm.params, "label", None),  # none for an array (rule lattice_study)
    progress=True,
    on_mismatch="set_aside",
    manybody=ManyBodySettings.from_config(sm.params.manybody),
)
_, dataset, summary = tune(
    read_inputs(dict(sm.input.items())),
    spec=StudySpec.from_config(sm.wildcards.study, sm.params.study),
    bo=BOSettings.located(sm.params.bo, sm.config["bo"]),
    context=context,
    mode=sm.wildcards.mode,
    seed=int(sm.wildcards.seed),
)
log.info("summary: %s", summary)
io.save(dataset, sm.output.dataset)  # its provenance: the tune function's study_provenance
io.save_json(summary, sm.output.summary)
