# @package _global_
# twopoint train experiment=paper_lanecost data.dirs=[...]: the paper's recipe on a GPU: Adam,
# L1 over all pixels, batch 10, the colour gains, about 100k iterations.
defaults:
  - override /model: lanecost
  - override /trainer: gpu

model:
  net:
    channels: 16
  optimizer:
    lr: 0.001
data:
  batch_size: 10
  num_workers: 4
  pin_memory: true
  hflip: 0.0  # the paper: colour gains only
trainer:
  max_steps: 100000
  val_check_interval: 2000
