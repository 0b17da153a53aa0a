"""Rule `results_page`: the run's own files -> results/summary.md (qdlib.report.results_page)."""

from datetime import UTC, datetime

from qdlib import runlog
from qdlib.io import atomic_write
from qdlib.report.results_page import results_page
from qdlib.report.run_files import code_commit

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
commit = code_commit(sm.params.source_dir)  # at the time the page is written
log.info("code: %s", commit)
page = results_page(
    sm.params.results_dir,
    sm.params.benchmarks_dir,
    commit=commit,
    date=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    configs=sm.params.configs,
    run_name=sm.params.run_name,
    names=sm.params.names,
)
with atomic_write(sm.output[0]) as tmp:
    tmp.write_text(page)
