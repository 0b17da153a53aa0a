# qdlib workflow: gate voltages that make a quantum-dot array simulate a chosen Hubbard model.
# Run `make run` (default config) or
#   snakemake --cores 2 --configfile config/test.yaml
from snakemake.utils import min_version

min_version("9.0")


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/design.smk"
include: "workflow/rules/poisson.smk"
include: "workflow/rules/hubbard.smk"
include: "workflow/rules/trainset.smk"
include: "workflow/rules/svm.smk"
include: "workflow/rules/bo.smk"
include: "workflow/rules/figures.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        expand(result("{design}/unit_potentials.nc"), design=DESIGNS),
        expand(
            result("{design}/{file}"),
            design=WINDOW_DESIGNS,
            file=[
                "trainset.nc",
                "svm.joblib",
                "svm_metrics.json",
                "learning_curve.nc",
            ],
        ),
        hubbard_targets(),
        svm_pitch_targets(),
        study_targets(),
        [result("bo_summary.json")] if config["bo"]["studies"] else [],
        expand(
            result("{chain}/chain_bo.{ext}"),
            chain=config["chains"],
            ext=["nc", "json"],
        ),
        figure_targets(),
        result("summary.md"),
