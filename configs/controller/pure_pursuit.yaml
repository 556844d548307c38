# controller=pure_pursuit: the pure-pursuit baseline (defaults in PurePursuitControllerConfig).
defaults:
  - pure_pursuit_schema
