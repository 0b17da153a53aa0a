"""Rule `fig6`: each design's study and unit potentials -> results/figures/fig6.png."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import read_units
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import selected_trial_levels
from qdlib.plots.tuning_figures import plot_fig6

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
studies, chosen = {}, {}
stacks = dict(zip(sm.params.stacked, sm.input.stacks, strict=True))
for k, name in enumerate(sm.params.names):
    study = io.load(sm.input.study[k])
    unit = read_units(sm.input.unit[k], stacks.get(name))
    studies[name] = study
    design = io.load(sm.input.design[k])
    record = design_record(design)
    chosen[name] = selected_trial_levels(
        study, unit, design["dot_centre_nm"].values, window=list(record.window_gates),
        fixed_V=record.fixed_voltages_V, material=material,
        margin_nm=float(sm.params.hubbard["margin_nm"]),
        n_states=int(sm.params.n_states),
    )
save_png(plot_fig6(studies, chosen), sm.output[0])
