<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The hopper suite's Fast DDS profile.  `hopper launch` gives it to its nodes unless the
  user has chosen a profile (FASTRTPS_DEFAULT_PROFILES_FILE, FASTDDS_DEFAULT_PROFILES_FILE
  or ./DEFAULT_FASTRTPS_PROFILES.xml); with `ros2 run` or `ros2 launch`:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds.xml
  ROS's QoS settings still apply on top (reliability, durability, depth).

  Why: a node's end waits until every reliable reader has acknowledged its last samples
  (the sim's states and the controller's commands reach the recorder, the last
  /diagnostics status too).  A reader acknowledges on the writer's heartbeat, which Fast
  DDS sends every 3 s by default, so each node's exit waited up to 3 s on samples that
  had long arrived.  Every 100 ms it waits at most that; in realtime the round trip's
  p99 came down with it too (bench/bench_dds_profile.py).  It leaves the NACK
  suppression at Fast DDS's 0, though that wakes each participant's event thread with
  every sample: at 10 ms lockstep ran 1.14x as fast, but a reader frozen for seconds
  lost a stream twice as often, and realtime gained nothing (README, "hopper launch").

  Neither this nor Fast DDS's defaults survive a reader frozen (SIGSTOP, a debugger)
  well past the shared-memory watchdog's 1 s: a writer's stream to it may stop for good
  (bench/bench_shm_stall.py; README, "hopper launch", says why this profile does not
  lengthen the watchdog).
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
