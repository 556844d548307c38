# twopoint ros car bundle=<dir> mode=<lanecost|follow> [speed=4.0] [threads=1]: every default is in
# twopoint.deploy.ros.node.RosCarConfig (each may also come from the node's private ROS parameter)
defaults:
  - ros_car_schema
  - hydra: default
  - _self_
