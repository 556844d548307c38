# @package camera.appearance
# Training family: a worn track after rain. Tyre tracks wandering about the middle (not always
# parallel to it), a few puddles, the sun as Lighting.random draws it, no hard shadows.
family: train_worn
tyre_tracks:
  strength: 0.22
  offset_m: 0.0
  wander_m: 0.35
  passes: 3
puddles:
  per_100m: 5.0
# (issue 20, second part) an overcast day after the rain (a shadow blocks 10-23 % of the light,
# not 20-65 %): wet patches, gravel washed onto the surface, grass at the edges, drops on the
# lens; a slow rolling shutter
overcast: 0.7
wet_dry:
  wet_cover: 0.3
  scale_m: 4.0
gravel:
  cover: 0.12
  stones_per_m2: 2.0
edges:
  grass_m: 0.25
  dirt_m: 0.3
lens_dirt:
  blobs: 4
  darken: [0.0, 0.15]
rolling_shutter:
  readout_s: 0.02
# negatives for the detector: every kind of distractor beside the track, the default colours and
# two reds (a maroon and a brick red: a red box beside the track is not yet the AutoRally)
distractors:
  per_100m: 15.0
  vehicle:
    colours_rgb: ["#e8e8e8", "#1e2a44", "#7a7f85", "#2f5d3a", "#c9b27c", "#101010", "#3b6fb6",
      "#7a1212", "#a8321e"]
