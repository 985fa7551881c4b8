<?xml version="1.0"?>
<!--
  The lab graph of one rig: bridge_node (intruder board), controller_node, recorder_node,
  release_node (release board), each with the parameter file its package ships.

    ros2 launch sgi_bringup lab.launch.xml intruder_url:=http://<intruder-ip> \
        release_url:=http://<release-ip> namespace:=/rig_a domain:=42

  Without ROS 2 launch (the pip install): sgi_lab lab intruder_url:=... (the same file).
  The trial itself is a command, not a node: ros2 run sgi_release trial ... (under a
  namespace add: -r __ns:=/rig_a).
-->
<launch>
  <arg name="namespace" default="/" description="ROS namespace of this rig, e.g. /rig_a"/>
  <arg name="domain" default="$(env ROS_DOMAIN_ID 42)" description="ROS_DOMAIN_ID of every node"/>
  <arg name="intruder_url" default="http://127.0.0.1:8080" description="intruder board, http://host[:port]"/>
  <arg name="release_url" default="http://127.0.0.1:8081" description="release board, http://host[:port]"/>
  <arg name="placement" default="onboard" description="onboard (the board decides) or offboard"/>
  <arg name="output_dir" default="runs/bags" description="folder of the recorder's bags"/>
  <arg name="recorder" default="true" description="start recorder_node"/>
  <arg name="release" default="true" description="start release_node"/>
  <arg name="respawn" default="false" description="restart a node that exits"/>
  <arg name="bridge_params" default="$(find-pkg-share sgi_bridge)/config/bridge_node.yaml"/>
  <arg name="controller_params" default="$(find-pkg-share sgi_control)/config/controller_node.yaml"/>
  <arg name="recorder_params" default="$(find-pkg-share sgi_recording)/config/recorder_node.yaml"/>
  <arg name="release_params" default="$(find-pkg-share sgi_release)/config/release_node.yaml"/>

  <set_env name="ROS_DOMAIN_ID" value="$(var domain)"/>
  <set_env name="ROS_AUTOMATIC_DISCOVERY_RANGE" value="LOCALHOST"/>

  <node pkg="sgi_bridge" exec="bridge_node" name="bridge_node" namespace="$(var namespace)"
        output="screen" respawn="$(var respawn)">
    <param from="$(var bridge_params)"/>
    <param name="device_url" value="$(var intruder_url)"/>
  </node>
  <node pkg="sgi_control" exec="controller_node" name="controller_node"
        namespace="$(var namespace)" output="screen" respawn="$(var respawn)">
    <param from="$(var controller_params)"/>
    <param name="placement" value="$(var placement)"/>
  </node>
  <node pkg="sgi_recording" exec="recorder_node" name="recorder_node"
        namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
        if="$(var recorder)">
    <param from="$(var recorder_params)"/>
    <param name="output_dir" value="$(var output_dir)"/>
  </node>
  <node pkg="sgi_release" exec="release_node" name="release_node" namespace="$(var namespace)"
        output="screen" respawn="$(var respawn)" if="$(var release)">
    <param from="$(var release_params)"/>
    <param name="device_url" value="$(var release_url)"/>
  </node>
</launch>
