# @package camera.appearance
# Held out: evening sun 5-12 degrees high, shadows of trees and poles reaching across the track
# (up to 30 m), light tyre tracks. No training family has a sun this low.
family: heldout_low_sun
tyre_tracks:
  strength: 0.15
  wander_m: 0.3
tree_shadows:
  per_100m: 20.0
  height_m: [2.0, 6.0]
  crown_radius_m: [0.5, 1.5]
sun_elevation_deg: [5.0, 12.0]
# (issue 20, second part) the evening sun in the lens: glare, and dust behind the leading car (no
# training family shows either), autumn leaves on a dry track
glare:
  strength: 0.8
  within_deg: 45.0
leaves:
  per_m2: 3.0
wet_dry:
  dry_cover: 0.2
edges:
  grass_m: 0.3
dust:
  opacity: 0.6
# distractors: mostly parked vehicles, closer to the edge than in training
distractors:
  per_100m: 15.0
  distance_m: [0.3, 3.0]
  vehicle:
    weight: 4.0
