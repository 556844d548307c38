# @package _global_
# experiment=compensated: the car-side latency compensation as configured by default (online
# actuation-delay fit, servo pre-compensation, pose prediction through the commanded steering).
# Sets nothing: a marker, so a study can sweep `experiment=compensated,no_compensation`.
