"""The car-side stack as a ROS1 node: rospy from a ROS install, the AutoRally messages from the repo."""
