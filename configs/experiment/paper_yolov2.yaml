# @package _global_
# The paper's detector recipe (for a GPU): Darknet's VOC-trained YOLOv2 at 416x416, re-headed to
# one class, batch 4, momentum 0.8, lr 1e-4, decay 5e-4, 10k iterations, random crops and colour
# shifts. `model.init_weights=<yolov2-voc.weights>` is required (nothing is downloaded).
#   twopoint train model=yolov2 experiment=paper_yolov2 model.init_weights=yolov2-voc.weights data.dirs=[...]
defaults:
  - override /model: yolov2
  - override /trainer: gpu

model:
  cfg: yolov2-voc
  width: 416
  height: 416
  init_weights: ???
  optimizer: sgd
  lr: 0.0001
  momentum: 0.8
  decay: 0.0005
  burn_in: 0

data:
  batch_size: 4

trainer:
  max_steps: 10000
  val_check_interval: 1000
