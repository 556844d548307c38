# @package _global_
# trainer=slurm: DDP on a SLURM cluster through Hydra's submitit launcher; run with -m
# (`twopoint train -m trainer=slurm trainer.devices=4 trainer.num_nodes=2 data.dirs=[...]`).
# submitit starts one task per GPU; Lightning reads the SLURM environment (NCCL between the
# GPUs; SIGUSR1 checkpoints and requeues). trainer=slurm_cpu is the CPU profile (gloo, no GPUs).
defaults:
  - /trainer/ddp@trainer
  - override /hydra/launcher: submitit_slurm

hydra:
  launcher:
    nodes: ${trainer.num_nodes}
    tasks_per_node: ${trainer.devices}
    gpus_per_node: ${trainer.devices}
    cpus_per_task: 8
    mem_gb: 32
    timeout_min: 720
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
