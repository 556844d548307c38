# twopoint localize evaluate: defaults in twopoint.localization.config.EvaluateConfig
defaults:
  - localize_evaluate_schema
  - hydra: default
  - _self_
