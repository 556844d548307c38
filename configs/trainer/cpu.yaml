# trainer=cpu (the default): one process on the CPU cores, sized for 2 cores and < 30 minutes
# (about 8-10 steps/s of batch 10 with the default net: docs/lanecost.md, BENCHMARKS.md).
defaults:
  - default
accelerator: cpu
max_steps: 8000
val_check_interval: 1000
