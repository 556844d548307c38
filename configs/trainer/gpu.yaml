# @package _global_
# trainer=gpu: one GPU, GPU-ready: bf16 mixed precision (16-mixed on GPUs without bf16, e.g.
# V100 / T4: trainer.precision=16-mixed), cuDNN autotuning, channels_last, loader workers with
# pinned memory that persist across epochs; trainer.compile=true adds torch.compile (docs/cluster.md).
# Nothing here is CPU-only or GPU-only code: the same run goes with trainer.accelerator=cpu.
defaults:
  - /trainer/default@trainer

trainer:
  accelerator: gpu
  devices: 1
  precision: bf16-mixed
  deterministic: false   # cuDNN's fastest kernels are not bitwise reproducible
  benchmark: true
  val_check_interval: 2000
  channels_last: true

data:
  num_workers: 4
  pin_memory: true
  persistent_workers: true
