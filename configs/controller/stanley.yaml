# controller=stanley: the Stanley baseline (defaults in StanleyControllerConfig).
defaults:
  - stanley_schema
