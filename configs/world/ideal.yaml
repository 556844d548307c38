# @package _global_
# world=ideal: the trunk's world, for unit tests and ablations: flat ground, constant friction,
# white sensor noise, a known 5 ms actuation delay, the survey lap on the true centerline.
# Every figure is a dataclass default (twopoint.sim.world.WorldConfig and the sensors' configs).
world_name: ideal
