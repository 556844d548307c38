# twopoint autolabel export mppi: every default is in twopoint.autolabel.config
defaults:
  - autolabel_export_mppi_schema
  - hydra: default
  - _self_
