"""Benchmark the record node's service answers while it records (real DDS, two processes).

Run: python bench/bench_record_services.py [--seconds 10] [--outstanding 4]
A record process takes the sim's five state streams at 1 kHz from this process,
which also keeps ``--outstanding`` parameter sets (a read-only one: refused)
in flight; prints the answers per second, their latency (p50, p99, max) and
the messages the bag holds against those sent.  The recorder spins in batches
(hopper_sim.ros.spin): what a batch takes bounds how fast it answers.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--outstanding", type=int, default=4)
    ap.add_argument("--domain", type=int, default=206)
    a = ap.parse_args()
    import os

    import numpy as np

    from hopper_sim.app.launcher import ros_env
    env = ros_env(a.domain)
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"],
                      ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.experimental import EventsExecutor

    from hopper_sim.ros import qos
    from hopper_sim.ros.codec import msg_class
    from hopper_sim.run import wire

    tmp = Path(tempfile.mkdtemp())
    log = open(tmp / "record.log", "w")
    rec = subprocess.Popen([sys.executable, "-m", "hopper_sim.app.cli", "record", "--ros-args",
                            "-p", f"bag:={tmp / 'bag'}"], env=env, stdout=log,
                           stderr=subprocess.STDOUT)
    try:
        rclpy.init()
        node = rclpy.create_node("bench_record_services")
        ex = EventsExecutor()
        ex.add_node(node)
        client = node.create_client(SetParameters, "/record/set_parameters")
        pubs = [(node.create_publisher(msg_class(w.msgtype), w.topic, qos.SENSOR_QOS), w.template)
                for w in wire.STATE]
        if not client.wait_for_service(timeout_sec=30):
            raise RuntimeError("no recorder")
        while pubs[0][0].get_subscription_count() < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        request = SetParameters.Request(parameters=[Parameter(
            name="topics", value=ParameterValue(type=4, string_value="x"))])
        pending: list = []
        latency: list[float] = []
        start, k = time.monotonic(), 0
        while time.monotonic() - start < a.seconds:
            k += 1
            for pub, data in pubs:
                pub.publish(data)
            while len(pending) < a.outstanding:
                pending.append((client.call_async(request), time.monotonic()))
            ex.spin_once(timeout_sec=0)
            now = time.monotonic()
            latency += [now - at for f, at in pending if f.done()]
            pending = [(f, at) for f, at in pending if not f.done()]
            delay = start + k / 1000.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        node.destroy_node()
        rclpy.try_shutdown()
        rec.send_signal(2)
        rec.wait(timeout=30)
        lat = np.array(latency) * 1e3
        print(f"record node services: {len(lat) / a.seconds:.0f} answers/s with "
              f"{a.outstanding} in flight, latency p50 {np.median(lat):.1f} ms, p99 "
              f"{np.percentile(lat, 99):.1f} ms, max {lat.max():.1f} ms; {k} states sent "
              f"x {len(pubs)} topics")
        print("  " + (tmp / "record.log").read_text().splitlines()[-1].split("]: ", 1)[-1][:200])
    finally:
        if rec.poll() is None:
            rec.kill()
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
