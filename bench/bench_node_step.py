"""Benchmark the sim's and the controller's work per lockstep step, without DDS's transport.

Run: python bench/bench_node_step.py [--steps 10000] [--profile] [--pieces]

Both nodes in one process, their callbacks wired by hand, every publish to no
subscriber, against the DDS floor's eight bare publishes a step measured in the same
run (hopper_sim.app.node_step; ``hopper bench --ros`` prints the same line).
--profile adds the top functions by own time.  --pieces adds what the cores the two
nodes call cost a step, each on its own (no rclpy): the integrator's step, the packing
and parsing of each message, the controller's update; what the nodes' step costs beyond
their sum is the nodes' own glue.
"""
from __future__ import annotations

import argparse
import pstats
import sys
import tempfile
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pieces(n: int = 20000) -> list[tuple[str, float]]:
    """(what, us a call) of each core call a lockstep step makes, fastest of 5 repeats."""
    from hopper_control.controller import HopperController
    from hopper_control.params import ControllerParams
    from hopper_control.sensing import Sensed
    from hopper_sim.model.params import SimParams
    from hopper_sim.physics.sim import Simulator
    from hopper_sim.ros.sim_loop import CommandGate
    from hopper_sim.run import wire

    p = SimParams()
    sim = Simulator(p)
    chi = p.actuator.chi_min
    row = sim.step_row(0.0, chi)
    cmd = wire.pack_command(wire.row_stamp_ns(row), 0.1, chi)
    js, odom, contact = wire.state_payloads(row)[:3]
    _, j = wire.parse_joint_states(js)
    _, o = wire.parse_odom(odom)
    ctl, gate, s = HopperController(ControllerParams(), p.model, p.actuator), \
        CommandGate(p.actuator), Sensed()
    calls = {
        "sim: the integrator's step (step_row)": lambda: sim.step_row(0.0, chi),
        "sim: parse the command": lambda: wire.parse_command(cmd),
        "sim: the command's gate": lambda: gate.offer(5, 0.1, chi, 10, True),
        f"sim: pack the {len(wire.STATE)} state messages": lambda: wire.state_payloads(row),
        "sim: pack /clock": lambda: wire.clock_payload(123456789),
        "controller: parse /joint_states": lambda: wire.parse_joint_states(js),
        "controller: parse /odom": lambda: wire.parse_odom(odom),
        "controller: parse /hopper/contact": lambda: wire.parse_contact(contact),
        "controller: finite check": lambda: wire.sensed_finite(j, o),
        "controller: sensed state and update": lambda: ctl.update(
            wire.sensed_from_messages(j, o, 1, s)),
        "controller: pack the command and the phase": lambda: (
            wire.pack_command(1000000, 0.1, chi), wire.phase_payload(2)),
    }
    out = []
    for what, f in calls.items():
        f()
        out.append((what, 1e6 * min(timeit.repeat(f, number=n, repeat=5)) / n))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--pieces", action="store_true")
    a = ap.parse_args()
    from hopper_sim.app import node_step
    with tempfile.TemporaryDirectory() as tmp:
        prof = str(Path(tmp) / "node_step.prof") if a.profile else ""
        print(node_step.report(node_step.measure(a.steps, prof)))
        if prof:
            pstats.Stats(prof).sort_stats("tottime").print_stats(20)
    if a.pieces:
        got = pieces()
        for what, us in got:
            print(f"  {what:<45} {us:6.2f} us")
        print(f"  {'sum':<45} {sum(us for _, us in got):6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
