defaults:
  - localize_evaluate_schema
  - _self_
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null
