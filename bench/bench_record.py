"""Benchmark the record node's per-message work, without DDS: its callbacks fed the suite's messages.

Run: python bench/bench_record.py [--states 3000] [--profile]
Prints us per state and per message (checks, the bag write, the frames joiner) for
the messages the sim and controller send per lockstep step; --profile adds the
top functions by own time.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=3000)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    import rclpy

    from hopper_sim.model import conventions as cv
    from hopper_sim.physics.sim import Simulator
    from hopper_sim.ros import record_node
    from hopper_sim.run import wire
    from hopper_sim.run.runner import initial_state
    from hopper_sim.run.scenario import load

    with tempfile.TemporaryDirectory() as tmp:
        rclpy.init(args=["bench_record", "--ros-args", "-p", f"bag:={tmp}/bag", "--log-level",
                         "warn"])
        callbacks = {}
        subscribe = record_node.RecordNode.subscribe

        def capture(self, cls, topic, cb, qos):
            callbacks[topic] = cb
            return subscribe(self, cls, topic, cb, qos)
        record_node.RecordNode.subscribe = capture
        node = record_node.RecordNode()
        sc = load("fig10")
        sim = Simulator(sc.sim)
        sim.reset(initial_state(sim, sc.initial))
        steps = []
        for _ in range(a.states):
            sim.step_fast(0.0, sc.sim.actuator.chi_min)
            row = sim.record_row()
            ns = wire.row_stamp_ns(row)
            msgs = list(zip((c.topic for c in wire.STATE), wire.state_payloads(row)))
            msgs += [(cv.TOPIC_COMMAND, wire.pack_command(ns, 1.0, 0.05)),
                     (cv.TOPIC_CONTROLLER_PHASE, wire.phase_payload(1))]
            steps.append([(callbacks[t], d) for t, d in msgs if t in callbacks])

        def feed() -> None:
            for msgs in steps:
                for cb, data in msgs:
                    cb(data)
        t0 = time.perf_counter()
        feed()
        wall = time.perf_counter() - t0
        n = sum(map(len, steps))
        print(f"record node callbacks: {a.states} states, {n} messages: "
              f"{1e6 * wall / a.states:.1f} us per state, {1e6 * wall / n:.2f} us per message")
        if a.profile:
            prof = cProfile.Profile()
            prof.enable()
            feed()
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(8)
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
