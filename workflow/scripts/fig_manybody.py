"""Rule `fig_manybody`: the cards' many-body blocks -> manybody.png (a level diagram a pick)."""

import json

from qdlib import runlog
from qdlib.plots.manybody_figure import manybody_figure
from qdlib.plots.style import save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
blocks = {}
for title, path in zip(sm.params.titles, sm.input.summaries, strict=True):
    card = json.loads(open(path).read())["card"]
    blocks[title] = None if card is None else card.get("many_body")
    log.info("%s: %s", title, "no card" if card is None else card.get("many_body_note") or "ok")
save_png(manybody_figure(blocks), sm.output[0])
