# Default options for every `snakemake` run of this workflow (Snakemake reads
# profiles/default/ next to the Snakefile by itself; `--workflow-profile none` skips it).
# Every output is written to a temporary file and renamed, so a job that an interruption
# left marked incomplete is safe to run again: rerunning the same command resumes.
rerun-incomplete: true
