"""The ROS 2 node suite end to end: real rclpy, real DDS, separate processes.

Every test has its own ROS_DOMAIN_ID (110 + 20 * xdist worker + test number, or
the next one no other process holds a lock file for: two pytest sessions on
one machine do not meet) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and stops every process it starts:
``hopper launch`` (hopper_sim.app.launcher.launch) stops its children in a
``finally`` (SIGINT, SIGTERM, SIGKILL) and they get SIGTERM if it dies
(PDEATHSIG); processes the tests start themselves are stopped the same way by
the ``procs`` fixture.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from ros_helpers import (  # noqa: F401
    UDP_ONLY_ENV,
    ReaderSide,
    domain,
    log_tail,
    procs,
    ros_env,
    ros_node,
    spin_until,
    stop_group,
)

from hopper_sim.app import launcher
from hopper_sim.run import bag, runner, scenario, wire
from hopper_sim.run.rundata import Run

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[1]


def stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def read_bag(path):
    """Per topic: stamped topics {stamp ns: msg}, others [msg] in log-time order."""
    out: dict = {}
    for topic, _t_ns, m in bag.read_messages(path):
        if hasattr(m, "header"):
            out.setdefault(topic, {})[stamp(m)] = m
        else:
            out.setdefault(topic, []).append(m)
    return out


def short_fig10(tmp_path: Path, duration: float) -> Path:
    doc = yaml.safe_load((ROOT / "config" / "scenarios" / "fig10.yaml").read_text())
    doc["scenario"]["duration"] = duration
    doc["scenario"]["params"] = str(ROOT / "config" / "hopper.yaml")
    path = tmp_path / f"fig10_{duration:g}s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def headless(sc_path: Path, stamp_time: bool = False) -> Run:
    """``hopper run``; with stamp_time the controller sees t rounded to the stamp's ns."""
    sc = scenario.load(sc_path)
    if not stamp_time:
        return runner.run(sc)
    original = runner.sensed_from_row

    def quantized(row, out):
        original(row, out)
        out.t = round(row[0] * 1e9) / 1e9
        return out
    runner.sensed_from_row = quantized
    try:
        return runner.run(sc)
    finally:
        runner.sensed_from_row = original


def trajectory_diffs(b: dict, res: Run) -> dict[str, float]:
    js, od, cmd = b["/joint_states"], b["/odom"], b["/hopper/command"]
    worst = {"joint": 0.0, "odom": 0.0, "command": 0.0}
    for i, row in enumerate(runner.record_rows(res)):
        ns = int(bag.stamps_ns([row[0]])[0])
        jv = dict(zip(wire.JOINT_STATES.values, wire.JOINT_STATES.values_from_row(row.tolist())))
        ov = dict(zip(wire.ODOM.values, wire.ODOM.values_from_row(row.tolist())))
        j, o, c = js[ns], od[ns].pose.pose, od[ns].twist.twist
        worst["joint"] = max(worst["joint"], float(np.max(np.abs(
            np.r_[j.position, j.velocity] - [jv[k] for k in ("hip", "w", "chi", "dhip", "dw",
                                                             "dchi")]))))
        worst["odom"] = max(worst["odom"], float(np.max(np.abs(np.array(
            [o.position.x, o.position.z, o.orientation.y, o.orientation.w, c.linear.x,
             c.linear.z, c.angular.y]) - [ov[k] for k in ("x2", "z2", "qy", "qw", "vx", "vz",
                                                          "wy")]))))
        worst["command"] = max(worst["command"], abs(cmd[ns].effort[0] + res.cmd_tau[i]),  # effort = -tau
                               abs(cmd[ns].position[1] - res.cmd_chi[i]))
    return worst


# ------------------------------------------------------------------------------ tests
def launch_fig10(tmp_path: Path, duration: float, mode: str, dom: int,
                 rt_priority: int | None = None):
    """``hopper launch`` of fig10 cut to ``duration``: (scenario file, bag, result)."""
    sc_path = short_fig10(tmp_path, duration)
    out = tmp_path / "bag"
    res = launcher.launch(str(sc_path), str(out), mode=mode, domain_id=dom, timeout=120,
                          log_dir=str(tmp_path), rt_priority=rt_priority)
    assert res.code == 0, res.message
    return sc_path, out, res


def test_lockstep_reproduces_hopper_run(tmp_path):
    sc_path, out, res = launch_fig10(tmp_path, 5.0, "lockstep", domain(0))
    assert res.sim_stats["states"] == 5000
    assert res.sim_stats["period"]["n"] == 4999     # the wall time of every step after the first
    b = read_bag(out)
    for topic in ("/joint_states", "/odom", "/hopper/foot", "/hopper/foot/wrench",
                  "/hopper/command"):
        assert len(b[topic]) == 5000, topic
    ref = headless(sc_path)
    d = trajectory_diffs(b, ref)
    # to numerical precision, relative to each signal's scale (states ~1, hip torque
    # ~100 N m): the difference is the ns rounding of t in the stamps (< 1e-12 s),
    # amplified over 5 s of hopping (measured 2e-10 on the joints, 1e-8 N m on tau);
    # the exact check below shows it is the only difference
    d["command"] /= float(np.abs(ref.cmd_tau).max())
    assert max(d.values()) < 1e-9, d
    # Bit for bit, once the controller sees the time the stamp carries (integer ns):
    # the only difference left between DDS and headless is that rounding.
    exact = trajectory_diffs(b, headless(sc_path, stamp_time=True))
    assert max(exact.values()) == 0.0, exact
    contact = [m.data for m in b["/hopper/contact"]]
    assert contact == ref.contact.astype(int).tolist()
    assert [m.data for m in b["/hopper/controller_phase"]] == ref.phase.tolist()
    # the header-less ones are logged at the stamp of their state (conventions.COMPANION),
    # whatever order the recorder took its queues in
    times: dict = {}
    for topic, t_ns, _m in bag.read_messages(out):
        times.setdefault(topic, []).append(t_ns)
    assert times["/hopper/contact"] == sorted(b["/joint_states"])
    assert times["/hopper/controller_phase"] == times["/hopper/command"] == \
        sorted(b["/hopper/command"])
    # the speed setpoint of the schedule, stamped with its due time
    speeds = {stamp(m): m.twist.linear.x for m in b["/cmd_vel"].values()}
    assert speeds.get(1_000_000_000) == 0.75


def test_lockstep_at_rt_priority_records_everything_bit_for_bit(tmp_path):
    """``--rt-priority`` in lockstep: every node's threads at SCHED_RR (the recorder and
    teleop with the chain, which would otherwise keep them from a core; the recorder
    not niced), every state and command in the bag, and the run still headless's bit
    for bit."""
    prio = launcher.default_rt_priority()
    if not prio:
        pytest.skip("SCHED_RR not permitted here")
    sc_path, out, res = launch_fig10(tmp_path, 3.0, "lockstep", domain(11), rt_priority=prio)
    for name in ("sim", "controller", "record", "teleop"):
        assert f"threads at SCHED_RR {prio}" in (tmp_path / f"{name}.log").read_text(), name
    assert "at nice" not in (tmp_path / "record.log").read_text()
    b = read_bag(out)
    for topic in ("/joint_states", "/odom", "/hopper/contact", "/hopper/foot",
                  "/hopper/foot/wrench", "/hopper/command", "/hopper/controller_phase"):
        assert len(b[topic]) == 3000, topic
    exact = trajectory_diffs(b, headless(sc_path, stamp_time=True))
    assert max(exact.values()) == 0.0, exact


def _suite_commands(tmp_path: Path, duration: float) -> tuple[Path, dict, dict]:
    """``hopper launch``'s lockstep suite of fig10 cut to ``duration``, with a bag:
    (scenario file, node specs, each node's ``--ros-args``) for procs()."""
    from hopper_sim.app import system
    sc_file, pf, sc = launcher.resolved_scenario(str(short_fig10(tmp_path, duration)), {},
                                                 None, tmp_path)
    args = launcher.launch_args(sc_file, pf, sc, str(tmp_path / "bag"), "lockstep", "mcap",
                                str(tmp_path / "stats.json"))
    specs = {spec.name: spec for spec in system.nodes(args)}
    argv = {name: launcher.node_command(spec) for name, spec in specs.items()}
    return sc_file, specs, {n: a[a.index("--ros-args") + 1:] for n, a in argv.items()}


def _end_of_run(tmp_path: Path, sim, teleop, rec) -> None:
    """Until sim and teleop have ended the scripted run (each exit 0), then the
    recorder stopped as hopper launch stops it, its bag closed (exit 0)."""
    ends = {"sim": sim, "teleop": teleop}
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and any(ch.code is None for ch in ends.values()):
        launcher.reap(ends)
        time.sleep(0.1)
    assert [ch.code for ch in ends.values()] == [0, 0], (tmp_path / "sim.log").read_text()
    launcher.stop({"record": rec}, ["record"])
    assert rec.code == 0, (tmp_path / "record.log").read_text()[-2000:]


def test_lockstep_keeps_pace_with_its_recorder(tmp_path, procs, ros_node):
    """Lockstep with a bag: the sim runs at most ``recorder_lead`` (0.5 s of sim time)
    ahead of the newest state the recorder has written (its ``~/recorded``), so the
    recorder's writing thread may yield the cores (nice 19).  A recorder stopped
    (SIGSTOP) halts the run within that lead; continued, the run ends with every state
    in the bag, bit for bit headless's.  The recorder talks UDP only (UDP_ONLY_ENV): a
    reader frozen for 3 s over shared memory is past Fast DDS's 1 s watchdog, after which
    a writer's stream to it may stop for good (bench/bench_shm_stall.py)."""
    import json
    import signal

    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    dom = domain(16)
    sc_file, specs, args = _suite_commands(tmp_path, 4.0)
    assert specs["sim"].params["recorder"] == "record" and specs["record"].params["nice"] == 19
    lead = 0.5
    node, ex = ros_node(dom)
    clock = [0]
    sub = node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__(
        0, m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos_profile_sensor_data)
    kids = {name: procs(name, args[name], dom, tmp_path / f"{name}.log",
                        UDP_ONLY_ENV if name == "record" else None)
            for name in ("record", "controller", "sim")}
    # teleop starts the held sim: only once our side of /clock has matched, or a fast
    # run (4 s at ~4x) could be over before this observer sees it
    assert spin_until(ex, lambda: sub.get_publisher_count() >= 1, 60)
    kids["teleop"] = procs("teleop", args["teleop"], dom, tmp_path / "teleop.log")
    assert spin_until(ex, lambda: clock[0] > 1.0e9, 90), (tmp_path / "sim.log").read_text()
    os.killpg(kids["record"].proc.pid, signal.SIGSTOP)
    t_stop = clock[0]            # at most the sim's time, which the recorder had not passed
    try:
        spin_until(ex, lambda: False, 2.0)     # unpaced, 2 s of wall would pass t = 3 s
        t_held = clock[0]
        spin_until(ex, lambda: False, 1.0)
        assert clock[0] == t_held, "the sim ran on without its recorder"
        # the observer's lag behind the sim at the stop (a few ms) is the slack
        assert t_stop <= t_held <= t_stop + (lead + 0.1) * 1e9, (t_stop, t_held)
    finally:
        os.killpg(kids["record"].proc.pid, signal.SIGCONT)
    _end_of_run(tmp_path, kids["sim"], kids["teleop"], kids["record"])
    log = (tmp_path / "record.log").read_text()
    assert "executor thread at nice 19" in log
    # its drain, close and exit yield to nothing once the run is over (where permitted)
    assert "teardown at nice 0" in log or "back to 0 is not permitted" in log, log[-2000:]
    assert json.loads((tmp_path / "stats.json").read_text())["recorder_waits"] >= 1
    b = read_bag(tmp_path / "bag")
    counts = {t: len(b.get(t, ())) for t in ("/joint_states", "/hopper/command")}
    # Once (2026-12-25, the recorder on shared memory) every command after the stop was
    # lost, every state kept: the logs are what is left of such a run
    assert counts == {"/joint_states": 4000, "/hopper/command": 4000}, (
        f"{counts}; stopped at t = {t_stop / 1e9:.3f} s, "
        f"the recorder's environment {UDP_ONLY_ENV}\n"
        + "\n".join(f"--- {n}.log\n{log_tail(tmp_path / f'{n}.log', 1500)}"
                    for n in ("record", "controller", "sim")))
    exact = trajectory_diffs(b, headless(sc_file, stamp_time=True))
    assert max(exact.values()) == 0.0, exact


def _stand_in_controller(node, on_state=None) -> list:
    """The suite controller's state subscriptions and command publisher on ``node`` (a
    node of this test process, named controller): the subscriptions, so that a test
    can see its own side of the match."""
    from hopper_sim.model import conventions as cv
    from hopper_sim.ros import qos
    from hopper_sim.ros.codec import msg_class
    subs = [node.create_subscription(
        msg_class(c.msgtype), c.topic,
        (lambda d, t=c.topic: on_state(t, d)) if on_state else (lambda d: None),
        qos.CONTROL_IN_QOS, raw=True) for c in (wire.JOINT_STATES, wire.ODOM, wire.CONTACT)]
    node.create_publisher(msg_class(wire.COMMAND.msgtype), cv.TOPIC_COMMAND, qos.COMMAND_QOS)
    return subs


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_sim_without_its_recorder_fails_cleanly(tmp_path, procs, ros_node, mode):
    """A sim told to wait for a recorder that never reports: its first state waits for
    the recorder to say it is ready, then a clear error naming it and exit 3 after
    ``discovery_timeout``, never a hang and never a state the recorder could have
    missed.  (Lockstep with a stand-in controller that exists before the sim does, so
    that only the recorder can be missing; realtime alone, as it needs no controller.)"""
    dom = domain(17 if mode == "lockstep" else 18)
    timeout = 10.0 if mode == "lockstep" else 1.0
    if mode == "lockstep":
        node, ex = ros_node(dom, "controller")
        _stand_in_controller(node)
    child = procs("sim", ["-p", f"mode:={mode}", "-p", "recorder:=record", "-p",
                          f"discovery_timeout:={timeout}"], dom, tmp_path / "sim.log")
    deadline = time.monotonic() + 60
    while child.code is None and time.monotonic() < deadline:
        launcher.reap({"sim": child})
        time.sleep(0.05)
    log = (tmp_path / "sim.log").read_text()
    assert child.code == 3, log
    assert f"{mode}: the recorder 'record' has not said it is ready (on /record/recorded) " \
        f"after discovery_timeout = {timeout} s; no state was published" in log, log
    assert "started" not in log, log


def test_realtime_waits_for_a_late_recorder(tmp_path, procs):
    """Realtime with a ``recorder``: the first state waits for its word (a handshake, not
    ``start_delay``'s grace), so a recorder started seconds after the sim still holds
    the run from its first state.  Here nothing else would hold the sim: no subscriber
    is waited for and start_delay is 0, so without the handshake the whole second would
    be over before the recorder came.  (The recorder is ready once it has matched the
    writers of the states and of the controller's answers: a controller runs too.)"""
    dom = domain(19)
    sim = procs("sim", ["-p", "mode:=realtime", "-p", "recorder:=record", "-p", "duration:=1.0",
                        "-p", "wait_for_subscribers:=0", "-p", "start_delay:=0.0"], dom,
                tmp_path / "sim.log")
    procs("controller", [], dom, tmp_path / "controller.log")
    time.sleep(3.0)      # the sim's start-up is ~1-2 s: it is up and waiting by now
    assert sim.code is None and "started" not in (tmp_path / "sim.log").read_text()
    rec = procs("record", ["-p", f"bag:={tmp_path / 'bag'}"], dom, tmp_path / "record.log")
    deadline = time.monotonic() + 60
    while sim.code is None and time.monotonic() < deadline:
        launcher.reap({"sim": sim})
        time.sleep(0.05)
    assert sim.code == 0, (tmp_path / "sim.log").read_text()
    launcher.stop({"record": rec}, ["record"])
    assert rec.code == 0, (tmp_path / "record.log").read_text()[-2000:]
    b = read_bag(tmp_path / "bag")
    for topic in ("/joint_states", "/odom"):
        assert sorted(b[topic]) == [k * 1_000_000 for k in range(1000)], topic


def test_lockstep_waits_for_its_controllers_readers(tmp_path, procs, ros_node):
    """Lockstep with a ``controller``: the first state waits for its ~/ready (its readers
    have matched the sim's writers), not for ``start_delay``'s grace: a state sent to a
    reader that has not matched is lost, and the run with it.  The stand-in controller
    here (this test's node, named controller) has the suite controller's subscriptions
    and command publisher, so everything the sim can see of it is matched; until it
    says it is ready no state comes, then the state at t = 0."""
    from std_msgs.msg import Empty

    from hopper_sim.model import conventions as cv
    from hopper_sim.ros import qos
    dom = domain(20)
    node, ex = ros_node(dom, "controller")
    got: dict = {}
    subs = _stand_in_controller(node, got.setdefault)
    ready = node.create_publisher(Empty, cv.private(cv.PRIVATE_READY, "controller"),
                                  qos.LATCHED_QOS)
    procs("sim", ["-p", "mode:=lockstep", "-p", "controller:=controller",
                  "-p", "start_delay:=0.0"], dom, tmp_path / "sim.log")
    # our side matched too: a state sent from now on would reach us
    assert spin_until(ex, lambda: all(s.get_publisher_count() >= 1 for s in subs), 60)
    spin_until(ex, lambda: bool(got), 2.0)
    log = (tmp_path / "sim.log").read_text()
    assert not got and "started" not in log, (sorted(got), log)
    ready.publish(Empty())
    assert spin_until(ex, lambda: len(got) == 3, 20), (sorted(got), log)
    sec, nsec = wire.JOINT_STATES.parse(got[wire.JOINT_STATES.topic])[:2]
    assert (sec, nsec) == (0, 0)
    assert "the controller 'controller' is ready" in (tmp_path / "sim.log").read_text()


def test_lockstep_without_its_controllers_word_fails_cleanly(tmp_path, procs, ros_node):
    """A stand-in controller with every subscription and the command publisher, which
    never says it is ready: exit 3 after ``discovery_timeout`` naming it, no state.  The
    stand-in exists before the sim does, so that only its word can be missing."""
    dom = domain(21)
    node, ex = ros_node(dom, "controller")
    _stand_in_controller(node)
    child = procs("sim", ["-p", "mode:=lockstep", "-p", "controller:=controller",
                          "-p", "discovery_timeout:=5.0"], dom, tmp_path / "sim.log")
    deadline = time.monotonic() + 60
    while child.code is None and time.monotonic() < deadline:
        spin_until(ex, lambda: False, 0.05)
        launcher.reap({"sim": child})
    log = (tmp_path / "sim.log").read_text()
    assert child.code == 3, log
    assert "lockstep: the controller 'controller' has not said it is ready (on " \
        "/controller/ready) after discovery_timeout = 5.0 s; no state was published" in log, log


def test_an_observer_does_not_stand_in_for_a_late_recorder(tmp_path, procs):
    """Each publisher of the suite waits for its subscribers among the suite's nodes
    (``subscriber_nodes``): an observer already on every topic -- here a second recorder,
    as ``ros2 bag record -a`` or hopper viz would be -- is not counted for the suite's
    own recorder.  Started seconds after the others, it still records the run from its
    first state; counted, the observer would let the whole run pass before it."""
    dom = domain(12)
    sc_file, _, args = _suite_commands(tmp_path, 1.0)
    out = tmp_path / "bag"
    procs("record", ["-r", "__node:=observer", "-p", f"bag:={tmp_path / 'observer'}"], dom,
          tmp_path / "observer.log", key="observer")
    suite = {name: procs(name, args[name], dom, tmp_path / f"{name}.log")
             for name in ("controller", "sim", "teleop")}
    # the recorder joins once the run has begun (so it is late, counted or not), or
    # after 6 s: its nodes' start-up and discovery take ~2 s here
    end = time.monotonic() + 6.0
    while time.monotonic() < end and "started" not in (tmp_path / "sim.log").read_text():
        time.sleep(0.05)
    rec = procs("record", args["record"], dom, tmp_path / "record.log")
    _end_of_run(tmp_path, suite["sim"], suite["teleop"], rec)
    b = read_bag(out)
    assert {t: len(b.get(t, ())) for t in ("/joint_states", "/hopper/command")} == \
        {"/joint_states": 1000, "/hopper/command": 1000}
    exact = trajectory_diffs(b, headless(sc_file, stamp_time=True))
    assert max(exact.values()) == 0.0, exact


def test_subscribed_counts_the_named_nodes_and_waits_for_what_can_match(ros_node):
    """spin.subscribed: with names, an observer's matched subscription is not one of
    them; a subscription whose QoS cannot match (a reliable reader of a best-effort
    writer) neither counts nor is waited for."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    from hopper_sim.ros import spin
    dom = domain(13)
    node, ex = ros_node(dom, "sim")
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = node.create_publisher(Float64, "probe_topic", best_effort)
    observer, oex = ros_node(dom, "observer")
    observer.create_subscription(Float64, "probe_topic", lambda m: None, best_effort)
    strict, sex = ros_node(dom, "strict")
    strict.create_subscription(Float64, "probe_topic", lambda m: None,
                               QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    assert spin_until(ex, lambda: pub.get_subscription_count() == 1 and
                      len(node.get_subscriptions_info_by_topic("probe_topic")) == 2, 20)
    assert spin.subscribed(node, pub, 1, frozenset())              # anyone counts
    assert not spin.subscribed(node, pub, 1, frozenset({"record"}))
    record, rex = ros_node(dom, "record")
    record.create_subscription(Float64, "probe_topic", lambda m: None, best_effort)
    assert spin_until(ex, lambda: spin.subscribed(node, pub, 1, frozenset({"record"})), 20)
    assert pub.get_subscription_count() == 2    # the strict reader never matched
    assert not spin.subscribed(node, pub, 2, frozenset({"record"}))


@pytest.mark.realtime
@pytest.mark.skipif(os.environ.get("HOPPER_REALTIME_TESTS") == "0",
                    reason="HOPPER_REALTIME_TESTS=0: wall-clock pacing needs the 2 cores "
                           "to itself, skipped while other work shares them")
def test_realtime_keeps_1khz(tmp_path):
    _, out, res = launch_fig10(tmp_path, 20.0, "realtime", domain(1))
    st = res.sim_stats
    assert st["states"] == 20000                     # exact step count
    assert 0.97 < st["rtf"] < 1.03, st               # paced to the wall clock
    assert st["period"]["p50_ms"] == pytest.approx(1.0, abs=0.1), st["period"]
    b = read_bag(out)
    for topic in ("/joint_states", "/odom", "/hopper/foot"):
        stamps = sorted(b[topic])
        assert len(stamps) >= 0.99 * 20000, (topic, len(stamps))
        assert set(stamps) <= {k * 1_000_000 for k in range(20000)}
    assert len(b["/hopper/contact"]) >= 0.99 * 20000
    assert len(b["/hopper/command"]) >= 0.95 * 20000
    # each contact at the stamp of its own state, however far the recorder lagged (the
    # rule "the newest state taken" put 899 contacts on one stamp with two busy cores);
    # a lost state or contact would shift the pairing, so this holds when none is lost
    times: dict = {}
    for topic, t_ns, _m in bag.read_messages(out, ["/hopper/contact", "/joint_states"]):
        times.setdefault(topic, []).append(t_ns)
    if len(times["/joint_states"]) == len(times["/hopper/contact"]) == 20000:
        assert sorted(times["/hopper/contact"]) == sorted(times["/joint_states"])


def test_speed_topic_and_method_parameter_change_the_run(tmp_path, ros_node):
    """A user's ``ros2 topic pub /cmd_vel`` and ``ros2 param set`` while it runs."""
    from geometry_msgs.msg import TwistStamped
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    doc = yaml.safe_load((ROOT / "config" / "scenarios" / "fig10.yaml").read_text())
    doc["scenario"].update(duration=14.0, schedule=[], params=str(ROOT / "config/hopper.yaml"))
    sc_path = tmp_path / "hop.yaml"
    sc_path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "bag"
    dom = domain(2)
    env = launcher.ros_env(dom)
    launch = subprocess.Popen(
        [sys.executable, "-m", "hopper_sim.app.cli", "launch", str(sc_path), "--bag", str(out),
         "--mode", "lockstep", "--domain-id", str(dom), "--log-dir", str(tmp_path)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    try:
        node, ex = ros_node(dom)
        now = [0.0]
        def on_clock(data):  # raw: a 1 kHz stream costs this process little
            now[0] = wire.parse_clock(data) * 1e-9
        node.create_subscription(Clock, "/clock", on_clock, 10, raw=True)
        pub = node.create_publisher(TwistStamped, "/cmd_vel", QoSProfile(depth=10))  # CLI default
        cli = node.create_client(SetParameters, "/controller/set_parameters")
        assert spin_until(ex, lambda: now[0] >= 3.0, 90), "no /clock"
        msg = TwistStamped()
        msg.twist.linear.x = 0.5                                    # stamp 0: apply now
        pub.publish(msg)
        assert spin_until(ex, lambda: now[0] >= 8.5, 60)

        def set_param(name, value):
            fut = cli.call_async(SetParameters.Request(
                parameters=[Parameter(name, value=value).to_parameter_msg()]))
            assert spin_until(ex, fut.done, 10)
            return fut.result().results[0]
        bad = set_param("control.method", 7)
        assert not bad.successful and "control.method" in bad.reason
        assert set_param("control.method", 3).successful
        t_change = now[0]
        stdout, _ = launch.communicate(timeout=120)
        assert launch.returncode == 0, stdout
    finally:
        stop_group(launch)
    b = read_bag(out)
    js, od, cmd = b["/joint_states"], b["/odom"], b["/hopper/command"]
    t = np.array(sorted(js)) / 1e9
    x = np.array([od[k].pose.pose.position.x for k in sorted(od)])
    contact = np.array([m.data for m in b["/hopper/contact"]])
    tau = np.array([cmd[k].effort[0] if k in cmd else np.nan for k in sorted(js)])
    assert len(t) == len(x) == len(contact) == 14000

    def speed(a, b_):
        m = (t >= a) & (t < b_)
        return (x[m][-1] - x[m][0]) / (t[m][-1] - t[m][0])

    def stance_torque(a, b_):
        m = (t >= a) & (t < b_) & (contact == 1)
        return np.nanmean(np.abs(tau[m]))
    assert abs(speed(1.0, 3.0)) < 0.05
    assert speed(5.5, t_change) > 0.25                    # the topic setpoint took
    before, after = stance_torque(5.5, t_change), stance_torque(t_change + 2.0, 14.0)
    assert abs(after - before) > 0.3 * before, (before, after)   # a different stance law


def test_setpoint_and_sensor_qos(tmp_path, procs, ros_node):
    """The README's ``ros2 topic pub`` lines reach the controller; a best-effort
    subscriber gets the sensor streams."""
    from geometry_msgs.msg import PointStamped, Twist, TwistStamped, Vector3
    from nav_msgs.msg import Odometry
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import (
        DurabilityPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
        qos_profile_system_default,
    )
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    dom = domain(3)
    procs("controller", ["-p", "wait_for_subscribers:=0"], dom, tmp_path / "controller.log")
    procs("sim", ["-p", "mode:=realtime", "-p", "duration:=30.0"], dom, tmp_path / "sim.log")
    rec = procs("record", ["-p", f"bag:={tmp_path / 'bag'}", "-p", "storage:=sqlite3"], dom,
                tmp_path / "record.log")
    node, ex = ros_node(dom)
    get = node.create_client(GetParameters, "/controller/get_parameters")
    assert spin_until(ex, get.service_is_ready, 30), "controller not up"

    def param(name):
        fut = get.call_async(GetParameters.Request(names=[name]))
        assert spin_until(ex, fut.done, 10)
        return fut.result().values[0].double_value

    profiles = {
        "default (ros2 topic pub)": QoSProfile(depth=10),
        "system_default": qos_profile_system_default,
        "transient_local": QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
    }
    side = ReaderSide(node)
    kept = []   # alive to the end: each reader's count of us only grows, never stale
    for i, (label, qos) in enumerate(profiles.items()):
        value = 0.1 * (i + 1)
        speed = node.create_publisher(TwistStamped, "/cmd_vel", qos)
        height = node.create_publisher(Float64, "/hopper/desired_height", qos)
        pos = node.create_publisher(PointStamped, "/hopper/desired_position", qos)
        kept += [speed, height, pos]
        assert spin_until(ex, lambda: min(p.get_subscription_count()   # controller, record
                                          for p in (speed, height, pos)) >= 2, 10), label
        # and their side of the match: a one-off message is otherwise lost to a late reader
        want = {n: {p.topic_name: i + 1 for p in (speed, height, pos)}
                for n in ("controller", "record")}
        assert spin_until(ex, lambda: side.has(want), 15), (label, side.missing(want))
        msg = TwistStamped()
        msg.twist.linear.x = value
        speed.publish(msg)
        height.publish(Float64(data=0.3 + value))
        p = PointStamped()
        p.point.x = value
        pos.publish(p)
        for name, want in (("speed", value), ("height", 0.3 + value), ("position", value)):
            assert spin_until(ex, lambda: abs(param(f"control.{name}") - want) < 1e-12, 10), \
                (label, name)
    # a best-effort publisher is refused (reliable subscription): documented
    be = node.create_publisher(TwistStamped, "/cmd_vel", qos_profile_sensor_data)
    time.sleep(0.5)
    be.publish(TwistStamped())
    spin_until(ex, lambda: False, 0.5)
    assert abs(param("control.speed") - 0.3) < 1e-12
    # a plain Twist controller for teleop_twist_keyboard users
    procs("controller", ["-r", "__node:=controller_twist", "-p", "cmd_vel_stamped:=false",
                         "-p", "wait_for_subscribers:=0"], dom, tmp_path / "controller2.log")
    node2, ex2 = ros_node(dom, "probe_twist")  # one type per topic and participant
    get2 = node2.create_client(GetParameters, "/controller_twist/get_parameters")
    assert spin_until(ex2, get2.service_is_ready, 30)
    tw = node2.create_publisher(Twist, "/cmd_vel", QoSProfile(depth=10))
    assert spin_until(ex2, lambda: tw.get_subscription_count() >= 1, 10)

    def param2():
        fut = get2.call_async(GetParameters.Request(names=["control.speed"]))
        assert spin_until(ex2, fut.done, 10)
        return fut.result().values[0].double_value
    tw.publish(Twist(linear=Vector3(x=0.7)))
    assert spin_until(ex2, lambda: abs(param2() - 0.7) < 1e-12, 10)
    # sensor streams to best-effort subscribers
    got = {"js": 0, "odom": 0}
    node.create_subscription(JointState, "/joint_states",
                             lambda m: got.__setitem__("js", got["js"] + 1),
                             qos_profile_sensor_data)
    node.create_subscription(Odometry, "/odom", lambda m: got.__setitem__("odom", got["odom"] + 1),
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert spin_until(ex, lambda: min(got.values()) > 50, 20), got
    # SIGTERM closes the recorder's bag cleanly (sqlite3 storage here)
    os.killpg(rec.proc.pid, 15)
    deadline = time.monotonic() + 15
    while rec.code is None and time.monotonic() < deadline:
        launcher.reap({"record": rec})
        time.sleep(0.05)
    assert rec.code == 0, (tmp_path / "record.log").read_text()
    b = read_bag(tmp_path / "bag")
    assert len(b["/joint_states"]) > 100 and len(b["/hopper/command"]) > 100
    speeds = [m.twist.linear.x for _, _, m in bag.read_messages(tmp_path / "bag", ["/cmd_vel"])]
    assert np.allclose(speeds, [0.1, 0.2, 0.1 * 3]), speeds   # not the best-effort one


def test_push_pause_reset_and_markers(tmp_path, procs, ros_node):
    """The sim's services and the push topic, with a best-effort marker subscriber."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool, Trigger
    from visualization_msgs.msg import MarkerArray

    dom = domain(6)
    procs("sim", ["-p", "mode:=realtime", "-p", "publish_markers:=true", "-p",
                  "push_duration:=0.2"], dom, tmp_path / "sim.log")
    node, ex = ros_node(dom)
    seen = {"markers": [], "odom": None, "clock": 0.0}
    node.create_subscription(MarkerArray, "/hopper/markers",
                             lambda m: seen["markers"].append(m), qos_profile_sensor_data)
    node.create_subscription(Odometry, "/odom", lambda m: seen.__setitem__("odom", m), 10)
    node.create_subscription(Clock, "/clock", lambda m: seen.__setitem__(
        "clock", m.clock.sec + m.clock.nanosec * 1e-9), qos_profile_sensor_data)
    push = node.create_publisher(WrenchStamped, "/hopper/push", 10)
    pause = node.create_client(SetBool, "/sim/pause")
    reset = node.create_client(Trigger, "/sim/reset")
    assert spin_until(ex, lambda: len(seen["markers"]) >= 5 and seen["odom"] is not None, 30)
    last = seen["markers"][-1].markers   # the bags' markers (body, leg, foot, CG print,
    assert [m.id for m in last] == list(range(len(wire.MARKER_PARTS)))   # ground), in odom
    assert all(m.header.frame_id == wire.TF_MOVING[0][0] for m in last)
    assert spin_until(ex, lambda: push.get_subscription_count() >= 1, 10)
    w = WrenchStamped()
    w.header.frame_id = "odom"
    w.wrench.force.x = 300.0
    push.publish(w)
    assert spin_until(ex, lambda: seen["odom"].pose.pose.position.x > 0.02, 10)

    def call(client, req):
        assert spin_until(ex, client.service_is_ready, 10)
        fut = client.call_async(req)
        assert spin_until(ex, fut.done, 10)
        return fut.result()
    assert call(pause, SetBool.Request(data=True)).success
    spin_until(ex, lambda: False, 0.3)
    t_paused = seen["clock"]
    spin_until(ex, lambda: False, 0.5)
    assert seen["clock"] == t_paused                       # no ticks while paused
    assert call(reset, Trigger.Request()).success
    assert call(pause, SetBool.Request(data=False)).success
    assert spin_until(ex, lambda: abs(seen["odom"].pose.pose.position.x) < 1e-9, 10)
    assert spin_until(ex, lambda: seen["clock"] > t_paused, 5)  # time runs on after a reset


def test_lockstep_without_controller_fails_cleanly(tmp_path, procs):
    """lockstep never hangs: no controller -> a clear error and a non-zero exit."""
    child = procs("sim", ["-p", "mode:=lockstep", "-p", "discovery_timeout:=1.0"], domain(4),
                  tmp_path / "sim.log")
    deadline = time.monotonic() + 30
    while child.code is None and time.monotonic() < deadline:
        launcher.reap({"sim": child})
        time.sleep(0.05)
    assert child.code == 3
    assert "no controller" in (tmp_path / "sim.log").read_text()


def test_bad_parameters_are_reported(tmp_path):
    """A bad --set fails before any process starts, naming the parameter."""
    with pytest.raises(Exception, match="K1"):
        launcher.launch("fig10", str(tmp_path / "bag"), sets={"control.K1": -1.0},
                        domain_id=domain(5), quiet=True)
    assert not (tmp_path / "bag").exists()


def test_dds_floor_probe_runs_and_cleans_up(monkeypatch):
    # bench --ros's floor: the bare exchange completes every step and its helper
    # processes end with the state process (none is left behind).  No timing asserted.
    from hopper_sim.app import ddsfloor
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain(7)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    before = set(os.listdir("/proc"))
    per_step, median = ddsfloor.measure_steps(3, 300, listener=True, extra=1)
    assert 0.0 < per_step < 0.1
    # half the steps take the median or longer, and all of them the mean's total
    assert 0.0 < median <= 2 * per_step

    def ours(pid: str) -> bool:
        try:
            return b"ddsfloor" in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:          # ended meanwhile
            return False
    assert not [p for p in set(os.listdir("/proc")) - before if p.isdigit() and ours(p)]


def test_node_step_drives_the_nodes_own_callbacks():
    """bench --ros's in-process step: the controller answers every state the sim makes,
    through the nodes' own subscription callbacks, with nothing delivered by DDS (it
    raises if a publish had a subscriber).  No timing asserted beyond its sign."""
    from hopper_sim.app import node_step
    m = node_step.run_isolated(steps=100, domain_id=domain(22), timeout=120)
    warm = min(node_step.WARMUP, 100)
    assert m.answered == warm + node_step.ROUNDS * 100      # one answer per state
    assert m.steps == m.answered + 1                         # and the first state
    assert m.sim_us > 0 and m.controller_us > 0 and m.floor_us > 0


# ------------------------------------------------------------------- names and namespaces
def by_root_name(b: dict, ns: str) -> dict:
    """A bag read by read_bag, keyed as a root-namespace bag is: /h1/odom -> /odom."""
    from hopper_sim.model import conventions as cv
    out = {}
    for topic, msgs in b.items():
        got = cv.relative(topic, {**cv.TOPIC_TYPES, **cv.VIZ_TOPIC_TYPES})
        assert got is not None and got[0] in (ns, "/"), topic
        out[cv.resolve(got[1])] = msgs
    return out


def test_two_namespaces_side_by_side_each_equals_its_headless_run(tmp_path):
    """Two hoppers in one domain, in namespaces /h1 and /h2, in lockstep at the same
    time (two ``hopper launch --namespace``): each bag holds its own hopper's topics
    under its namespace, the other's nowhere but on the global /diagnostics, and each
    equals its own headless run -- two different scenarios, so crosstalk would show."""
    from hopper_sim.analysis.load import load_run
    from hopper_sim.model import conventions as cv
    dom = domain(8)
    fast = short_fig10(tmp_path, 3.0)                 # 0.75 m/s from t = 1 s
    doc = yaml.safe_load(fast.read_text())
    doc["scenario"]["schedule"] = [{"t": 0.5, "speed": -0.4}]
    slow = tmp_path / "back.yaml"
    slow.write_text(yaml.safe_dump(doc))
    runs = {"h1": fast, "h2": slow}
    env = launcher.ros_env(dom)
    procs_ = {}
    try:
        for ns, sc in runs.items():
            (tmp_path / ns).mkdir()
            procs_[ns] = subprocess.Popen(
                [sys.executable, "-m", "hopper_sim.app.cli", "launch", str(sc), "--bag",
                 str(tmp_path / f"bag_{ns}"), "--namespace", ns, "--domain-id", str(dom),
                 "--log-dir", str(tmp_path / ns), "--timeout", "150"],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True)
        outs = {ns: p.communicate(timeout=200)[0] for ns, p in procs_.items()}
    finally:
        for p in procs_.values():
            stop_group(p)
    for ns, p in procs_.items():
        assert p.returncode == 0, outs[ns]
        assert f"ROS_DOMAIN_ID={dom}" in outs[ns] and f"export ROS_DOMAIN_ID={dom}" in outs[ns]
    for ns, sc in runs.items():
        other = "h2" if ns == "h1" else "h1"
        raw = read_bag(tmp_path / f"bag_{ns}")
        # global by convention: /diagnostics (both hoppers'), /tf and /tf_static (the
        # recorder's own, from its hopper's states)
        ours = {t for t in raw if t not in (cv.TOPIC_DIAGNOSTICS, cv.TOPIC_TF,
                                            cv.TOPIC_TF_STATIC)}
        assert ours and all(t.startswith(f"/{ns}/") for t in ours), sorted(raw)
        assert f"/{ns}/robot_description" in ours and f"/{ns}/odom" in ours
        # the global topic carries both hoppers' statuses: they ran at the same time
        names = {st.name for _, _, m in bag.read_messages(tmp_path / f"bag_{ns}",
                                                           [cv.TOPIC_DIAGNOSTICS])
                 for st in m.status}
        assert {f"hopper_sim: {ns}/sim", f"hopper_sim: {other}/sim"} <= names, names
        b = by_root_name({t: m for t, m in raw.items() if t in ours}, f"/{ns}")
        assert len(b["/joint_states"]) == 3000 and len(b["/hopper/command"]) == 3000
        ref = headless(sc)
        d = trajectory_diffs(b, ref)
        d["command"] /= float(np.abs(ref.cmd_tau).max())
        assert max(d.values()) < 1e-9, (ns, d)       # as test_lockstep_reproduces_hopper_run
        exact_ref = headless(sc, stamp_time=True)
        exact = trajectory_diffs(b, exact_ref)
        assert max(exact.values()) == 0.0, (ns, exact)
        run = load_run(tmp_path / f"bag_{ns}")       # the loader takes /h1/odom as /odom
        assert run.topics[cv.TOPIC_ODOM].name == f"/{ns}/odom"
        for name in ("x2", "y2", "w", "cmd_tau"):      # carried as is: bit for bit
            np.testing.assert_array_equal(getattr(run, name), getattr(exact_ref, name), name)
        for name in ("theta1", "theta2"):   # through hip = theta1 - theta2 and a quaternion
            np.testing.assert_allclose(getattr(run, name), getattr(exact_ref, name), rtol=0,
                                       atol=1e-14, err_msg=name)
    # the two really differ: one runs forward, the other back
    x_end = {ns: headless(sc).x2[-1] for ns, sc in runs.items()}
    assert x_end["h1"] > 0.3 and x_end["h2"] < -0.1, x_end


def test_a_taken_namespace_is_refused_before_anything_starts(tmp_path, procs, ros_node):
    """A sim already running in /c on the domain: ``hopper launch --namespace c`` says so
    and starts nothing (no bag, no node of its own); /d on the same domain is free."""
    dom = domain(9)
    procs("sim", ["-r", "__ns:=/c", "-p", "mode:=realtime"], dom, tmp_path / "sim.log")
    node, ex = ros_node(dom)
    assert spin_until(ex, lambda: ("sim", "/c") in node.get_node_names_and_namespaces(), 30)
    with pytest.raises(launcher.NamespaceTaken, match=r"namespace /c is taken on "
                                                     rf"ROS_DOMAIN_ID={dom}: /c/sim"):
        launcher.launch("fig10", str(tmp_path / "bag"), namespace="c", domain_id=dom,
                        quiet=True)
    assert not (tmp_path / "bag").exists()
    spin_until(ex, lambda: False, 0.5)
    ours = [(n, ns) for n, ns in node.get_node_names_and_namespaces() if ns == "/c"]
    assert ours == [("sim", "/c")], ours            # nothing of the refused launch
    env = launcher.ros_env(dom)
    launcher.check_namespace(env, "/d", ["sim", "controller"])      # free: no error
    with pytest.raises(launcher.NamespaceTaken):
        launcher.check_namespace(env, "/c", ["sim", "controller"])
    rc = subprocess.run([sys.executable, "-m", "hopper_sim.app.cli", "launch", "fig10",
                         "--namespace", "/c", "--domain-id", str(dom)], env=env,
                        capture_output=True, text=True, timeout=120)
    assert rc.returncode == 2 and "namespace /c is taken" in rc.stderr, rc.stderr


def _descendants(pid: int) -> set[int]:
    """Every living process below ``pid`` (from /proc: ppid is the 4th field of stat)."""
    parent = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields_ = stat.rsplit(")", 1)[1].split()
            if fields_[0] != "Z":
                parent[int(entry)] = int(fields_[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _living(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_interactive_launch_steered_by_the_keyboard_through_a_pty(tmp_path, ros_node):
    """``hopper launch --interactive``: no scenario, the sim hops from the start, the
    keyboard teleop reads this terminal (a pty).  'w' five times: /kb/cmd_vel carries
    0.1 ... 0.5 m/s, the controller's control.speed follows and the hopper runs forward;
    a message on /kb/cmd_vel from elsewhere steers it too; 'q' quits, the launcher
    exits 0 and no process of it is left."""
    import pty
    import select
    import signal

    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rcl_interfaces.srv import GetParameters
    dom = domain(10)
    env = launcher.ros_env(dom)
    argv = [sys.executable, "-m", "hopper_sim.app.cli", "launch", "--interactive",
            "--namespace", "kb", "--domain-id", str(dom), "--log-dir", str(tmp_path)]
    pid, fd = pty.fork()
    if pid == 0:   # the child: a session of its own, the pty its terminal
        os.execve(sys.executable, argv, env)
    out = bytearray()

    def read_until(pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            if select.select([fd], [], [], 0.1)[0]:
                try:
                    data = os.read(fd, 4096)
                except OSError:      # EIO: the other side has closed
                    break
                if not data:
                    break
                out.extend(data)
        return pred()
    kids: set[int] = set()
    try:
        assert read_until(lambda: b"connected" in out, 120), out.decode(errors="replace")
        assert b"ROS_DOMAIN_ID=" + str(dom).encode() in out
        kids = _descendants(pid)
        node, ex = ros_node(dom)
        speeds, odom = [], []
        cmd_sub = node.create_subscription(TwistStamped, "/kb/cmd_vel",
                                           lambda m: speeds.append(m.twist.linear.x), 10)
        node.create_subscription(Odometry, "/kb/odom",
                                 lambda m: odom.append(m.pose.pose.position.x), 10)
        get = node.create_client(GetParameters, "/kb/controller/get_parameters")
        assert spin_until(ex, get.service_is_ready, 30)
        assert spin_until(ex, lambda: len(odom) > 100, 30)     # unpaused from the start

        def speed_param() -> float:
            fut = get.call_async(GetParameters.Request(names=["control.speed"]))
            assert spin_until(ex, fut.done, 10)
            return fut.result().values[0].double_value
        assert speed_param() == 0.0 and abs(odom[-1]) < 0.05          # hopping in place
        # our side of the match with teleop's writer, or its first keys are lost to us
        assert spin_until(ex, lambda: cmd_sub.get_publisher_count() >= 1, 20)
        for _ in range(5):
            os.write(fd, b"w")
        assert spin_until(ex, lambda: len(speeds) >= 5, 20), speeds
        assert speeds[-5:] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5], abs=1e-12)
        assert spin_until(ex, lambda: abs(speed_param() - 0.5) < 1e-12, 20)
        x0 = odom[-1]
        assert spin_until(ex, lambda: odom[-1] - x0 > 0.5, 60), (x0, odom[-1])  # it runs
        assert b"speed +0.50 m/s" in out or read_until(lambda: b"speed +0.50 m/s" in out, 10)
        # and by a topic, as ``ros2 topic pub --once /kb/cmd_vel ...`` (its default QoS)
        from rclpy.qos import QoSProfile
        pub = node.create_publisher(TwistStamped, "/kb/cmd_vel", QoSProfile(depth=10))
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 10)
        side = ReaderSide(node)     # and the controller's side: teleop's writer and ours
        want = {"kb/controller": {"/kb/cmd_vel": 2}}
        assert spin_until(ex, lambda: side.has(want), 20), side.missing(want)
        msg = TwistStamped()
        msg.twist.linear.x = 0.25
        pub.publish(msg)
        assert spin_until(ex, lambda: abs(speed_param() - 0.25) < 1e-12, 20)
        os.write(fd, b"q")
        assert read_until(lambda: b"keyboard teleop quit" in out, 60), \
            out.decode(errors="replace")[-2000:]
        end = time.monotonic() + 60
        status = None
        while time.monotonic() < end:
            got, status = os.waitpid(pid, os.WNOHANG)
            if got:
                break
            read_until(lambda: False, 0.1)
        assert status is not None and os.waitstatus_to_exitcode(status) == 0, \
            out.decode(errors="replace")[-2000:]
        pid = 0
        assert len(kids) >= 3                                 # sim, controller, teleop
        alive = [k for k in kids if _living(k)]
        assert not alive, alive
    finally:
        if pid:
            try:
                os.killpg(pid, signal.SIGINT)
                time.sleep(3)
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
        for k in kids:
            try:
                os.kill(k, signal.SIGKILL)
            except ProcessLookupError:
                pass
        os.close(fd)
