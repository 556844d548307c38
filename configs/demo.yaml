# twopoint demo: experiment 1 of the paper end to end; every default is embedded in
# twopoint.experiments.demo.DemoConfig (out= is the one most people change)
defaults:
  - demo_schema
  - hydra: default
  - world: field
  - _self_
