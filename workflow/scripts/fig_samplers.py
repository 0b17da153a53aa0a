"""Rule `fig_samplers`: every study's summary JSON -> results/figures/samplers.png."""

import json
from pathlib import Path

from qdlib import runlog
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import sampler_rows
from qdlib.plots.tuning_figures import plot_samplers

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
rows = sampler_rows(json.loads(Path(path).read_text()) for path in sm.input)
save_png(plot_samplers(rows, tolerance=float(sm.params.tolerance)), sm.output[0])
