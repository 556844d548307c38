# @package camera.appearance
# Held out, the tyre-track trap: one deep worn line 0.4 m left of the centerline, nearly parallel
# to it (a lane net that learnt "follow the dark line" drives 0.4 m off).
family: heldout_offset_tracks
tyre_tracks:
  strength: 0.35
  offset_m: 0.4
  wander_m: 0.05
  passes: 1
