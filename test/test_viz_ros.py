"""Drawing the robot over DDS: a ``hopper launch`` bag, and the Foxglove server.

Isolated like every DDS test (ros_helpers: own ROS_DOMAIN_ID, localhost, every
process stopped).  Acceptance (issue 13): the launch bag passes the same checks
as a headless one (test_viz.check_drawable_bag: URDF from the bag, its joints
the /joint_states names, FK foot on /hopper/foot to 1e-9 m).
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from ros_helpers import domain, procs, ros_env, ros_node, spin_until  # noqa: F401
from test_viz import check_drawable_bag

from hopper_sim.app import launcher
from hopper_sim.model import conventions as cv
from hopper_sim.run import bag, scenario

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[1]


def _short(tmp_path: Path, name: str, duration: float) -> Path:
    doc = yaml.safe_load((ROOT / "config" / "scenarios" / f"{name}.yaml").read_text())
    doc["scenario"]["duration"] = duration
    doc["scenario"]["params"] = str(ROOT / "config" / "hopper.yaml")
    path = tmp_path / f"{name}_{duration:g}s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_launch_bag_draws_the_robot(tmp_path):
    sc_path = _short(tmp_path, "fig10", 2.0)
    out = tmp_path / "bag"
    res = launcher.launch(str(sc_path), str(out), mode="lockstep", domain_id=domain(12),
                          timeout=120, log_dir=str(tmp_path))
    assert res.code == 0, res.message
    assert check_drawable_bag(out) >= 50
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["hopper_sim.scenario"] == scenario.load(sc_path).name
    assert meta["custom_data"]["hopper_sim.params_digest"] == bag.params_digest(
        scenario.load(sc_path))
    for entry in meta["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        (q,) = tm["offered_qos_profiles"]
        _, rel = cv.relative(tm["name"], cv.OFFERED_QOS)   # the bag: resolved names
        assert q["durability"] == cv.OFFERED_QOS[rel]["durability"], tm["name"]


# ------------------------------------------------------------------ Foxglove live
#: what foxglove-sdk 0.30 speaks (the app offers it with foxglove.websocket.v1; the op
#: codes and the message-data frame are the same)
SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ws_connect(port: int, timeout: float):
    import time

    from websockets.sync.client import connect
    end = time.monotonic() + timeout
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                           open_timeout=2, max_size=None)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def test_foxglove_server_serves_the_robot(tmp_path, procs, ros_node):
    """A websocket client sees the channels advertised, subscribes, and receives frame
    transforms whose odom -> base_link values equal /odom of the same stamp; the model
    (URDF) and the plot values come too."""
    import json
    import os
    import signal
    import struct
    import subprocess
    import sys
    import time

    from hopper_sim.run import wire
    from hopper_sim.run.wire import TYPESTORE
    sc_path = _short(tmp_path, "fig10", 30.0)
    dom, port = domain(13), _free_port()
    viz = procs("viz", ["-p", f"port:={port}"], dom, tmp_path / "viz.log")
    env = launcher.ros_env(dom)
    launch = subprocess.Popen(
        [sys.executable, "-m", "hopper_sim.app.cli", "launch", str(sc_path), "--bag",
         str(tmp_path / "bag"), "--mode", "realtime", "--domain-id", str(dom),
         "--log-dir", str(tmp_path)], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        node, ex = ros_node(dom)
        odom: dict[int, tuple] = {}

        def on_odom(data):
            got = wire.parse_odom(data)
            if got is not None:
                odom[got[0]] = got[1]
        from nav_msgs.msg import Odometry
        node.create_subscription(Odometry, cv.TOPIC_ODOM, on_odom, 5000, raw=True)
        import threading
        stop = threading.Event()

        def spin() -> None:   # the 1 kHz /odom taken while the test reads the websocket
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.05)
        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        import contextlib
        closing = contextlib.ExitStack()
        ws = closing.enter_context(_ws_connect(port, 30.0))
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[str, dict] = {}
        end = time.monotonic() + 30
        description = cv.resolve(cv.TOPIC_ROBOT_DESCRIPTION)   # channels: the resolved names
        while not {cv.TOPIC_TF, description, cv.FOXGLOVE_PLOT_CHANNEL} <= set(channels):
            assert time.monotonic() < end, f"channels advertised: {sorted(channels)}"
            msg = ws.recv(timeout=5)
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc.get("op") == "advertise":
                    channels.update({c["topic"]: c for c in doc["channels"]})
        assert channels[cv.TOPIC_TF]["schemaName"] == "tf2_msgs/msg/TFMessage"
        assert channels[cv.TOPIC_TF]["encoding"] == "cdr"
        wanted = (cv.TOPIC_TF, description, cv.FOXGLOVE_PLOT_CHANNEL)
        subs = dict(enumerate(wanted))
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
        got: dict[str, list] = {t: [] for t in wanted}
        end = time.monotonic() + 60
        while len(got[cv.TOPIC_TF]) < 30 or not got[description] \
                or not got[cv.FOXGLOVE_PLOT_CHANNEL]:
            assert time.monotonic() < end, {t: len(v) for t, v in got.items()}
            assert launch.poll() is None and viz.proc.poll() is None, "a process ended early"
            try:
                msg = ws.recv(timeout=0.02)
            except TimeoutError:
                continue
            if isinstance(msg, bytes) and msg[0] == 0x01:   # message data
                sub_id, log_ns = struct.unpack_from("<IQ", msg, 1)
                got[subs[sub_id]].append((log_ns, msg[13:]))
        # the model: a URDF whose moving joints are the /joint_states joints
        text = TYPESTORE.deserialize_cdr(got[description][0][1],
                                         "std_msgs/msg/String").data
        from test_viz import _robot
        assert _robot(text).actuated_joint_names == list(cv.JOINT_NAMES)
        plot = json.loads(got[cv.FOXGLOVE_PLOT_CHANNEL][-1][1])
        assert set(plot) == {"t", "speed", "desired_speed", "theta2", "phase"}
        # frames: odom -> base_link equals /odom of the same stamp, exactly
        end = time.monotonic() + 10
        while max(odom, default=0) < got[cv.TOPIC_TF][-1][0] and time.monotonic() < end:
            time.sleep(0.05)
        stop.set()
        spinner.join(5)
        x2, z2, qy, qw = (wire.ODOM.index(n) for n in ("x2", "z2", "qy", "qw"))
        matched = 0
        for log_ns, data in got[cv.TOPIC_TF]:
            tf = TYPESTORE.deserialize_cdr(data, "tf2_msgs/msg/TFMessage")
            (base,) = [t for t in tf.transforms if t.child_frame_id == cv.FRAME_BASE]
            assert base.header.frame_id == cv.FRAME_ODOM
            stamp = base.header.stamp.sec * cv.NS + base.header.stamp.nanosec
            assert stamp == log_ns
            o = odom.get(stamp)
            if o is None:       # best effort both ways: a sample may be missing
                continue
            v, r = base.transform.translation, base.transform.rotation
            assert (v.x, v.z, r.y, r.w) == (o[x2], o[z2], o[qy], o[qw])
            matched += 1
        assert matched >= 20, f"only {matched} /tf stamps found among the /odom received"
        closing.close()
    finally:
        if "stop" in locals():
            stop.set()
            spinner.join(5)
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGINT)
            try:
                launch.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(launch.pid, signal.SIGKILL)
                launch.wait()


def test_foxglove_port_in_use_is_a_clear_error(tmp_path, procs):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        viz = procs("viz", ["-p", f"port:={port}"], domain(14), tmp_path / "viz.log")
        code = viz.proc.wait(60)
    log = (tmp_path / "viz.log").read_text()
    assert code == 2, log
    assert f"port {port}" in log and "Traceback" not in log


def test_sim_latches_its_robot_description(tmp_path, procs, ros_node):
    """A subscriber that joins late still gets the URDF of the running model."""
    import time

    from std_msgs.msg import String

    from hopper_sim.model import urdf
    from hopper_sim.ros import qos
    dom = domain(15)
    procs("sim", ["-p", "mode:=realtime", "-p", "model.r2:=0.45"], dom, tmp_path / "sim.log")
    time.sleep(3.0)   # the sim has published it long before we subscribe
    node, ex = ros_node(dom)
    got = []
    node.create_subscription(String, cv.TOPIC_ROBOT_DESCRIPTION, lambda m: got.append(m.data),
                             qos.LATCHED_QOS)
    assert spin_until(ex, lambda: got, 20), "no /robot_description for a late subscriber"
    from hopper_sim.model.params import SimParams
    want = urdf.robot_urdf(SimParams().with_overrides({"model.r2": 0.45}))
    assert got[0] == want
