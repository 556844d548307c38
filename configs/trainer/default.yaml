# The Lightning Trainer settings every trainer config starts from.
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
num_nodes: 1
max_steps: 3000
max_epochs: -1
check_val_every_n_epoch: null   # validate every val_check_interval steps, across epochs
val_check_interval: 250
log_every_n_steps: 10
num_sanity_val_steps: 1
deterministic: true
precision: 32-true
gradient_clip_val: null
# not Lightning's: how the net runs (twopoint.models.common.run.prepare_model)
channels_last: false  # NHWC weights and inputs (faster convolutions on GPUs with tensor cores)
compile: false        # torch.compile the net (in place: checkpoints keep their keys)
