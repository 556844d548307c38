# twopoint bag slice: defaults in twopoint.bag_commands.BagSliceConfig
defaults:
  - bag_slice_schema
  - hydra: default
  - _self_
