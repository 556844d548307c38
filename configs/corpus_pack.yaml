# twopoint corpus pack dirs=[<runs or parents>] out=<dir>: autolabel runs as WebDataset-style tar
# shards with a manifest (twopoint.models.common.shards); defaults in PackConfig
defaults:
  - corpus_pack_schema
  - hydra: default
  - _self_
