# twopoint autolabel: every default is in twopoint.autolabel.config
defaults:
  - autolabel_schema
  - hydra: default
  - _self_
