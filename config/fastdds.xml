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
  p99 came down with it too (bench/bench_dds_profile.py).

  And a NACK suppression of 10 ms instead of Fast DDS's 0: a reliable writer restarts
  the suppression timer of each matched reader with every sample it sends, and a timer
  at 0 has always expired, so each sample woke the participant's event thread (the
  `dds.ev` thread, ~7 times a lockstep step in the sim), which preempted the publishing
  thread.  A running timer is not restarted, so at 10 ms it wakes that thread at most
  100 times a second per reader: lockstep runs faster, realtime gains nothing.  What it
  costs: a reader's request to resend a sample sent less than 10 ms before is ignored,
  and asked again on the next heartbeat; a reader frozen for seconds loses a stream
  more often (README, "hopper launch").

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
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
