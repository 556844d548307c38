# Hydra settings every command shares: run in the current directory, no .hydra/ output folder,
# log to stdout, no Hydra banner. Selected by `- hydra: default` in each command's config.
defaults:
  - override job_logging: stdout
  - override hydra_logging: none
run:
  dir: .
output_subdir: null
