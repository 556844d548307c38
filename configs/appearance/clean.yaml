# @package camera.appearance
# The clean track the nets were first trained on: every factor off (sim/appearance.py's defaults).
family: clean
