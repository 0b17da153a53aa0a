"""Rule `fig6`: each design's study and unit potentials -> results/figures/fig6.png."""

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.plots.data import selected_trial_levels
from qdlib.plots.figures import plot_fig6, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
studies, chosen = {}, {}
for k, (name, spec) in enumerate(zip(sm.params.names, sm.params.specs, strict=True)):
    study, unit = io.load(sm.input.study[k]), io.load(sm.input.unit[k])
    studies[name] = study
    window, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
    chosen[name] = selected_trial_levels(
        study, unit, io.load(sm.input.design[k])["dot_centre_nm"].values, window=window,
        fixed_V=fixed, material=material, margin_nm=float(sm.params.hubbard["margin_nm"]),
        n_states=int(sm.params.n_states),
    )
save_png(plot_fig6(studies, chosen), sm.output[0])
