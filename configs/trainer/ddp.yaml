# trainer=ddp: DistributedDataParallel over trainer.devices x trainer.num_nodes processes
# (gloo on the CPU: trainer.accelerator=cpu). The batch size is per process.
defaults:
  - default
accelerator: gpu
strategy: ddp
devices: 2
num_nodes: 1
sync_batchnorm: false   # true pools BatchNorm statistics across GPUs (not on the CPU: gloo)
val_check_interval: 2000
