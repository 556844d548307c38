# twopoint simulate: every default is in twopoint.sim.simulate.SimulateConfig
defaults:
  - simulate_schema
  - hydra: default
  - world: field
  - appearance: clean
  - _self_
