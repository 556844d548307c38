# @package camera.appearance
# Training family: a dry, clean track under trees, sun mid-high (long shadows across the track).
family: train_shaded
tree_shadows:
  per_100m: 25.0
sun_elevation_deg: [20.0, 60.0]
# negatives for the detector: parked vehicles, cones and barrels (no people), default colours
distractors:
  per_100m: 10.0
  person:
    weight: 0.0
