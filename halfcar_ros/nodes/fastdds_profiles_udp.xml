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

  * nackSupressionDuration 5 ms (default 0; 50 ms in fastdds_profiles.xml).  With 0, every sample
    sent to a reader in another process arms the writer's timer to fire at once, a wake-up of its
    event thread per message and reader (on a 2-core machine, beside the lockstep critical path).
    With 5 ms it is armed at most once per 5 ms.  A NACK for a sample sent less than 5 ms ago waits
    for the next heartbeat (50 ms), which a UDP link's loss makes real, so the window stays a tenth
    of the heartbeat.  doc/performance.md (Two hosts) has the measurements.
  The writer and reader profiles are otherwise those of fastdds_profiles.xml (the same history
  memory policy and limits, and heartbeat), and so are the discovery histories;
  test/graph/test_dds_env.py checks that they stay equal.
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
      <builtin>
        <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
        <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
      </builtin>
      <userTransports>
        <transport_id>halfcar_ros_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="halfcar_ros_writer" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    <qos>
      <publishMode>
        <kind>SYNCHRONOUS</kind>
      </publishMode>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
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
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>5000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
  <data_reader profile_name="halfcar_ros_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>
