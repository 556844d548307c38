# @package sensors
# AutoRally (and the simulated car): Microstrain IMU at 200 Hz with base_link axes, Hemisphere RTK,
# four wheel speeds. Extrinsics from docs_interfaces.md.
name: autorally
topics:
  imu: /imu/imu
  gps: /gpsRoverStatus
  wheel: /wheelSpeeds
  wheel_kind: wheelSpeeds
  ground_truth: /ground_truth/state
imu:
  base_p_imu_m: [-0.039, 0.0, 0.086]
  base_rpy_imu_rad: [0.0, 0.0, 0.0]
  gravity_mps2: 9.80665
  accel_sigma: 0.003
  gyro_sigma: 0.0004
  accel_bias_rw: 0.0002
  gyro_bias_rw: 0.00004
  accel_bias_prior_sigma: 0.05
  gyro_bias_prior_sigma: 0.005
gps:
  base_p_antenna_m: [-0.36, 0.0, 0.136]
  sigma_m: 0.02
  vertical_sigma_m: 0.04
  use_covariance: false
  huber_k: 3.0
  gate_m: 0.5
  gate_sigmas: 6.0
  gate_growth_mps: 0.1
  outage_s: 1.0
  reacquire_s: 3.0
  init_distance_m: 1.0
  init_yaw_sigma_rad: 0.1
wheel:
  wheels: [lbSpeed, rbSpeed]
  contact_p_m: [-0.23, 0.0, 0.0]
  sigma_forward_mps: 0.05
  sigma_lateral_mps: 0.5
  sigma_vertical_mps: 0.05
enu_origin: ccrf
