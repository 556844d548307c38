# @package _global_
# model=lanecost: the encoder-decoder lane cost-map net (twopoint.models.lanecost), Adam, L1.
# Selects its data config; a later model=<name> brings its own (`- override /data: <name>`).
defaults:
  - override /data: lanecost

best:  # the checkpoint callbacks keep the best by this
  monitor: val/score
  name: score
  mode: max

model:
  _target_: twopoint.models.lanecost.module.LaneCostModule
  net:
    _target_: twopoint.models.lanecost.model.LaneCostConfig
    channels: 8        # first encoder stage; doubles per stage up to max_channels
    depth: 5           # 128x160 -> 4x5 and back
    convs: 1           # 3x3 convs per encoder stage
    max_channels: 64
    batch_norm: true
    bilinear_init: false  # true: deconvolutions start as bilinear 2x upsampling
    decoder_slope: 0.1    # LeakyReLU in the decoder (0: ReLU; dead units there flatten the trough)
  optimizer:
    _target_: torch.optim.Adam
    _partial_: true
    lr: 0.002
  scheduler:         # stepped every batch; null: a constant learning rate
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_steps}
    eta_min: 1.0e-5
