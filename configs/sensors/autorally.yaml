# sensors=autorally: AutoRally (and the simulated car): Microstrain IMU at 200 Hz with base_link
# axes, Hemisphere RTK, four wheel speeds. Every figure is a default of
# twopoint.localization.config.SensorsConfig (one source of truth); this file only names the set.
name: autorally
