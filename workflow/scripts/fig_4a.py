"""Rule `fig4a`: the BO loss (no inputs) -> results/figures/fig4a.png."""

from qdlib import plots, runlog

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
plots.save_png(plots.plot_fig4a(), sm.output[0])
