defaults:
  - survey_schema
  - localize: autorally
  - _self_
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null
