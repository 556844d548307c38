# @package _global_
# twopoint drive experiment=tight_peanut: Table I on the second test track (min radius 3.4 m,
# both turn directions), 5 laps at 4 m/s.
track: tight_peanut
