# twopoint calibrate camera: defaults in twopoint.calibration.camera_command.CalibrateCameraConfig
defaults:
  - calibrate_camera_schema
  - hydra: default
  - _self_
