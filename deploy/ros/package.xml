<?xml version="1.0"?>
<package format="2">
  <name>twopoint</name>
  <version>0.1.0</version>
  <description>The twopoint on-vehicle runtime as a ROS1 node (twopoint ros car); found by roslaunch
    through ROS_PACKAGE_PATH=&lt;repo&gt;/deploy/ros.</description>
  <maintainer email="twopoint@example.invalid">twopoint</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
</package>
