# twopoint frame: defaults in twopoint.sim.frame.FrameConfig
defaults:
  - frame_schema
  - hydra: default
  - _self_
