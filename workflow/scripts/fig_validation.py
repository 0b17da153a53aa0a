"""Rule `fig_validation`: hubbard_validation.nc per design -> results/figures/validation.png."""

from qdlib import io, plots, runlog

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
tables = {d: io.load(p) for d, p in zip(sm.params.names, sm.input, strict=True)}
plots.save_png(plots.plot_validation(tables), sm.output[0])
