"""Rule `svm`: trainset.nc -> svm.joblib + svm_metrics.json."""

import json

from qdlib import io, runlog
from qdlib.states import svm

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.svm
model, metrics = svm.train_and_evaluate(
    io.load(sm.input[0]),
    label=sm.params.label,
    seed=int(sm.params.seed),
    n_jobs=sm.threads,
    **svm.filter_params(cfg),
)
log.info(
    "held-out: accuracy %.4f, rejection %.4f, acceptance %.4f, precision %.4f",
    metrics["accuracy"],
    metrics["rejection_success"],
    metrics["acceptance_success"],
    metrics["precision"],
)
svm.save_model(model, sm.output.model)
# Its provenance beside the scores: `qdlib tune` checks the SVM against its config.
record = io.provenance(svm=cfg, label=sm.params.label, seed=sm.params.seed)
io.save_json({**metrics, "provenance": json.loads(record)}, sm.output.metrics)
