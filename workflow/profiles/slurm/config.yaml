# Snakemake profile for a SLURM cluster. Needs the executor plugin in the venv:
#   .venv/bin/pip install snakemake-executor-plugin-slurm
# Run from the project folder (passed by path):
#   .venv/bin/snakemake --profile workflow/profiles/slurm
# Every rule declares threads, mem_mb and runtime (minutes); SLURM gets them per job.
# The training-set shards (trainset.n_shards) and the BO studies (one per design, mode and
# seed) are independent jobs and spread over the cluster. For several workers on ONE study,
# give bo.storage an RDB URL (e.g. postgresql://user@host/db) instead of the SQLite files.
executor: slurm
jobs: 100
latency-wait: 60
retries: 1
rerun-incomplete: true
default-resources:
  slurm_partition: "compute"   # edit for your cluster
  mem_mb: 2000
  runtime: 60
