# twopoint export model=yolov2 ckpt=<path> format=darknet out=<name>.weights: a trained checkpoint
# in another format (Darknet: <name>.weights and the re-headed one-class <name>.cfg beside it).
defaults:
  - data: lanecost
  - model: lanecost
  - callbacks: default
  - paths: default
  - hydra: default
  - _self_

task_name: export
seed: 0
ckpt: ???          # the checkpoint to export (loaded weights-only)
format: darknet
out: ???
data:
  dirs: []         # not read
