defaults:
  - demo_schema
  - _self_
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null

# experiment 1 of the paper, embedded defaults
out: demo_out
track: paper_oval
seed: 0
survey_laps: 1.0
solo_laps: 1.0
laps: 5
speed: 4.0
baselines: [pure_pursuit, stanley]
