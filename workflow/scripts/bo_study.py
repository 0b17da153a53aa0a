"""Rule `bo_study`: one (resumable) Optuna study -> {study}-{mode}-s{seed}.nc and .json."""

from qdlib import io, runlog, svm
from qdlib.design import design_record
from qdlib.tune import tune_study

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
seed = int(sm.wildcards.seed)
_, dataset, summary = tune_study(
    io.load(sm.input.unit),
    (design := io.load(sm.input.design))["dot_centre_nm"].values,
    design_record(design),
    svm.load_model(sm.input.svm),
    config=sm.params.config,
    study=sm.wildcards.study,
    mode=sm.wildcards.mode,
    seed=seed,
    storage=sm.params.database,
    trainset=io.load(sm.input.trainset),
    progress=True,
)
log.info("summary: %s", summary)
io.save(
    dataset,
    sm.output.dataset,
    provenance_json=io.provenance(
        study=sm.params.config["bo"]["studies"][sm.wildcards.study], seed=seed
    ),
)
io.save_json(summary, sm.output.summary)
