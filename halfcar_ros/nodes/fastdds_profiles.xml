<?xml version="1.0" encoding="UTF-8"?>
<!--
  halfcar_ros's Fast DDS profile (loaded by every halfcar_ros process through
  FASTRTPS_DEFAULT_PROFILES_FILE, unless that variable is already set; see
  halfcar_ros/nodes/middleware.py, which also sets RMW_FASTRTPS_USE_QOS_FROM_XML=1).  Four
  changes to the defaults:

  * historyMemoryPolicy DYNAMIC_REUSABLE for every writer and reader (rmw_fastrtps's is
    PREALLOCATED_WITH_REALLOC).  That policy grows a full history's pool by a tenth of its size at
    once, inside the publish (or, in one process, the delivery) that finds it full: a realtime
    history 30000 deep grew 60 times in a 30 s run, and from 11 s on (11.1, 12.3, 13.5, 14.9 s and
    so on) each growth (1000 to 2700 samples) made the plant's tick 1 to 2.3 ms late.
    DYNAMIC_REUSABLE allocates one sample at a time and reuses it, for the same memory.
    rmw_fastrtps takes this policy from the file only with RMW_FASTRTPS_USE_QOS_FROM_XML=1, and
    then also the publish mode, data sharing and the discovery histories, so the file sets those
    as rmw_fastrtps does (synchronous publishing, no data sharing, reallocating discovery
    histories).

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
    10000 should.  Memory is still allocated as samples arrive.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="halfcar_ros_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
        <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
      </builtin>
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
        <nanosec>50000000</nanosec>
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
