"""A reader that stalls: does every writer's stream survive it over Fast DDS?

Run: python bench/bench_shm_stall.py [--trials 6] [--stall 3] [--profile FILE]
                                      [--shm-healthy-check-ms MS] [--range LOCALHOST]

Per trial, three processes on their own domain: a reader of two topics and two
writers, each publishing a counter at 1 kHz with the suite's sensor QoS (reliable,
KEEP_LAST 5000, as the sim's states reach the recorder).  The reader is frozen with
SIGSTOP for ``--stall`` seconds, twice, and continued; the writers then stop, and the
reader counts what it received of each.  A writer whose samples stopped arriving for
good is a lost stream: the reliable protocol never repaired it.

A frozen process cannot show Fast DDS's shared-memory watchdog that it is alive, and
after ``healthy_check_timeout_ms`` (Fast DDS: 1 s; ``--shm-healthy-check-ms`` sets it)
a writer may lose its way to it.  What it measured: README, "hopper launch", and
docs/performance.md, "On 2026-12-25 from 10:16".
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TOPICS = ("/hopper_stall/a", "/hopper_stall/b")
RATE_HZ = 1000.0
#: shared memory with a given health-check timeout, UDP on the loopback only
PATIENT_SHM = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <transport_descriptors>
    <transport_descriptor><transport_id>shm</transport_id><type>SHM</type>
      <healthy_check_timeout_ms>{ms}</healthy_check_timeout_ms></transport_descriptor>
    <transport_descriptor><transport_id>udp</transport_id><type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList></transport_descriptor>
  </transport_descriptors>
  <participant profile_name="patient_shm" is_default_profile="true"><rtps>
    <builtin><initialPeersList><locator><udpv4><address>127.0.0.1</address></udpv4></locator>
    </initialPeersList></builtin>
    <userTransports><transport_id>shm</transport_id><transport_id>udp</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
  </rtps></participant>
</profiles></dds>
"""


def _node(role: str, seconds: float) -> None:
    """One process: ``read`` (prints its counts at the end) or a writer of TOPICS[i]."""
    import rclpy
    from std_msgs.msg import UInt64

    from hopper_sim.ros import qos
    rclpy.init()
    node = rclpy.create_node(f"hopper_stall_{role}")
    end = time.monotonic() + seconds
    if role == "read":
        got = {t: [0, -1] for t in TOPICS}     # count, last value

        def on(topic: str):
            def cb(m) -> None:
                got[topic][0] += 1
                got[topic][1] = m.data
            return cb
        for t in TOPICS:
            node.create_subscription(UInt64, t, on(t), qos.SENSOR_QOS)
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(" ".join(f"{c} {last}" for c, last in got.values()), flush=True)
    else:
        pub = node.create_publisher(UInt64, TOPICS[int(role)], qos.SENSOR_QOS)
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        k = 0
        while time.monotonic() < end:
            pub.publish(UInt64(data=k))
            k += 1
            time.sleep(1.0 / RATE_HZ)
        print(k, flush=True)
        time.sleep(2.0)        # repairs still answered while the reader catches up
    node.destroy_node()
    rclpy.try_shutdown()


def trial(env: dict[str, str], stall: float) -> list[tuple[int, int, int]]:
    """(sent, received, last received) per writer."""
    cmd = [sys.executable, __file__, "--role"]
    write_s = 6.0 + 2 * stall
    procs = [subprocess.Popen(cmd + ["read", str(write_s + 6.0)], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.5)
        procs += [subprocess.Popen(cmd + [str(i), str(write_s)], env=env, text=True,
                                   stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
                  for i in range(len(TOPICS))]
        time.sleep(3.0)
        for pause in (2.0, 0.0):
            os.kill(procs[0].pid, signal.SIGSTOP)
            time.sleep(stall)
            os.kill(procs[0].pid, signal.SIGCONT)
            time.sleep(pause)
        outs = [p.communicate(timeout=write_s + 30)[0].split() for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.kill()
                p.wait()
    read = [int(x) for x in outs[0]]
    return [(int(outs[1 + i][0]), read[2 * i], read[2 * i + 1]) for i in range(len(TOPICS))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--stall", type=float, default=3.0, help="seconds per SIGSTOP")
    ap.add_argument("--profile", default="", help="a Fast DDS XML profile for all three")
    ap.add_argument("--shm-healthy-check-ms", type=int, default=0,
                    help="instead of --profile: shared memory with this health-check timeout")
    ap.add_argument("--range", default="LOCALHOST", help="ROS_AUTOMATIC_DISCOVERY_RANGE")
    ap.add_argument("--domain-id", type=int, default=94)
    ap.add_argument("--role", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role:
        _node(a.role[0], float(a.role[1]))
        return 0
    from hopper_sim.app import system
    # not launcher.ros_env: it would give the trials the suite's profile when none is asked
    env = {k: v for k, v in os.environ.items() if k not in system.DDS_PROFILE_CHOSEN}
    env.update(ROS_DOMAIN_ID=str(a.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=a.range)
    if a.shm_healthy_check_ms > 0:
        tmp = tempfile.TemporaryDirectory()
        a.profile = str(Path(tmp.name) / "patient_shm.xml")
        Path(a.profile).write_text(PATIENT_SHM.format(ms=a.shm_healthy_check_ms))
    if a.profile:
        env[system.DDS_PROFILE_VAR] = str(Path(a.profile).resolve())
    what = f"shared memory's healthy_check_timeout_ms {a.shm_healthy_check_ms}" \
        if a.shm_healthy_check_ms > 0 else f"profile {a.profile or '(none: Fast DDS defaults)'}"
    print(f"{a.trials} trials, reader stalled twice for {a.stall:g} s; {what}, range "
          f"{a.range}", flush=True)
    lost = short = 0
    for i in range(a.trials):
        rows = trial(env, a.stall)
        # a stream that survived ends at the writer's last sample (sent - 1)
        gone = [t for t, (sent, _, last) in zip(TOPICS, rows) if last < sent - 1]
        lost += bool(gone)
        short += not gone and any(r < s for s, r, _ in rows)
        print(f"trial {i + 1}: " + "; ".join(
            f"{t}: sent {s}, received {r}, last {last}" for t, (s, r, last) in zip(TOPICS, rows))
            + (f" -> LOST {', '.join(gone)}" if gone else ""), flush=True)
    print(f"a writer's stream lost for good in {lost} of {a.trials} trials; samples missing "
          f"from a stream that went on in {short}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
