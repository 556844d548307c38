# @package _global_
# twopoint drive experiment=robustness: 1 deg of white noise on both angles and 10 % of the frames
# dropped (the last valid angle holds), as in the trunk's robustness runs.
perturb:
  noise_deg: 1.0
  drop_fraction: 0.1
