defaults:
  - simulate_schema
  - _self_
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null

scenario: solo
laps: 2
seed: 0
track: paper_oval
out: sim_out
camera:
  enabled: true
  width: 640
  height: 512
  jpeg_quality: 90
  raw: false
