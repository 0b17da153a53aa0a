"""Rule `fig_samplers`: every study's summary JSON -> results/figures/samplers.png."""

import json
from pathlib import Path

from qdlib import runlog
from qdlib.plots.figures import plot_samplers, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
rows = []
for path in sm.input:
    summary = json.loads(Path(path).read_text())
    rows.append({
        # Studies of different designs and targets are not comparable: group by study too.
        "config": f"{summary['study_name'].rsplit('-', 2)[0]}: "
                  f"{summary['sampler']}-{summary['mode']}",
        "trials_to_target": summary["trials_to_target"],
        "trials_used": summary["trials_used"],
    })
fig = plot_samplers(rows, tolerance=float(sm.params.tolerance))
save_png(fig, sm.output[0])
