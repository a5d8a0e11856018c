<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Opt-in Fast DDS profile of the hopper suite:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds.xml
  before `hopper launch`, `ros2 run` or `ros2 launch` (the nodes inherit it).  ROS's QoS
  settings still apply on top (reliability, durability, depth).  Not the default: with
  it, one full test run lost the controller's commands to a recorder stopped (SIGSTOP)
  for 3 s and continued, in test_lockstep_keeps_pace_with_its_recorder (README).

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
