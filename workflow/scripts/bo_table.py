"""Rule `bo_table`: every study summary JSON -> results/bo_summary.json (seeds pooled)."""

import json
from pathlib import Path

from qdlib import io, runlog
from qdlib.tuning import results

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
rows = results.studies_table([json.loads(Path(p).read_text()) for p in sm.input])
for row in rows:
    log.info("%s", row)
io.save_json(rows, sm.output[0])
