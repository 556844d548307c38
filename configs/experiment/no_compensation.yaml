# @package _global_
# experiment=no_compensation: Table I driven as the paper gives it, with none of the car-side
# latency compensation: no delay fit, no servo pre-compensation, no pose prediction.
car:
  predict_s: 0.0
  delay_estimation:
    enabled: false
controller:
  steering:
    servo_precomp: false
    predict_through_steering: false
