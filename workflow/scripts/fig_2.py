"""Rule `fig2`: training set, SVM, metrics, learning curve -> results/figures/fig2.png."""

import json
from pathlib import Path

import numpy as np

from qdlib import io, runlog, svm
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.plots.data import (
    classification_categories,
    pick_accepted_sample,
    potential_cuts,
    svm_plane,
)
from qdlib.plots.figures import plot_fig2, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
unit, design = io.load(sm.input.unit), io.load(sm.input.design)
trainset, model = io.load(sm.input.trainset), svm.load_model(sm.input.svm)
window, fixed = window_spec(sm.params.spec, [str(g) for g in unit["gate"].values])
gates = list(model.gates_)
X = trainset["voltage"].sel(gate=gates).transpose("sample", "gate").values
y = trainset[f"label_{sm.params.label}"].values
# The held-out split of the svm rule (same function, labels, fraction and seed).
_, test = svm.train_test_rows(y, float(sm.params.svm["test_fraction"]), int(sm.params.seed))
pred = model.predict(X[test], gates=gates)
decision = model.decision_function(X[test], gates=gates)
centres = design["dot_centre_nm"].values
margin = float(sm.params.trainset["window_margin_nm"])
cuts = potential_cuts(
    unit, X[test], gates,
    fixed_V=fixed,
    y_nm=float(np.mean(centres[:, 1])),
    material=Material.from_config(sm.params.material),
    x_range_nm=(centres[:, 0].min() - margin, centres[:, 0].max() + margin),
).assign_coords(category=("sample", classification_categories(y[test], pred)))
base = X[test][pick_accepted_sample(y[test], pred, decision)]
base_V = dict(zip(gates, base.tolist(), strict=True))
log.info("SVM planes through %s", base_V)
b0, p0, b1, p1, b2 = window  # the window is B P B P B
bounds = tuple(sm.params.trainset["bounds_V"])
planes = [svm_plane(model, base_V, p0, p1, bounds),
          svm_plane(model, base_V, p0, b1, bounds)]
fig = plot_fig2(cuts, planes, io.load(sm.input.learning),
                metrics=json.loads(Path(sm.input.metrics).read_text()), title=sm.params.name)
save_png(fig, sm.output[0])
