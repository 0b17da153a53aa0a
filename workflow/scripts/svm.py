"""Rule `svm`: trainset.nc -> svm.joblib + svm_metrics.json."""

from qdlib import io, runlog, svm

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.svm
model, metrics = svm.train_and_evaluate(
    io.load(sm.input[0]),
    label=sm.params.label,
    test_fraction=float(cfg["test_fraction"]),
    seed=int(sm.params.seed),
    n_jobs=sm.threads,
    C_grid=cfg["C_grid"],
    gamma_grid=cfg["gamma_grid"],
    class_weight_grid=cfg["class_weight_grid"],
    cv_folds=int(cfg["cv_folds"]),
    cv_max_samples=int(cfg["cv_max_samples"]),
)
log.info(
    "held-out: accuracy %.4f, rejection %.4f, acceptance %.4f, precision %.4f",
    metrics["accuracy"],
    metrics["rejection_success"],
    metrics["acceptance_success"],
    metrics["precision"],
)
svm.save_model(model, sm.output.model)
io.save_json(metrics, sm.output.metrics)
