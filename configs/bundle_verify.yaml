# twopoint bundle verify: defaults in twopoint.deploy.commands.BundleVerifyConfig
defaults:
  - bundle_verify_schema
  - hydra: default
  - _self_
