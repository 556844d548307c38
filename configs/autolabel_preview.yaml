# twopoint autolabel preview: every default is in twopoint.autolabel.config
defaults:
  - autolabel_preview_schema
  - hydra: default
  - _self_
