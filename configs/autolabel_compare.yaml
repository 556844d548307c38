# twopoint autolabel compare: every default is in twopoint.autolabel.compare.CompareConfig
defaults:
  - autolabel_compare_schema
  - hydra: default
  - _self_
