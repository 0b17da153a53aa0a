"""Rule `fig_validation`: hubbard_validation.nc per design -> results/figures/validation.png."""

from qdlib import io, runlog
from qdlib.plots.style import save_png
from qdlib.plots.tuning_figures import plot_validation

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
tables = {d: io.load(p) for d, p in zip(sm.params.names, sm.input, strict=True)}
save_png(plot_validation(tables), sm.output[0])
