<?xml version="1.0" encoding="UTF-8"?>
<!--
  halfcar_ros's Fast DDS profile (loaded by every halfcar_ros process through
  FASTRTPS_DEFAULT_PROFILES_FILE, unless that variable is already set; see
  halfcar_ros/nodes/middleware.py).

  A reliable reader acknowledges a sample only when the writer sends a heartbeat; Fast DDS's
  default periodic heartbeat is 3 s.  Each node waits at its end until its last messages are
  acknowledged (wait_for_all_acked), so with the default every run ended with a 0.3-3 s wait
  (2.5-3 s measured in most runs).  A 50 ms period makes that wait ~10 ms and costs nothing
  measurable during the run (lockstep step time A/B within noise).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="halfcar_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
