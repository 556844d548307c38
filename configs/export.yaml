# twopoint export model=<lanecost|yolov2> ckpt=<path> out=<name>.onnx | <name>.weights: a trained
# checkpoint in another format. The net is built as the checkpoint's hyperparameters say (a
# YOLOv2's cfg, classes and input size; the lane net's config), so model.* overrides are not needed.
#   .onnx    -> ONNX (both models; docs/deploy.md): input `image` (N, 3, H, W) RGB in [0, 1], output
#               `cost` (lane net) or `region` (YOLOv2's raw head), metadata, parity with torch
#   .weights -> Darknet (YOLOv2): <name>.weights and the re-headed one-class <name>.cfg beside it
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
format: null       # onnx | darknet; null: from out's suffix (.onnx, .weights)
out: ???
frames: null       # onnx: an autolabel run directory whose frames check the parity (null: seeded noise)
parity_frames: 16  # onnx: frames of that run, evenly spaced; max |onnxruntime - torch| <= 1e-4
quantize: null     # onnx: int8 also writes <stem>.int8.onnx (static QDQ, twopoint.deploy.quantize)
calib: null        # quantize=int8: the autolabel run directory whose frames calibrate the ranges
calib_frames: 200  # quantize=int8: frames of that run, evenly spaced
model:
  scheduler: null  # nothing is trained here (the lane net's reads trainer.max_steps, absent here)
data:
  dirs: []         # not read
