# @package camera.appearance
# Held out, for the detector's false positives: a crowded track side on clean dirt, 60
# distractors / 100 m from 0.2 m beyond the edge, every kind, the vehicles and barrels in the
# AutoRally's reds as well as training's colours. Run it solo (no leading car): every box the
# detector gives is a false positive (benchmarks/bench_distractors.py).
family: heldout_crowded
distractors:
  per_100m: 60.0
  distance_m: [0.2, 3.0]
  vehicle:
    colours_rgb: ["#c83c1e", "#d2461e", "#e8e8e8", "#1e2a44", "#7a7f85", "#101010"]
  barrel:
    colours_rgb: ["#c83c1e", "#1f4fa0", "#f2c200", "#ff7a00"]
