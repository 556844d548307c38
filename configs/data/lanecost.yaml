# data=lanecost: autolabel run directories -> (frame 3x128x160, cost map 1x128x160)
# (twopoint.models.lanecost.data: layout, split by manifest, cache, the paper's colour gains).
_target_: twopoint.models.lanecost.data.LaneCostDataModule
dirs: ???            # run directories or parents of run directories
train_runs: null     # run names (or paths) that override the manifests' splits
val_runs: null
test_runs: null
batch_size: 10       # the paper's
eval_batch_size: 32
num_workers: 0       # the samples are decoded and in memory: workers rarely pay on 2 cores
pin_memory: false
persistent_workers: false
cache: true          # decode once into <run>/cache/lanecost_<sha>.npz
cache_dir: null      # put the caches here instead (read-only runs)
augment: true        # per-channel gain ~ N(gain_mean, gain_std) clipped to [gain_min, gain_max]
gain_mean: 1.0
gain_std: 0.1
gain_min: 0.8
gain_max: 1.05
hflip: 0.5           # beyond the paper: mirror frame and cost map left-right (both turn directions)
seed: ${seed}
skip_damaged: false  # true: frames that do not decode, or lack their cost map, left out and counted
photometric:         # issue 20: jitter against camera corruptions on training frames (docs/robustness.md)
  enabled: false     # off: training as before
  p: 0.5             # each of the four applied with this probability
  brightness: [0.6, 2.0]    # factor range
  contrast: [0.1, 1.5]      # factor range (about the mean grey)
  noise_std_max: 0.25       # Gaussian noise std ~ U(0, this), fraction of 255
  jpeg_quality: [10, 95]    # re-encoded at a quality in this range
