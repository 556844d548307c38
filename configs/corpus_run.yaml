# twopoint corpus run: every default is in twopoint.experiments.corpus
defaults:
  - corpus_run_schema
  - hydra: default
  - _self_
