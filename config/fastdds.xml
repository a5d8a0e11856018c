<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the hopper suite: `hopper launch` (hopper_sim/app/launcher.py,
  ros_env) points FASTRTPS_DEFAULT_PROFILES_FILE here unless you have set it or
  FASTDDS_DEFAULT_PROFILES_FILE, or a DEFAULT_FASTRTPS_PROFILES.xml is in the working
  directory.  ROS's QoS settings still apply on top (reliability, durability, depth).

  Why: a node's end waits until every reliable reader has acknowledged its last samples
  (the sim's states and the controller's commands reach the recorder, the last
  /diagnostics status too).  A reader acknowledges on the writer's heartbeat, which Fast
  DDS sends every 3 s by default, so each node's exit waited up to 3 s on samples that
  had long arrived.  Every 100 ms it waits at most that; in realtime the round trip's
  p99 came down with it too (bench/bench_dds_profile.py).  README, "hopper launch".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hopper_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
