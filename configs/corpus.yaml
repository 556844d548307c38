# twopoint corpus: every default is in twopoint.experiments.corpus
defaults:
  - corpus_schema
  - hydra: default
  - _self_
