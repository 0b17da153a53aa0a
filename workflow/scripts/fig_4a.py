"""Rule `fig4a`: the BO loss (no inputs) -> results/figures/fig4a.png."""

from qdlib import runlog
from qdlib.plots.figures import plot_fig4a
from qdlib.plots.style import save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
save_png(plot_fig4a(), sm.output[0])
