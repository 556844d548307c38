# twopoint bundle build: defaults in twopoint.deploy.commands.BundleBuildConfig; vehicle.* is the
# whole twopoint.deploy.config.VehicleConfig. mode= and speed= are shortcuts for the keys below.
defaults:
  - bundle_build_schema
  - hydra: default
  - _self_

vehicle:
  runtime:
    mode: ${mode}
    speed_mps: ${speed}
  car:
    speed_pid:
      target_mps: ${speed}
