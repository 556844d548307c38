# data=yolov2: autolabel run directories -> (frame, COCO boxes) at the net's input size
# (twopoint.models.yolov2.data: frames without the car are negatives; Darknet-style jitter crops,
# hue / saturation / exposure and flips, boxes moved with the image by torchvision.transforms.v2).
_target_: twopoint.models.yolov2.data.BoxDataModule
dirs: ???
width: ${model.width}
height: ${model.height}
batch_size: 8
num_workers: 0
pin_memory: false          # true on a GPU (trainer=gpu)
persistent_workers: true   # the loader processes live across epochs (with num_workers > 0)
seed: ${seed}
jitter: 0.2
hue: 0.1
saturation: 1.5
exposure: 1.5
flip: true
augment: true
skip_damaged: false  # true: frames with a damaged box or JPEG left out and counted
photometric:         # issue 20: jitter against camera corruptions on training frames (docs/robustness.md)
  enabled: false     # off: training as before
  p: 0.5             # each of the four applied with this probability
  brightness: [0.6, 2.0]    # factor range
  contrast: [0.1, 1.5]      # factor range (about the mean grey)
  noise_std_max: 0.25       # Gaussian noise std ~ U(0, this), fraction of 255
  jpeg_quality: [10, 95]    # re-encoded at a quality in this range
