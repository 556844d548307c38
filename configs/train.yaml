# twopoint train model=lanecost data.dirs=[<run or parent>, ...]: Lightning training in the
# lightning-hydra-template shape (docs/lanecost.md). Every node with a _target_ is built with
# hydra.utils.instantiate. The model config picks its data config (configs/model/<name>.yaml has
# `- override /data: <name>`), so model=<name> switches both.
defaults:
  - data: lanecost
  - model: lanecost
  - trainer: cpu
  - logger: default
  - callbacks: default
  - paths: default
  - hydra: default
  - _self_
  - optional experiment: null

task_name: train
seed: 0           # lightning.seed_everything(seed, workers=True); null: unseeded
threads: null     # torch.set_num_threads (null: one per core; 1 on a shared, busy machine)
ckpt_path: null    # a last.ckpt (or any checkpoint of this model) to resume from
test: false        # after fitting, score the test runs with the best checkpoint
out: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}   # the run directory (= paths.output_dir)
force: false       # replace a run already in out= (a finished or unfinished train run; never another directory)

hydra:
  run:
    dir: ${out}
  sweep:
    dir: ${out}
    subdir: ${hydra.job.num}
  output_subdir: .hydra
