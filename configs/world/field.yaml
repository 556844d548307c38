# @package _global_
# world=field: the sim-to-real gap named and given figures (docs/field_world.md). Per run, the seed
# draws what differs between real runs (the delay, the trim, the servo, the GPS episodes, ...).
world_name: field
actuation:
  delay_s: [0.02, 0.06]  # command issue -> chassis, drawn per run
  trim_sigma_deg: 0.5  # steering offset of a car set up by hand
  deadband_deg: 0.2  # hobby-servo deadband (about 2 us of a 1-2 ms pulse)
  backlash_deg: 0.3  # play of the steering linkage
  servo_tau_scale: [0.8, 1.5]  # the servo's real lag against the nominal 40 ms
gps:  # RTK: '1 cm + 1 ppm' as a correlated error, float episodes, the receiver's latency
  sigma_h_m: 0.005  # white part per horizontal axis
  sigma_v_m: 0.01
  gm_sigma_h_m: 0.01  # Gauss-Markov part per horizontal axis (the datasheet's 1 cm)
  gm_sigma_v_m: 0.02  # vertical twice
  gm_tau_s: [30.0, 120.0]  # correlation time, drawn per run
  float_per_min: 0.5  # RTK fixed -> float about once per 2 min ...
  float_duration_s: [5.0, 15.0]  # ... for 5-15 s ...
  float_sigma_m: 0.15  # ... at decimetres (status 1, covariance 0.15^2)
  latency_s: 0.05  # fix delivered 50 ms after its measurement stamp
wheels:  # Hall sensors: 20 magnets a wheel, ticks counted over 0.1 s; radius errors
  sigma_mps: 0.0  # the tick count is the error: speeds on a lattice of 0.30 m/s
  sigma_rel: 0.0
  ticks_per_rev: 20
  count_window_s: 0.1
  radius_sigma_rel: 0.015  # per wheel and run, not told to the estimator
camera:  # frames delivered late, auto exposure and white balance drifting, blur, vignetting
  latency_s: [0.03, 0.05]  # exposure -> delivery, per frame
  exposure_sigma: 0.1
  exposure_tau_s: 4.0
  white_balance_sigma: 0.03
  white_balance_tau_s: 20.0
  exposure_time_s: 0.006  # shutter time of the motion blur
  vignetting: 0.3
  cloud_shadows: 0.8  # cloud shadows on the ground (sim/texture.py): 80 % of the direct sun blocked
people:  # the survey lap driven by hand, the car put down by hand
  survey_lateral_sigma_m: 0.15
  survey_wander_tau_s: 3.0
  start_lateral_sigma_m: 0.25
  start_heading_sigma_deg: 3.0
terrain:  # a smooth seeded height field: the car pitches and rolls (sim/terrain.py)
  undulation_m: 0.04  # std of the long-wave height, wavelengths about 8 m
  undulation_wavelength_m: 8.0
  bump_m: 0.015  # ruts and bumps, wavelengths about 0.8 m
  bump_wavelength_m: 0.8
  # the body on coil-over dampers and pneumatic tyres (1/5-scale, AutoRally-class figures, not
  # measured on the car): heave, roll and pitch about 3 Hz, damping ratio 0.6 (0 Hz: rigid)
  suspension_heave_hz: 3.0
  suspension_roll_hz: 3.0
  suspension_pitch_hz: 3.0
  suspension_damping: 0.6
surface:  # dirt patches: the tyres' mu times 1 + 0.1 n(x, y), patches of about 6 m
  friction_variation: 0.1
  patch_length_m: 6.0
imu:  # a factory-calibrated 3DM-GX4-25's residual errors, drawn per run (white noise as ideal)
  accel_bias_instability: 4.0e-4  # m/s^2, Gauss-Markov
  gyro_bias_instability: 5.0e-5  # rad/s (10 deg/h class)
  bias_corr_s: 100.0
  accel_scale_sigma: 1.0e-3  # 0.1 %
  gyro_scale_sigma: 1.0e-3
  misalignment_sigma_deg: 0.05
  accel_vibration_per_mps: 0.02  # extra white noise std per m/s of speed
  gyro_vibration_per_mps: 5.0e-4
car_draw:  # one physical car and its camera, drawn from car_id= (sim/car_identity.py; nominal: none)
  cornering_scale: [0.75, 1.25]  # per axle, on the tyres' slope at zero slip
  mass_scale: [0.9, 1.15]
  yaw_inertia_scale: [0.8, 1.3]
  cg_shift_m: 0.03  # along the wheelbase, +-
  steering_gain: [0.9, 1.1]  # servo -> wheel angle, on top of the trim, deadband and backlash
  mount_rpy_deg: [0.7, 1.5, 1.0]  # camera mount roll, pitch, yaw about the nominal, +-
  mount_translation_m: 0.02  # per axis, +-
  focal_rel: 0.02  # fx, fy each, +-
  principal_point_px: 6.0  # cx, cy each, +-
  k1: [-0.3, -0.1]  # plumb-bob radial distortion of the wide lens
  k2_over_fold: [1.2, 2.0]  # k2 in units of 9 k1^2 / 20, the smallest that does not fold
