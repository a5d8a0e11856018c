"""The nodes' guarded boundary over DDS: what a buggy or hostile participant sends.

Regression tests of the probe that stopped all three nodes: four raw bytes on
/hopper/command ended the sim with rclpy's RMWError; a parameter type code
outside the enum ended the node through rclpy's own parameter service; and
``~/pause(false)`` did not release a ``hold_at`` hold.  (The broad property
fuzzer is test_fuzz_ros.py.)
"""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import ReaderSide, domain, procs, ros_env, ros_node, spin_until  # noqa: F401
from test_safety_ros import Watch, start_pair

from hopper_sim.app import launcher
from hopper_sim.model import conventions as cv
from hopper_sim.run import bag

pytestmark = pytest.mark.ros

#: what a participant can send that rclpy cannot deserialize
GARBAGE = (b"\x00\x01\x00\x00", b"\x00\x01", b"\xff" * 7)
#: topic -> the nodes that subscribe it (and count it in `rx <topic>`)
SUBSCRIBED = {cv.TOPIC_COMMAND: ("sim", "record"), cv.TOPIC_PUSH: ("sim",),
              cv.TOPIC_CMD_VEL: ("controller", "record"),
              cv.TOPIC_DESIRED_HEIGHT: ("controller", "record"),
              cv.TOPIC_DESIRED_POSITION: ("controller", "record"),
              cv.TOPIC_ESTOP: ("controller", "record")}
TYPES = {**cv.TOPIC_TYPES, cv.TOPIC_PUSH: "geometry_msgs/msg/WrenchStamped"}


def _msg_class(type_name: str):
    import importlib
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def test_raw_garbage_on_every_subscription_is_counted_and_nothing_stops(tmp_path, procs,
                                                                        ros_node):
    from rclpy.qos import QoSProfile
    dom = domain(61)
    ctl, sim = start_pair(procs, dom, tmp_path)
    rec = procs("record", ["-p", f"bag:={tmp_path / 'bag'}"], dom, tmp_path / "record.log")
    node, ex = ros_node(dom)
    w = Watch(node, ex)
    pubs = {t: node.create_publisher(_msg_class(TYPES[t]), t, QoSProfile(depth=100))
            for t in SUBSCRIBED}
    # the readers' side too (the garbage is counted as it lands): ours, and on
    # /hopper/command the controller's writer
    side = ReaderSide(node)
    want: dict[str, dict[str, int]] = {}
    for t, names in SUBSCRIBED.items():
        for n in names:
            want.setdefault(n, {})[pubs[t].topic_name] = 2 if t == cv.TOPIC_COMMAND else 1
    w.until(lambda: len(w.phase) > 200 and all(
        p.get_subscription_count() >= len(SUBSCRIBED[t]) for t, p in pubs.items())
        and side.has(want), 60, "nodes")
    t0 = time.monotonic()
    for _ in range(20):
        for p in pubs.values():
            for data in GARBAGE:
                p.publish(data)
        w.spin(0.01)
    sent = 20 * len(GARBAGE)

    def counted(name: str, topic: str) -> bool:
        d = w.diags(name, after=t0)
        return bool(d) and int(d[-1][4].get(f"rx {cv.resolve(topic)}", 0)) >= sent

    for topic, names in SUBSCRIBED.items():
        for name in names:
            assert spin_until(ex, lambda n=name, t=topic: counted(n, t), 10), \
                (name, topic, w.diags(name)[-1:])
    for name in ("sim", "controller"):
        kv = w.diags(name)[-1][4]
        unreadable = sum(int(v) for k, v in kv.items() if k.startswith("fault: ")
                         and "unreadable" in k)
        # every garbage message a node takes is refused as unreadable (the commands'
        # /joint_states-layout check counts one kind for the sim)
        assert unreadable >= sent * (2 if name == "sim" else 4), (name, kv)
        assert int(kv["callback errors"]) == 0, kv
    assert ctl.code is None and sim.code is None and rec.code is None
    n = len(w.phase)
    w.spin(0.3)
    assert len(w.phase) > n + 100                     # the loop still runs
    launcher.stop({"record": rec}, ["record"], sigint_wait=10.0)
    assert rec.code == 0, (tmp_path / "record.log").read_text()
    topics = {topic for topic, _, _ in bag.read_messages(tmp_path / "bag")}
    assert cv.resolve(cv.TOPIC_ODOM) in topics        # every message deserializes


def test_parameter_type_code_outside_the_enum_is_counted(tmp_path, procs, ros_node):
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import SetParameters
    dom = domain(62)
    ctl, sim = start_pair(procs, dom, tmp_path)
    node, ex = ros_node(dom)
    w = Watch(node, ex)
    clients = {n: node.create_client(SetParameters, f"/{n}/set_parameters")
               for n in ("sim", "controller")}
    w.until(lambda: len(w.phase) > 200 and all(c.service_is_ready() for c in clients.values()),
            60, "nodes")
    t0 = time.monotonic()
    bad = {"sim": (("push_duration", 5e-324), ("rt_priority", float("inf"))),
           "controller": (("control.K1", 5e-324), ("wait_for_subscribers", float("inf")))}
    for node_name, client in clients.items():
        for code in (200, 255, 10):
            req = SetParameters.Request(parameters=[Parameter(
                name=bad[node_name][0][0], value=ParameterValue(type=code))])
            client.call_async(req)        # rclpy's service raises: no answer may come
        for name, x in bad[node_name]:
            value = ParameterValue(type=3, double_value=x)
            fut = client.call_async(SetParameters.Request(parameters=[Parameter(
                name=name, value=value)]))
            w.until(fut.done, 10, f"set {name}")
            res = fut.result().results[0]
            assert not res.successful and res.reason, (name, res)
    for name in ("sim", "controller"):
        assert spin_until(ex, lambda n=name: bool(w.diags(n, after=t0 + 1.5)), 10)
    assert ctl.code is None and sim.code is None
    n = len(w.phase)
    w.spin(0.3)
    assert len(w.phase) > n + 100


def test_pause_false_releases_a_hold_at_hold(tmp_path, procs, ros_node):
    from std_srvs.srv import SetBool
    dom = domain(63)
    # the sim starts once this node listens too: it must see the states up to the hold
    start_pair(procs, dom, tmp_path, sim_args=("-p", "hold_at:=0.5", "-p",
                                               "wait_for_subscribers:=2"))
    node, ex = ros_node(dom)
    w = Watch(node, ex, states=True)
    pause = node.create_client(SetBool, "/sim/pause")
    w.until(lambda: pause.service_is_ready() and w.last_js >= 400_000_000, 60, "states")
    w.spin(0.5)
    held = w.last_js
    assert 499_000_000 <= held < 500_000_000 + 1    # the last state before the one held
    fut = pause.call_async(SetBool.Request(data=False))
    w.until(fut.done, 10, "pause(false)")
    assert fut.result().success
    w.until(lambda: w.last_js > 600_000_000, 10, "states past hold_at")
