# sensors=odometry_imu: sensor_msgs/Imu plus a wheel controller's nav_msgs/Odometry body twist, no
# GPS (dead reckoning: origin at the first pose, axes from the initial heading, or from the IMU's
# orientation reference with sensors.imu.use_orientation=true). Set the topics by override:
#   sensors=odometry_imu sensors.topics.imu=/imu/data sensors.topics.odometry=/x/odom
# The IMU extrinsic and noise densities are SensorsConfig's (AutoRally's Microstrain with base_link
# axes): override sensors.imu.base_p_imu_m, base_rpy_imu_rad and the densities for another robot.
name: odometry_imu
topics:
  imu: /imu/data
  gps: null
  odometry: /odom
wheel:
  # the twist is of the Odometry's child frame, base_link
  contact_p_m: [0.0, 0.0, 0.0]
