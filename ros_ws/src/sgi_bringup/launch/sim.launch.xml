<?xml version="1.0"?>
<!--
  The simulated graph: sim_node in the place of both boards, the bridge and the release node
  (interface topics, sim time on /clock), controller_node and recorder_node on sim time.

    ros2 launch sgi_bringup sim.launch.xml plant:=scripted namespace:=/sim_a

  Without ROS 2 launch (the pip install): sgi_lab sim plant:=scripted (the same file).
  Then run a trial on sim time: ros2 run sgi_release trial ... with
  ros_args -p use_sim_time:=true (sim_graph_trial does all of this for one trial).
-->
<launch>
  <arg name="namespace" default="/" description="ROS namespace of this graph"/>
  <arg name="domain" default="$(env ROS_DOMAIN_ID 42)" description="ROS_DOMAIN_ID of every node"/>
  <arg name="plant" default="dem" description="dem (a prepared bed) or scripted"/>
  <arg name="placement" default="onboard" description="onboard or offboard"/>
  <arg name="output_dir" default="runs/sim_bags" description="folder of the recorder's bags"/>
  <arg name="recorder" default="true" description="start recorder_node"/>
  <arg name="respawn" default="false" description="restart a node that exits"/>
  <arg name="sim_params" default="$(find-pkg-share sgi_sim)/config/sim_node.yaml"/>
  <arg name="controller_params" default="$(find-pkg-share sgi_control)/config/controller_node.yaml"/>
  <arg name="recorder_params" default="$(find-pkg-share sgi_recording)/config/recorder_node.yaml"/>

  <set_env name="ROS_DOMAIN_ID" value="$(var domain)"/>
  <set_env name="ROS_AUTOMATIC_DISCOVERY_RANGE" value="LOCALHOST"/>

  <node pkg="sgi_sim" exec="sim_node" name="sim_node" namespace="$(var namespace)"
        output="screen" respawn="$(var respawn)">
    <param from="$(var sim_params)"/>
    <param name="plant" value="$(var plant)"/>
    <!-- no sample before the controller's ack publisher is seen (lockstep from the first) -->
    <param name="lockstep_wait_for_acker" value="true"/>
  </node>
  <node pkg="sgi_control" exec="controller_node" name="controller_node"
        namespace="$(var namespace)" output="screen" respawn="$(var respawn)">
    <param from="$(var controller_params)"/>
    <param name="placement" value="$(var placement)"/>
    <param name="bridge_node" value="sim_node"/>
    <param name="use_sim_time" value="true"/>
  </node>
  <node pkg="sgi_recording" exec="recorder_node" name="recorder_node"
        namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
        if="$(var recorder)">
    <param from="$(var recorder_params)"/>
    <param name="output_dir" value="$(var output_dir)"/>
    <param name="use_sim_time" value="true"/>
  </node>
</launch>
