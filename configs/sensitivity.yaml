# twopoint sensitivity: defaults in twopoint.experiments.sensitivity.SensitivityConfig (the
# studies, their values). The drives run as Hydra multiruns on the joblib launcher.
defaults:
  - sensitivity_schema
  - hydra: default
  - world: field
  - _self_
