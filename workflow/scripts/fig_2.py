"""Rule `fig2`: training set, SVM, metrics, learning curve -> results/figures/fig2.png."""

import json
from pathlib import Path

from qdlib import io, runlog
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.plots.data import fig2_data
from qdlib.plots.figures import plot_fig2
from qdlib.plots.style import save_png
from qdlib.states import svm

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
unit, model = io.load(sm.input.unit), svm.load_model(sm.input.svm)
design = io.load(sm.input.design)
record = design_record(design)
cuts, planes = fig2_data(
    unit, design["dot_centre_nm"].values, io.load(sm.input.trainset), model,
    window=list(record.window_gates), fixed_V=record.fixed_voltages_V, label=sm.params.label,
    test_fraction=float(sm.params.svm["test_fraction"]), seed=int(sm.params.seed),
    margin_nm=float(sm.params.trainset["window_margin_nm"]),
    bounds_V=tuple(sm.params.trainset["bounds_V"]),
    material=Material.from_config(sm.params.material),
)
log.info("SVM planes through %s", planes[0].attrs["base_V"])
fig = plot_fig2(cuts, planes, io.load(sm.input.learning),
                metrics=json.loads(Path(sm.input.metrics).read_text()), title=sm.params.name)
save_png(fig, sm.output[0])
