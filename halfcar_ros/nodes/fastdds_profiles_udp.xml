<?xml version="1.0" encoding="UTF-8"?>
<!--
  halfcar_ros's Fast DDS profile for a process on one of two hosts (the rig or the ECU), or in
  one of the network namespaces that emulate them (halfcar_ros/graph/netns.py; the environment
  comes from halfcar_ros/graph/dds_env.py).  Everything goes over UDPv4, so every message
  between the hosts really crosses the link:

  * the builtin transports are off (no shared memory, which Fast DDS would otherwise use between
    processes that share /dev/shm, as namespaces on one machine do) and one UDPv4 transport is
    the only one;
  * maxMessageSize 1472 bytes (Fast DDS default 65500): one RTPS message fits one Ethernet frame
    (1500 bytes less the IP and UDP headers), so the kernel never fragments a datagram.  A
    datagram of n IP fragments is lost when any one is (5 % loss: 44 fragments, 90 %); bigger
    samples, and the retransmissions that group many samples, are split by RTPS instead
    (DATA_FRAG), whose fragments are repaired one by one.

  The writer and reader profiles are those of fastdds_profiles.xml (the same history limits and
  heartbeat; test/graph/test_dds_env.py checks that they stay equal).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>halfcar_ros_udpv4</transport_id>
      <type>UDPv4</type>
      <maxMessageSize>1472</maxMessageSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="halfcar_ros_udp_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>halfcar_ros_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="halfcar_ros_writer" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
      </resourceLimitsQos>
    </topic>
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
  <data_reader profile_name="halfcar_ros_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>
