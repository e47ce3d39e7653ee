<?xml version="1.0" encoding="UTF-8" ?>
<!--
  damper_ros: a Fast DDS profile that keeps every DDS socket of the processes that load it on
  the loopback interface (UDPv4 on 127.0.0.1, plus shared memory), so nothing is reachable
  from another host.  Use it with
    FASTRTPS_DEFAULT_PROFILES_FILE=<this file> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  for damper_node and for every process that talks to it on this machine.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>damper_ros_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>damper_ros_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="damper_ros_loopback_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>damper_ros_shm</transport_id>
        <transport_id>damper_ros_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
