"""The DDS floor of lockstep: how fast a bare state -> answer exchange runs here.

No physics, no controller, no message conversion: a ``state`` process publishes
``n + extra`` pre-serialised JointState messages per step (the sim's QoS), an
``answer`` process answers once it has the first ``n`` (the controller's QoS),
and optionally a ``listen`` process takes everything (the recorder's load).  The
node suite's step is n = 3 (the controller's inputs), extra = 3 (foot, foot
wrench, clock) with the recorder listening, and two answers: the command, which
the state process waits for, and then the controller phase (a std_msgs/UInt8 that
only the recorder takes), as the controller publishes them.  ``hopper bench
--ros`` runs it next to the node suite, so the lockstep figure can be read
against what rclpy and Fast DDS allow on the machine.

    python -m hopper_sim.app.ddsfloor answer N [ANSWERS]
    python -m hopper_sim.app.ddsfloor listen N_ALL [NICE]   (NICE: its executor thread's)
    python -m hopper_sim.app.ddsfloor state N_ALL STEPS      (prints s/step: mean, median)
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

TOPIC = "/hopper_floor/s{}"
ANSWER = "/hopper_floor/answer"
PHASE = "/hopper_floor/phase"    #: the second answer (the controller's phase)


def _node(role: str):
    import rclpy
    from rclpy.node import Node

    from hopper_sim.ros import spin
    from hopper_sim.ros.codec import msg_class
    from hopper_sim.run import wire
    rclpy.init()
    js = wire.JOINT_STATES   # the sim's /joint_states bytes: what the floor carries
    data = js.pack([{"hip": 0.1, "w": 1.0, "chi": 0.05}.get(n, 0) for n in js.names])
    node = Node(f"hopper_floor_{role}")
    ex = spin.make_executor()
    ex.add_node(node)
    return rclpy, node, ex, msg_class(js.msgtype), data


def state(n: int, steps: int) -> tuple[float, float]:
    """Run ``steps`` exchanges once the answer is matched; returns seconds per step,
    the mean and the median."""
    rclpy, node, ex, JointState, data = _node("state")
    from hopper_sim.ros import qos
    pubs = [node.create_publisher(JointState, TOPIC.format(i), qos.SENSOR_QOS) for i in range(n)]
    done = {"k": 0}
    answered: list[float] = []     # perf_counter at each answer

    def on_answer(_data: bytes) -> None:
        answered.append(time.perf_counter())
        done["k"] += 1
        if done["k"] < steps:
            for p in pubs:
                p.publish(data)

    node.create_subscription(JointState, ANSWER, on_answer, qos.COMMAND_IN_QOS, raw=True)
    end = time.monotonic() + 20.0
    while (pubs[0].get_subscription_count() < 1 or node.count_publishers(ANSWER) < 1) \
            and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    time.sleep(0.5)       # let the other side's discovery settle too
    t0 = time.perf_counter()
    for p in pubs:
        p.publish(data)
    while done["k"] < steps and time.perf_counter() - t0 < 60.0:
        ex.spin_once(timeout_sec=1.0)
    per_step = (time.perf_counter() - t0) / max(done["k"], 1)
    node.destroy_node()
    rclpy.try_shutdown()
    if done["k"] < steps:
        raise RuntimeError(f"only {done['k']} of {steps} exchanges in 60 s")
    return per_step, statistics.median(b - a for a, b in zip([t0] + answered, answered))


def serve(role: str, n: int, answers: int = 1, nice: int = 0) -> None:
    """``answer``: publish once all n of a step are in (the answer, then ``answers - 1``
    phases); ``listen``: take everything, its executor thread at ``nice`` (as a
    lockstep suite's recorder runs: RecordNodeParams.nice)."""
    rclpy, node, ex, JointState, data = _node(role)
    from std_msgs.msg import UInt8

    from hopper_sim.ros import qos, spin
    niced = spin.set_thread_nice(node, nice)
    from hopper_sim.run import wire
    pub = node.create_publisher(JointState, ANSWER, qos.COMMAND_QOS) if role == "answer" else None
    phases = [node.create_publisher(UInt8, PHASE, qos.COMMAND_QOS)] * (answers - 1) \
        if role == "answer" else []
    phase = wire.phase_payload(2)
    got = {"c": 0}

    def on_state(_data: bytes) -> None:
        got["c"] += 1
        if pub is not None and got["c"] == n:
            got["c"] = 0
            pub.publish(data)
            for p in phases:
                p.publish(phase)

    for i in range(n):
        node.create_subscription(JointState, TOPIC.format(i), on_state, qos.SENSOR_QOS, raw=True)
    if role == "listen":
        node.create_subscription(JointState, ANSWER, on_state, qos.COMMAND_IN_QOS, raw=True)
        node.create_subscription(UInt8, PHASE, on_state, qos.COMMAND_IN_QOS, raw=True)
    seen = False
    end = time.monotonic() + 120.0
    while time.monotonic() < end:   # until the state process has come and gone
        ex.spin_once(timeout_sec=0.2)
        up = node.count_publishers(TOPIC.format(0)) > 0
        if seen and not up:
            break
        seen = seen or up
    spin.restore_thread_nice(node, niced)   # its teardown as the suite's recorder's
    node.destroy_node()
    rclpy.try_shutdown()


def measure(n: int, steps: int = 5000, listener: bool = False, extra: int = 0,
            answers: int = 1) -> float:
    """Seconds per step of the bare exchange, with helper processes cleaned up."""
    return measure_steps(n, steps, listener, extra, answers)[0]


def _at_priority(rt_priority: int):
    """preexec_fn: the process (and the threads it starts) at SCHED_RR ``rt_priority``, as
    ``hopper launch --rt-priority`` runs the suite in lockstep; None for 0."""
    if rt_priority <= 0:
        return None

    def setup() -> None:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(rt_priority))
    return setup


def measure_steps(n: int, steps: int = 5000, listener: bool = False,
                  extra: int = 0, answers: int = 1, rt_priority: int = 0,
                  listener_nice: int = 0) -> tuple[float, float]:
    """:func:`measure`: seconds per step, the mean and the median step; ``rt_priority`` > 0:
    every process at that SCHED_RR priority (the floor of a suite run so);
    ``listener_nice``: the listener's executor thread at that nice."""
    from hopper_sim.app.launcher import ros_env
    cmd = [sys.executable, "-m", "hopper_sim.app.ddsfloor"]
    env = ros_env(None)       # the domain and discovery range hopper launch uses
    rt = _at_priority(rt_priority)
    helpers = [subprocess.Popen(cmd + ["answer", str(n), str(answers)], env=env,
                                preexec_fn=rt)]
    if listener:
        helpers.append(subprocess.Popen(cmd + ["listen", str(n + extra), "1",
                                               str(listener_nice)], env=env, preexec_fn=rt))
    try:
        out = subprocess.run(cmd + ["state", str(n + extra), str(steps)], env=env, check=True,
                             capture_output=True, text=True, timeout=120,
                             preexec_fn=rt).stdout
        mean, median = out.split()[-2:]
        return float(mean), float(median)
    finally:
        for h in helpers:
            try:
                h.wait(timeout=10)
            except subprocess.TimeoutExpired:
                h.kill()
                h.wait()


def main(argv: list[str]) -> int:
    role, n = argv[0], int(argv[1])
    if role == "state":
        print("s/step {:.9f} {:.9f}".format(*state(n, int(argv[2]))))
    else:
        serve(role, n, int(argv[2]) if len(argv) > 2 else 1,
              int(argv[3]) if len(argv) > 3 else 0)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
