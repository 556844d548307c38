# twopoint localize: defaults in twopoint.localization.config.LocalizeConfig; the sensor set is a
# group (configs/sensors/): sensors=autorally | robot_localization
defaults:
  - localize_schema
  - sensors: autorally
  - hydra: default
  - _self_
