"""Rule `fig6`: each design's study and unit potentials -> results/figures/fig6.png."""

from scipy.sparse.linalg import ArpackNoConvergence

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.hubbard import potential_at_pitch
from qdlib.material import Material
from qdlib.plots.data import levels_on_cut
from qdlib.plots.figures import plot_fig6, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
studies, chosen = {}, {}
for k, (name, spec) in enumerate(zip(sm.params.names, sm.params.specs, strict=True)):
    study, unit = io.load(sm.input.study[k]), io.load(sm.input.unit[k])
    studies[name] = study
    window, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
    pick = study.sel(trial=int(study.attrs["selected_trial"]))
    voltages = {**fixed, **dict(zip(window, pick["voltage"].sel(gate=window).values.tolist(),
                                    strict=True))}
    moved = potential_at_pitch(
        unit, voltages,
        centres_nm=io.load(sm.input.design[k])["dot_centre_nm"].values,
        material=material,
        pitch_nm=float(pick["pitch"]),
        margin_nm=float(sm.params.hubbard["margin_nm"]),
    )
    try:
        chosen[name] = levels_on_cut(moved.potential, moved.centres_nm, material=material,
                                     n_states=int(sm.params.n_states))
    except ArpackNoConvergence as err:  # a wild rejected potential: show the t panel anyway
        log.warning("%s: no levels for the chosen trial: %s", name, err)
        chosen[name] = None
save_png(plot_fig6(studies, chosen), sm.output[0])
