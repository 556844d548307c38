# @package _global_
# trainer=slurm_cpu: DDP over CPU tasks on a SLURM cluster (gloo), through Hydra's submitit
# launcher; run with -m (`twopoint train -m trainer=slurm_cpu trainer.devices=2 data.dirs=[...]`),
# or inside an allocation without -m (`srun -n 2 twopoint train trainer=slurm_cpu ...`).
# One task per trainer.devices and node, no GPUs asked for; Lightning reads rank and world size
# from the SLURM environment, and SIGUSR1 checkpoints and requeues the job (docs/cluster.md).
defaults:
  - /trainer/ddp@trainer
  - override /hydra/launcher: submitit_slurm

trainer:
  accelerator: cpu

hydra:
  launcher:
    nodes: ${trainer.num_nodes}
    tasks_per_node: ${trainer.devices}
    gpus_per_node: null
    cpus_per_task: 1
    mem_gb: 4
    timeout_min: 720
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
