"""Benchmark the sim's and the controller's work per lockstep step, without DDS's transport.

Run: python bench/bench_node_step.py [--steps 10000] [--profile]

Both nodes in this process, wired by hand: the sim's six state messages go to the
controller's subscription callbacks, the controller's command to the sim's.  Every
publish still goes through rclpy and Fast DDS, to no subscriber.  Prints us per step
for each node, and, measured in the same run, what the DDS floor's processes do with
the same eight messages per step (``hopper_sim.app.ddsfloor``: a bare publish each
and a counting callback).  The difference is the nodes' own work: parsing, the
physics tick, the controller, packing and bookkeeping.  Unlike ``hopper bench --ros``
it is free of the two cores' scheduling noise, so a change to a node's step can be
compared at a microsecond.  --profile adds the top functions by own time.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
ROOT = Path(__file__).resolve().parents[1]

#: the floor's messages per step: the sim's six, the command and the phase
FLOOR_PUBLISHES = 8


def _capture_callbacks(cls, into: dict):
    """Each subscription's callback (the node's guarded wrapper) by (node, topic as given)."""
    subscribe = cls.subscribe

    def capture(self, msg_type, topic, cb, qos):
        sub = subscribe(self, msg_type, topic, cb, qos)
        into[(self.get_name(), topic)] = sub.callback
        return sub
    cls.subscribe = capture


def _tap(pub, outbox: list) -> None:
    """Hand every payload ``pub`` publishes on, after the real publish."""
    publish, topic = pub.publish, pub.topic_name

    def tapped(data: bytes) -> None:
        publish(data)
        outbox.append((topic, data))
    pub.publish = tapped


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "97")       # nothing else to discover
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    from hopper_sim.model import conventions as cv
    from hopper_sim.ros import controller_node, qos, sim_node, spin
    from hopper_sim.ros.codec import msg_class
    from hopper_sim.run import wire

    rclpy.init(args=["bench_node_step", "--ros-args", "--log-level", "warn",
                     "--params-file", str(ROOT / "config" / "hopper.yaml"),
                     "-p", f"scenario:={ROOT / 'config' / 'scenarios' / 'fig10.yaml'}",
                     "-p", "mode:=lockstep", "-p", "lockstep:=true",
                     "-p", "duration:=1e6", "-p", "wait_for_subscribers:=0",
                     # the inputs of both nodes on topics nobody publishes: no publish
                     # is delivered in this process (the callbacks are fed by hand)
                     *(a for t in (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT)
                       for a in ("-r", f"controller:{t}:=bench_node_step/{t}")),
                     "-r", f"sim:{cv.TOPIC_COMMAND}:=bench_node_step/{cv.TOPIC_COMMAND}"])
    callbacks: dict[str, object] = {}
    _capture_callbacks(spin.HopperNode, callbacks)
    ctl = controller_node.ControllerNode()
    sim = sim_node.SimNode()
    ctl_in = {sim.resolve_topic_name(t): callbacks["controller", t]    # by the sim's names
              for t in (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT)}
    on_command = callbacks["sim", cv.TOPIC_COMMAND]
    to_ctl: list = []
    to_sim: list = []
    for _, pub in sim.topics:
        _tap(pub, to_ctl)
    _tap(ctl.cmd_pub, to_sim)
    # as the nodes' own handshakes would: the controller's readers matched (its gate),
    # the controller's word to the sim, then the sim's first state
    ctl.ready = True
    sim.controller_ready = True
    sim._start()
    clock = time.perf_counter

    def run(steps: int) -> tuple[float, float]:
        t_sim = t_ctl = 0.0
        for _ in range(steps):
            t0 = clock()
            for topic, data in to_ctl:
                cb = ctl_in.get(topic)
                if cb is not None:
                    cb(data)
            t1 = clock()
            to_ctl.clear()
            (_, cmd), = to_sim
            to_sim.clear()
            on_command(cmd)
            t_ctl += t1 - t0
            t_sim += clock() - t1
        return 1e6 * t_sim / steps, 1e6 * t_ctl / steps

    # the floor's step: a bare publish of each message and a callback that counts
    floor_pub = sim.create_publisher(msg_class(wire.JOINT_STATES.msgtype),
                                     "/bench_node_step/floor", qos.SENSOR_QOS)
    payload = wire.state_payloads(sim.row)[0]
    got = {"c": 0}

    def count(_data: bytes) -> None:
        got["c"] += 1

    def floor(steps: int) -> float:
        t0 = clock()
        for _ in range(steps):
            for _ in range(FLOOR_PUBLISHES):
                floor_pub.publish(payload)
            for _ in range(3):
                count(payload)
        return 1e6 * (clock() - t0) / steps

    run(2000)                              # the compiled kernels and caches warm
    matched = [p.get_subscription_count() for _, p in sim.topics] + \
        [ctl.cmd_pub.get_subscription_count()]
    assert not any(matched), f"a publish would be delivered in this process: {matched}"
    rounds = [(run(a.steps), floor(a.steps)) for _ in range(5)]
    s = statistics.median(r[0][0] for r in rounds)
    c = statistics.median(r[0][1] for r in rounds)
    f = statistics.median(r[1] for r in rounds)
    print(f"nodes' step in one process, no subscriber (median of 5 rounds of {a.steps} "
          f"steps, fig10 from rest, t = {sim.sim.t:.1f} s at the end):")
    print(f"  sim {s:.1f} us (command callback: parse, gate, tick, pack, 6 publishes, "
          f"bookkeeping)")
    print(f"  controller {c:.1f} us (3 input callbacks: parse, assemble, control, "
          f"2 publishes)")
    print(f"  the floor's processes, same run: {f:.1f} us ({FLOOR_PUBLISHES} bare publishes, "
          f"{f / FLOOR_PUBLISHES:.2f} us each, and 3 counting callbacks)")
    print(f"  the nodes' own work beyond the floor's: {s + c - f:.1f} us per step; the two "
          f"nodes' step is {(s + c) / f:.2f}x the floor's (a ratio: this machine drifts)")
    if a.profile:
        prof = cProfile.Profile()
        prof.enable()
        run(a.steps)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)
    ctl.destroy_node()
    sim.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
