# twopoint drive: defaults in twopoint.experiments.drive.DriveConfig. Groups: controller=
# tpvdcm | pure_pursuit | stanley (configs/controller/), the car's localizer sensor set
# (configs/sensors/), experiment=<name> for a named setting (configs/experiment/).
defaults:
  - drive_schema
  - controller: tpvdcm
  - sensors@localizer: autorally
  - hydra: default
  - world: field
  - appearance: clean
  - _self_
  - optional experiment: null
