# twopoint replay bag=<in> bundle=<dir> mode=<lanecost|follow> out=<dir>: every default is in
# twopoint.deploy.replay.ReplayConfig
defaults:
  - replay_schema
  - hydra: default
  - _self_
