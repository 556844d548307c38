defaults:
  - drive_schema
  - _self_
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null

mode: centerline
controller: tpvdcm
laps: 5
speed: 4.0
track: paper_oval
centerline: ""
seed: 0
out: drive_out
pose_source: online
# Table I of the paper
tpvdcm:
  T_N: 0.12
  T_P: 0.06
  K_a: 30.0
  K_c: 10.0
  T_L: 2.8
  T_I: 0.18
features:
  near_m: 1.0
  far_m: 3.0
# lag removal that lets the derived gain run unscaled (control/steering.py)
discretization: foh
steering:
  gain_scale: 1.0
  understeer: true
  servo_precomp: true
  predict_through_steering: true
