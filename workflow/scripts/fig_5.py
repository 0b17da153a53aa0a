"""Rule `fig5`: a study, its design's unit potentials and SVM -> results/figures/fig5.png."""

import dataclasses

import numpy as np
import xarray as xr

from qdlib import io, runlog, svm
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.objective import DotArray, HubbardSettings, TwoDotObjective
from qdlib.plots.data import gp_line, loss_scan
from qdlib.plots.figures import plot_fig5, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
study, unit = io.load(sm.input.study), io.load(sm.input.unit)
window, fixed = window_spec(sm.params.spec, [str(g) for g in unit["gate"].values])
# U does not enter the loss: the deterministic Coulomb quadrature saves the vegas time.
hubbard = dataclasses.replace(HubbardSettings.from_config(sm.params.hubbard), coulomb="fourier")
objective = TwoDotObjective(
    dots=DotArray(
        unit=unit,
        tuned=tuple(window),
        fixed_V=fixed,
        centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
        bounds_V=tuple(sm.params.bounds),
        material=Material.from_config(sm.params.material),
        hubbard=hubbard,
        seed=int(sm.params.study[2]),
    ),
    svm=svm.load_model(sm.input.svm),
)
number = int(study.attrs["selected_trial"])
chosen = study.sel(trial=number)
base, pitch = chosen["voltage"].sel(gate=window).values, float(chosen["pitch"])
t_target = float(sm.params.t_target)
b0, p0, b1, p1, b2 = window  # the window is B P B P B


def through_trial(gate: str, n: int) -> np.ndarray:
    """``n`` voltages across the box plus the chosen trial's own, so the scan passes it."""
    return np.union1d(np.linspace(*sm.params.bounds, n), [chosen["voltage"].sel(gate=gate).item()])


scan = {p1: through_trial(p1, int(sm.params.resolution)),
        p0: through_trial(p0, int(sm.params.resolution))}
log.info("loss on the %s-%s plane through trial %d: %d points", p0, p1, number,
         scan[p0].size * scan[p1].size)
plane = loss_scan(objective, base, window, pitch, t_target, scan)
line_V = through_trial(b1, int(sm.params.line_points))
line = xr.merge([
    loss_scan(objective, base, window, pitch, t_target, {b1: line_V}),
    gp_line(study, b1, line_V, trial=number, seed=int(sm.params.seed)),
], combine_attrs="no_conflicts")
log.info("GP kernel: %s", line.attrs["kernel"])
state = ("accepted" if int(chosen["accepted"]) else
         "rejected: no accepted trial scores below the penalty, lowest loss shown")
title = (f"{sm.params.name}, study {study.attrs['study_name']}, trial {number} ({state}), "
         f"t~ = {t_target:g} meV")
save_png(plot_fig5(plane, line, title=title), sm.output[0])
