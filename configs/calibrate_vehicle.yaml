# twopoint calibrate vehicle: defaults in twopoint.calibration.commands.CalibrateVehicleConfig
defaults:
  - calibrate_vehicle_schema
  - hydra: default
  - _self_
