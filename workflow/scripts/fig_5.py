"""Rule `fig5`: a study, its design's unit potentials and SVM -> results/figures/fig5.png."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import PitchStack
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import chosen_trial_title, fig5_data, loss_objective
from qdlib.plots.tuning_figures import plot_fig5
from qdlib.states import svm
from qdlib.states.sites import HubbardSettings

sm = snakemake  # noqa: F821 -- injected by Snakemake
stack = getattr(sm.input, "stack", None)  # a design whose pitch is its gates re-placed
log = runlog.setup(sm.log[0])
study, unit = io.load(sm.input.study), io.load(sm.input.unit)
design = io.load(sm.input.design)
record = design_record(design)
window = list(record.window_gates)
objective = loss_objective(
    unit, design["dot_centre_nm"].values, svm.load_model(sm.input.svm),
    window=window, fixed_V=record.fixed_voltages_V, bounds_V=tuple(sm.params.bounds),
    material=Material.from_config(sm.params.material),
    hubbard=HubbardSettings.from_config(sm.params.hubbard), seed=int(sm.params.study[2]),
    stack=None if stack is None else PitchStack.read(stack),
)
t_target = float(sm.params.t_target)
plane, line = fig5_data(study, objective, window=window, t_target_meV=t_target,
                        bounds_V=tuple(sm.params.bounds), resolution=int(sm.params.resolution),
                        line_points=int(sm.params.line_points), seed=int(sm.params.seed))
log.info("GP kernel: %s", line.attrs["kernel"])
title = chosen_trial_title(study, name=sm.params.name, t_target_meV=t_target)
save_png(plot_fig5(plane, line, title=title), sm.output[0])
