<!-- The twopoint car node: ROS_PACKAGE_PATH=<repo>/deploy/ros:$ROS_PACKAGE_PATH
     roslaunch <repo>/deploy/ros/car.launch bundle:=<dir> mode:=lanecost [speed:=4.0] [threads:=1]
     [use_sim_time:=true for a played bag or twopoint ros sim] -->
<launch>
  <arg name="bundle"/>
  <arg name="mode" default="lanecost"/>
  <arg name="speed" default="4.0"/>
  <arg name="threads" default="1"/>
  <arg name="motion" default="auto"/>
  <arg name="log" default=""/>
  <arg name="use_sim_time" default="false"/>
  <param name="/use_sim_time" value="$(arg use_sim_time)"/>
  <node pkg="twopoint" type="twopoint_car" name="twopoint_car" output="screen" required="true">
    <param name="bundle" value="$(arg bundle)"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="speed" value="$(arg speed)"/>
    <param name="threads" value="$(arg threads)"/>
    <param name="motion" value="$(arg motion)"/>
    <param name="log" value="$(arg log)"/>
  </node>
</launch>
