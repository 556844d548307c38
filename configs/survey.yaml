# twopoint survey: defaults in twopoint.localization.config.SurveyConfig
defaults:
  - survey_schema
  - sensors: autorally
  - hydra: default
  - _self_
