# trainer=gpu: one GPU.
defaults:
  - default
accelerator: gpu
devices: 1
val_check_interval: 2000
