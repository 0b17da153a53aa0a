# The results page (stage 8): results/summary.md, written from the run's own files by
# qdlib.report.results_page, and part of `snakemake --report`. It waits for every file it
# reads and for the figures, so that the job times cover the whole run.
import os

from qdlib.report.run_files import config_names


rule results_page:
    """The run's results page: studies, picks, SVM, validation and job times, from its files."""
    input:
        summary=[result("bo_summary.json")] if config["bo"]["studies"] else [],
        studies=[path for path in study_targets() if path.endswith(".json")],
        chains=expand(result("{chain}/chain_bo.json"), chain=config["chains"]),
        svm=expand(result("{design}/svm_metrics.json"), design=WINDOW_DESIGNS),
        tables=hubbard_targets() + svm_pitch_targets(),
        figures=figure_targets(),
    output:
        report(
            result("summary.md"),
            caption="../report/summary.rst",
            category="Results page",
        ),
    log:
        logfile("summary.log"),
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        results_dir=lambda wc, output: os.path.dirname(output[0]),
        benchmarks_dir=BENCHMARKS,
        source_dir=workflow.basedir,
        configs=config_names(
            workflow.overwrite_configfiles, workflow.config_settings.config
        ),
        run_name=config["run"]["name"],
        names=sorted({*DESIGN_SPECS, *config["chains"]}),
        designs=", ".join(DESIGNS),
        version=QDLIB_VERSION,
    script:
        "../scripts/results_page.py"
