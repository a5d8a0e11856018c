"""The sim's and the controller's work per lockstep step, without DDS's transport.

Both nodes in one process, wired by hand: the sim's six state messages go to the
controller's subscription callbacks (the nodes' guarded wrappers, as the executor
calls them), the controller's command to the sim's.  Every publish still goes
through rclpy and Fast DDS, to no subscriber: both nodes' inputs are remapped to
topics nobody publishes, so nothing is delivered in the process.  Measured in the
same run: what the DDS floor's processes (``ddsfloor``) do with the same eight
messages a step, a bare publish each and a counting callback.  The difference is the
nodes' own work (parsing, the physics tick, the controller, packing, bookkeeping),
free of the two cores' scheduling, which moves ``hopper bench --ros``'s share of the
floor by +-10 points: a change to a node's step shows here at a microsecond.

    python -m hopper_sim.app.node_step [--steps N] [--json] [--profile]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import asdict, dataclass

from hopper_sim.run import wire

#: the controller's inputs, of the sim's state messages
INPUTS = (wire.JOINT_STATES, wire.ODOM, wire.CONTACT)
#: the floor's messages per step: the sim's state and /clock, the command and the phase
FLOOR_PUBLISHES = len(wire.STATE) + 1 + len(wire.CONTROLLER)
#: the floor's callbacks per step that matter: the answer's (the controller's inputs)
FLOOR_CALLBACKS = len(INPUTS)
#: a domain of its own (nothing is delivered, but the participant still announces itself)
DOMAIN_ID = 97
ROUNDS = 5
#: steps before the rounds: compiled kernels and caches warm (at most the round's)
WARMUP = 2000


@dataclass
class NodeStep:
    """Microseconds per lockstep step (medians of ROUNDS rounds)."""

    sim_us: float          #: the sim's command callback: parse, gate, tick, 6 publishes, ...
    controller_us: float   #: its three input callbacks: parse, assemble, control, 2 publishes
    floor_us: float        #: FLOOR_PUBLISHES bare publishes and FLOOR_CALLBACKS counts
    steps: int             #: lockstep steps the two nodes made (warm-up included)
    answered: int          #: commands the controller published

    @property
    def own_us(self) -> float:
        """The nodes' own work beyond the floor's, per step."""
        return self.sim_us + self.controller_us - self.floor_us


def _ros_args() -> list[str]:
    from hopper_sim.app import system
    from hopper_sim.model import conventions as cv
    from hopper_sim.run import scenario
    remaps = [a for c in INPUTS for a in ("-r", f"controller:{c.topic}:=node_step/{c.topic}")]
    return ["node_step", "--ros-args", "--log-level", "warn",
            "--params-file", system.default_params_file(),
            "-p", f"scenario:={scenario.resolve('fig10')}",
            "-p", "mode:=lockstep", "-p", "lockstep:=true", "-p", "duration:=1e6",
            "-p", "wait_for_subscribers:=0", *remaps,
            "-r", f"sim:{cv.TOPIC_COMMAND}:=node_step/{cv.TOPIC_COMMAND}"]


def measure(steps: int = 10000, profile: str = "") -> NodeStep:
    """Init rclpy (the caller's process must not have; $ROS_DOMAIN_ID, else DOMAIN_ID),
    make the two nodes, step them ``ROUNDS`` times ``steps`` steps after a warm-up, and
    shut down.  ``profile``: a path for cProfile's stats of one more round."""
    os.environ.setdefault("ROS_DOMAIN_ID", str(DOMAIN_ID))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    from hopper_sim.model import conventions as cv
    from hopper_sim.ros import controller_node, qos, sim_node, spin
    from hopper_sim.ros.codec import msg_class

    rclpy.init(args=_ros_args())
    callbacks: dict[tuple[str, str], object] = {}
    subscribe = spin.HopperNode.subscribe

    def capture(self, msg_type, topic, cb, qos_profile):
        sub = subscribe(self, msg_type, topic, cb, qos_profile)
        callbacks[self.get_name(), topic] = sub.callback
        return sub
    spin.HopperNode.subscribe = capture
    try:
        ctl = controller_node.ControllerNode()
        sim = sim_node.SimNode()
    finally:
        spin.HopperNode.subscribe = subscribe
    try:
        ctl_in = {sim.resolve_topic_name(c.topic): callbacks["controller", c.topic]
                  for c in INPUTS}                                 # by the sim's names
        on_command = callbacks["sim", cv.TOPIC_COMMAND]
        to_ctl: list[tuple[str, bytes]] = []
        to_sim: list[tuple[str, bytes]] = []

        def tap(pub, outbox: list) -> None:
            publish, topic = pub.publish, pub.topic_name

            def tapped(data: bytes) -> None:
                publish(data)
                outbox.append((topic, data))
            pub.publish = tapped
        for _, pub in sim.topics:
            tap(pub, to_ctl)
        tap(ctl.cmd_pub, to_sim)
        # what the nodes' handshakes would give: the controller's readers matched (its
        # gate), its word to the sim; then the sim's first state
        ctl.ready = True
        sim.controller_ready = True
        sim._start()
        clock = time.perf_counter

        def run(n: int) -> tuple[float, float]:
            t_sim = t_ctl = 0.0
            for _ in range(n):
                t0 = clock()
                for topic, data in to_ctl:
                    cb = ctl_in.get(topic)
                    if cb is not None:
                        cb(data)
                t1 = clock()
                to_ctl.clear()
                (_, cmd), = to_sim      # exactly one answer per state
                to_sim.clear()
                on_command(cmd)
                t_ctl += t1 - t0
                t_sim += clock() - t1
            return 1e6 * t_sim / n, 1e6 * t_ctl / n

        floor_pub = sim.create_publisher(msg_class(wire.JOINT_STATES.msgtype),
                                         "node_step/floor", qos.SENSOR_QOS)
        payload = wire.state_payloads(sim.row)[0]
        got = [0]

        def count(_data: bytes) -> None:
            got[0] += 1

        def floor(n: int) -> float:
            t0 = clock()
            for _ in range(n):
                for _ in range(FLOOR_PUBLISHES):
                    floor_pub.publish(payload)
                for _ in range(FLOOR_CALLBACKS):
                    count(payload)
            return 1e6 * (clock() - t0) / n

        run(min(WARMUP, steps))
        matched = [p.get_subscription_count() for _, p in sim.topics] + \
            [ctl.cmd_pub.get_subscription_count(), floor_pub.get_subscription_count()]
        if any(matched):
            raise RuntimeError(f"a publish would be delivered in this process: {matched}")
        rounds = [(run(steps), floor(steps)) for _ in range(ROUNDS)]
        if profile:
            import cProfile
            prof = cProfile.Profile()
            prof.enable()
            run(steps)
            prof.disable()
            prof.dump_stats(profile)
        return NodeStep(statistics.median(r[0][0] for r in rounds),
                        statistics.median(r[0][1] for r in rounds),
                        statistics.median(r[1] for r in rounds), sim.k, ctl.answered)
    finally:
        ctl.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown()


def report(m: NodeStep) -> str:
    return (f"the nodes' step in one process, no subscriber (median of {ROUNDS} rounds): "
            f"sim {m.sim_us:.1f} us, controller {m.controller_us:.1f} us; the floor's "
            f"processes {m.floor_us:.1f} us ({FLOOR_PUBLISHES} bare publishes and "
            f"{FLOOR_CALLBACKS} counting callbacks); the nodes' own work beyond it "
            f"{m.own_us:.1f} us per step, their step {(m.sim_us + m.controller_us) / m.floor_us:.2f}x "
            f"the floor's")


def run_isolated(steps: int = 10000, domain_id: int = DOMAIN_ID,
                 timeout: float = 300.0) -> NodeStep:
    """:func:`measure` in a child process (rclpy initialised there only)."""
    import subprocess
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([sys.executable, "-m", "hopper_sim.app.node_step", "--steps",
                          str(steps), "--json"], env=env, check=True, capture_output=True,
                         text=True, timeout=timeout).stdout
    return NodeStep(**json.loads(out.strip().splitlines()[-1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hopper_sim.app.node_step",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000, help="steps per round")
    ap.add_argument("--json", action="store_true", help="one JSON line (NodeStep)")
    ap.add_argument("--profile", default="", metavar="FILE",
                    help="cProfile stats of one more round into FILE")
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error("--steps must be at least 1")
    m = measure(a.steps, a.profile)
    print(json.dumps(asdict(m)) if a.json else report(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
