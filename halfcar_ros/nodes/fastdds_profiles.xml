<?xml version="1.0" encoding="UTF-8"?>
<!--
  halfcar_ros's Fast DDS profile (loaded by every halfcar_ros process through
  FASTRTPS_DEFAULT_PROFILES_FILE, unless that variable is already set; see
  halfcar_ros/nodes/middleware.py).  Three changes to Fast DDS's defaults:

  * heartbeatPeriod 50 ms (default 3 s).  A reliable reader acknowledges a sample only when the
    writer sends a heartbeat.  Each node waits at its end until its last messages are
    acknowledged (wait_for_all_acked), so with the default every run ended with a 0.3-3 s wait
    (2.5-3 s in most runs); with 50 ms it is ~10 ms.  Lockstep step time A/B: within noise.

  * nackSupressionDuration 50 ms (default 0).  A reliable writer restarts this timer for every
    sample it sends to every reader in another process; with a zero duration the timer fires at
    once, so every publish woke the writer's event thread (a cross-thread wake-up per message and
    reader, a quarter of a composed graph's CPU in a profile).  With 50 ms it is armed at most once
    per 50 ms; a NACK for a sample sent less than 50 ms ago waits for the next heartbeat.  Readers
    on this machine (shared memory) do not lose samples, so nothing waits on it; the two-host UDP
    profile (fastdds_profiles_udp.xml) keeps it at 5 ms, where loss is real.

  * max_samples 100000 for every writer and reader (default 5000).  rmw_fastrtps sets the history
    depth from the ROS QoS (10000 for the graph's topics, up to 100000 for bag_player at full
    speed) but leaves this limit, so a history never held more than 5000 samples, and a reader
    5000 samples behind rejected the newest ones instead of keeping the last `depth`: measured,
    6000 samples sent to a reader that did not take them, it kept samples 0..4999 (in one process
    and across processes); with this profile, 12000 sent, it keeps 2000..11999, as KEEP_LAST
    10000 should.  Memory is still allocated as samples arrive (PREALLOCATED_WITH_REALLOC).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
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
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </nackSupressionDuration>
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
