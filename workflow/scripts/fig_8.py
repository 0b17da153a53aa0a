"""Rule `fig8`: the chain's trials and unit potentials -> results/figures/fig8.png."""

from scipy.sparse.linalg import ArpackNoConvergence

from qdlib import io, runlog
from qdlib.hubbard import potential_at_pitch
from qdlib.material import Material
from qdlib.plots.data import levels_on_cut
from qdlib.plots.figures import plot_fig8, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
chain, unit = io.load(sm.input.chain), io.load(sm.input.unit)
moved = potential_at_pitch(
    unit,
    dict(zip(chain["gate"].values.tolist(), chain["final_voltage"].values.tolist(), strict=True)),
    centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
    material=material,
    pitch_nm=chain["final_pitch"].values.tolist(),
    margin_nm=float(sm.params.hubbard["margin_nm"]),
)
try:
    final = levels_on_cut(moved.potential, moved.centres_nm, material=material,
                          n_states=3 * chain.sizes["dot"])
except ArpackNoConvergence as err:  # a wild potential: show the t panels anyway
    log.warning("no levels for the final chain: %s", err)
    final = None
save_png(plot_fig8(chain, final, title=sm.params.name), sm.output[0])
