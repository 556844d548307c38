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
# (issue 20, second part) wet patches as well, under the hard shadows (the training family with
# wet patches is overcast 0.7: a shadow there blocks 10-23 % of the light, not 20-65 %), drops on
# the lens, a slower readout than in training
wet_dry:
  wet_cover: 0.4
gravel:
  stones_per_m2: 2.0
lens_dirt:
  blobs: 5
  darken: [0.0, 0.2]
rolling_shutter:
  readout_s: 0.03
# distractors unlike training's: mostly people, and vehicles and barrels in the AutoRally's own
# reds and oranges (training's vehicles are white, grey, dark, green, beige, blue)
distractors:
  per_100m: 20.0
  distance_m: [0.3, 4.0]
  person:
    weight: 3.0
  vehicle:
    colours_rgb: ["#c83c1e", "#d2461e", "#b4281e", "#e06414"]
  barrel:
    colours_rgb: ["#c83c1e", "#ff7a00"]
