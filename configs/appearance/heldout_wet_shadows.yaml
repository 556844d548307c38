# @package camera.appearance
# Held out: wet and rutted under hard tree shadows -- the training families show ruts and
# puddles, or shadows, never together; the ruts deeper and the puddles more than in training.
family: heldout_wet_shadows
tyre_tracks:
  strength: 0.32
  offset_m: 0.1
  wander_m: 0.3
  passes: 2
puddles:
  per_100m: 10.0
  radius_m: [0.3, 0.9]
tree_shadows:
  per_100m: 25.0
sun_elevation_deg: [25.0, 50.0]
