"""Rule `fig8`: the chain's trials and unit potentials -> results/figures/fig8.png."""

from qdlib import io, runlog
from qdlib.material import Material
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import chain_final_levels
from qdlib.plots.tuning_figures import plot_fig8

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
chain = io.load(sm.input.chain)
final = chain_final_levels(
    chain, io.load(sm.input.unit), io.load(sm.input.design)["dot_centre_nm"].values,
    material=Material.from_config(sm.params.material),
    margin_nm=float(sm.params.hubbard["margin_nm"]),
)
save_png(plot_fig8(chain, final, title=sm.params.name), sm.output[0])
