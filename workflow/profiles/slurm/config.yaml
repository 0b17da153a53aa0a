# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm 2.8.0, the `slurm`
# extra, which make test installs: `.venv/bin/python -m pip install -c requirements.lock -e
# '.[test,slurm]'`). Run it on the login node, from the project folder, on a file system that
# the compute nodes share (README, "Rerun, resume, scale out", has the tested commands):
#   .venv/bin/snakemake --profile workflow/profiles/slurm
#   .venv/bin/snakemake --profile workflow/profiles/slurm --default-resources slurm_partition=debug
# tests/test_slurm.py runs it on a one-node cluster (tools/slurm_cluster.sh) and checks that
# its outputs equal a local run's.
#
# Per job, SLURM gets what each rule declares: threads (--cpus-per-task), mem_mb (--mem) and
# runtime in minutes (-t); every rule declares all three. Partition and account are site
# settings, not set here: without them the plugin takes the cluster's default partition
# (`sinfo`'s `*`) and submits without an account. Give them on the command line, e.g.
#   --default-resources slurm_partition=NAME slurm_account=NAME
# (that replaces this profile's default-resources, of which there are none), or per rule,
# e.g. `--set-resources unit_potentials:slurm_partition=bigmem`.
# profiles/default/config.yaml (the workflow profile, which Snakemake also reads) sets only
# rerun-incomplete, as here; a key set there would win over this profile's.
executor: slurm
jobs: 100
latency-wait: 60
retries: 1
rerun-incomplete: true
# Job states from squeue, not sacct: on a cluster without accounting (no slurmdbd) sacct
# fails, the plugin logs that at debug level only and Snakemake waits forever on jobs that
# have ended. squeue works with or without accounting while finished jobs stay listed
# (MinJobAge, 300 s by default); where MinJobAge is below 3 x
# slurm-init-seconds-before-status-checks (40 s by default) and sacct exists, the plugin
# itself switches to sacct.
slurm-status-command: squeue
# Keep every job's SLURM log (.snakemake/slurm_logs/rule_*/.../JOBID.log), not only the
# failed ones'; each job's own log is in logs/ as in a local run.
slurm-keep-successful-logs: true
