# @package camera.appearance
# Training family: a dry, clean track under trees, sun mid-high (long shadows across the track).
family: train_shaded
tree_shadows:
  per_100m: 25.0
sun_elevation_deg: [20.0, 60.0]
# (issue 20, second part) dry: dusty patches, leaves under the trees, weedy ragged edges, dust
# on the lens; no glare (a held-out family's)
wet_dry:
  dry_cover: 0.25
leaves:
  per_m2: 1.5
edges:
  grass_m: 0.4
  dirt_m: 0.4
  weeds: 0.5
lens_dirt:
  blobs: 3
  darken: [0.2, 0.5]
rolling_shutter:
  readout_s: 0.02
# negatives for the detector: parked vehicles, cones and barrels (no people), default colours
distractors:
  per_100m: 10.0
  person:
    weight: 0.0
