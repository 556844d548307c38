# twopoint simulate: every default is in twopoint.sim.simulate.SimulateConfig
defaults:
  - simulate_schema
  - hydra: default
  - _self_
