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
# negatives for the detector: every kind of distractor beside the track, the default colours and
# two reds (a maroon and a brick red: a red box beside the track is not yet the AutoRally)
distractors:
  per_100m: 15.0
  vehicle:
    colours_rgb: ["#e8e8e8", "#1e2a44", "#7a7f85", "#2f5d3a", "#c9b27c", "#101010", "#3b6fb6",
      "#7a1212", "#a8321e"]
