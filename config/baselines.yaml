# Laid over the run's config by `make baselines`: also make the studies marked
# `baseline: true` (the TPE and random-search comparisons), in the same results folder.
run:
  baselines: true
