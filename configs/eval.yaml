# twopoint eval model=lanecost ckpt=<path> data.dirs=[...] out=<dir>: the metrics of a checkpoint
# as a table and <out>/metrics.json, and <out>/examples.png (input, label, prediction).
defaults:
  - data: lanecost
  - model: lanecost
  - trainer: cpu
  - paths: default
  - hydra: default
  - _self_

task_name: eval
seed: 0
threads: null     # torch.set_num_threads (null: one per core; 1 on a shared, busy machine)
ckpt: ???          # the checkpoint to score (loaded weights-only)
split: test        # the runs to score: test | val | train | all (of data.dirs)
examples: 4        # frames in examples.png (0: none)
corruptions: []    # also score under these (brightness, contrast, defocus_blur, motion_blur,
                   # gaussian_noise, jpeg, fog): robustness.json, .png (docs/robustness.md)
severities: [1, 2, 3, 4, 5]  # of each corruption
out: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}

hydra:
  run:
    dir: ${out}
  output_subdir: null
