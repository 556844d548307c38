# twopoint ros sim world=<field|ideal> track=<name|csv> scenario=<solo|follow> laps=5 seed=0 out=<dir>:
# defaults in twopoint.experiments.ros_sim.RosSimConfig (the drive's world and loop)
defaults:
  - ros_sim_schema
  - controller: tpvdcm
  - sensors@localizer: autorally
  - hydra: default
  - world: field
  - _self_
