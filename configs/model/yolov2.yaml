# @package _global_
# model=yolov2: Darknet YOLOv2 / YOLOv2-tiny from a cfg, re-headed to one class, region loss
# (twopoint.models.yolov2, docs/yolov2.md). Sized for 2 CPU cores: the tiny net from random
# weights at 320x256 (the camera's 5:4); the paper's recipe is experiment=paper_yolov2.
defaults:
  - override /data: yolov2

best:  # the checkpoint callbacks keep the best by this
  monitor: val/ap50
  name: ap50
  mode: max

model:
  _target_: twopoint.models.yolov2.module.YoloV2Module
  cfg: yolov2-tiny-voc   # or yolov2-voc, or a .cfg path
  classes: 1             # the AutoRally car
  width: 320             # network input, multiples of 32
  height: 256
  init_weights: null     # a Darknet .weights (full, partial backbone, or VOC): read from this path only
  optimizer: adam        # adam | sgd (Darknet's: momentum, decay)
  lr: 0.001
  momentum: 0.9
  decay: 0.0005
  burn_in: 50            # Darknet's lr * (step / burn_in)^4 at the start
  conf_thresh: 0.15      # the paper's confidence threshold
  iou_tp: 0.15           # a true positive has IoU above this (the paper)
  nms_iou: 0.3            # one car per frame: duplicates overlap less than 0.45 (docs/yolov2.md)
  multiscale: false
  bn_momentum: 0.1
  scheduler: null
