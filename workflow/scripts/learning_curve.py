"""Rule `learning_curve`: trainset.nc -> learning_curve.nc (paper Fig. 2f)."""

from qdlib import io, runlog
from qdlib.states import svm

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.svm
trainset = io.load(sm.input[0])
n_train = round(trainset.sizes["sample"] * (1 - float(cfg["test_fraction"])))
sizes = sorted({min(int(n), n_train) for n in cfg["learning_curve_sizes"]})
ds = svm.learning_curve(
    trainset,
    sizes,
    label=sm.params.label,
    seed=int(sm.params.seed),
    n_jobs=sm.threads,
    **svm.filter_params(cfg),
)
io.save(ds, sm.output[0], provenance_json=io.provenance(svm=cfg, label=sm.params.label))
