# callbacks=default: the best checkpoint by the model's metric (val/score, val/ap50), last.ckpt at every validation, the learning
# rate, a progress bar. (Lightning 2.6's save_last=True writes last.ckpt only when a best one is
# saved, so last.ckpt has its own ModelCheckpoint.)
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best-step{step:06d}-${best.name}{${best.monitor}:.4f}
  monitor: ${best.monitor}  # each model config names its own (best: in configs/model/)
  mode: ${best.mode}
  save_top_k: 1
  auto_insert_metric_name: false
  enable_version_counter: false  # a resumed run overwrites its files (no best-...-v1.ckpt beside them)
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false  # one last.ckpt, never last-v1.ckpt beside an old one
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 50
