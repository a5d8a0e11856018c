"""The node commands' command line (``hopper sim|controller|teleop|record``): ``--help``
lists every parameter with its type, default, unit and how to set it; an argument the
node cannot take is one line and exit code 2, before rclpy starts; teleop's status."""
from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from ros_helpers import domain

from hopper_control.params import ControllerParams
from hopper_sim.ros import usage
from hopper_sim.ros.declare import node_specs
from hopper_sim.ros.node_params import NODE_GROUPS, NODE_READ_ONLY, NODE_SHARED_GROUPS

ROOT = Path(__file__).resolve().parents[1]


def hopper(*args: str) -> subprocess.CompletedProcess:
    """The command as a user runs it (a node that starts at all is on its own domain)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(domain(65))}
    return subprocess.run([sys.executable, "-m", "hopper_sim.app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize("node", sorted(NODE_GROUPS))
def test_help_lists_every_parameter_with_type_default_unit(node):
    r = hopper(node, "--help")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith(f"usage: hopper {node} [-h] [--ros-args [-p NAME:=VALUE]...")
    assert "--ros-args -p " in out and "--params-file" in out
    assert f"ros2 param set /{node} NAME VALUE" in out
    lines = out.splitlines()
    for g in (NODE_GROUPS[node], *NODE_SHARED_GROUPS[node]):
        for f in fields(g):
            name, m = g.dotted(f.name), f.metadata
            head = next((x for x in lines if x.split()[:1] == [name]), None)
            assert head is not None, f"{name} missing from hopper {node} --help"
            kind = {float: "double", int: "integer", bool: "bool", str: "string"}[
                m.get("kind", float)]
            assert head.split()[1] == kind, head
            assert "default" in head, head
            if m["unit"] != "-":
                assert f" {m['unit']}" in head, head
            if m.get("lo") is not None and m.get("kind", float) in (float, int):
                assert f"{m['lo']:g}" in head and f"{m['hi']:g}" in head, head
            assert ("[read-only" in head) == (name in NODE_READ_ONLY[node]), head


@pytest.mark.parametrize("args, first", [
    (("sim", "--mode", "lockstep"),
     "hopper sim: unknown argument '--mode' (parameters are set with hopper sim --ros-args "
     "-p mode:=lockstep)"),
    (("sim", "-p", "mode:=realtime"),
     "hopper sim: '-p mode:=realtime' is a ROS argument outside --ros-args, not applied "
     "(write: hopper sim --ros-args -p mode:=realtime)"),
    (("controller", "--k1", "3"), "hopper controller: unknown argument '--k1' (did you mean "
                                  "--ros-args -p control.K1:=...?"),
    (("record", "out"), "hopper record: unknown argument 'out' (see hopper record --help)"),
    (("teleop", "--ros-args", "-p", "lead:=1.0", "extra"),
     "hopper teleop: unknown ROS argument(s) ['extra'] (see hopper teleop --help)"),
])
def test_unknown_argument_is_one_line_and_exit_2(args, first):
    r = hopper(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(first), r.stderr
    assert "Traceback" not in r.stderr and "[rcl]" not in r.stderr   # before rclpy/rcl


@pytest.mark.ros   # the node starts (its own domain) and stops before spinning
def test_unknown_parameter_override_is_an_error_naming_the_closest():
    r = hopper("sim", "--ros-args", "-p", "moed:=lockstep")
    assert r.returncode == 2, (r.stdout, r.stderr)
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("hopper sim: unknown parameter(s) moed (did you mean mode?)"), \
        r.stderr


@pytest.mark.ros   # the node starts (its own domain) and stops before spinning
def test_a_parameter_of_the_wrong_type_is_one_line():
    r = hopper("sim", "--ros-args", "-p", "duration:=abc")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip().splitlines()[-1] == \
        "hopper sim: duration: expected a double [s], got 'abc' (string)", r.stderr


def test_user_args_are_those_outside_ros_args():
    argv = ["hopper-sim", "a", "--ros-args", "-p", "x:=1", "--", "b", "--ros-args", "-r",
            "c:=d"]
    assert usage.user_args(argv) == ["a", "b"]
    assert usage.argument_error("hopper sim", [], "sim") is None
    assert usage.argument_error("hopper sim", ["-h"], "sim") is None
    assert set(node_specs("record")) == {"bag", "storage", "flush_period", "topics", "scenario",
                                         "rt_priority", "nice"}


# ------------------------------------------------------------------------ teleop status
def test_teleop_keys_status_and_unknown_keys():
    from hopper_sim.ros.teleop_node import (
        METHODS,
        KeyState,
        from_controller,
        on_key,
        status_line,
    )

    d = ControllerParams()
    st = KeyState(d.speed, d.height, d.method)
    st, act = on_key(st, "w")
    assert act == "speed" and st.speed == pytest.approx(d.speed + 0.1)
    st, act = on_key(st, "e")
    assert act == "height" and st.height == pytest.approx(d.height + 0.05)
    st, act = on_key(st, "3")
    assert act == "method" and st.method == 3
    line = status_line(st)
    assert "\n" not in line
    assert f"speed {st.speed:+.2f} m/s" in line and f"height {st.height:.2f} m" in line
    assert f"method 3 ({METHODS[3]})" in line and "NO CONTROLLER" in line
    st2, act = on_key(st, "z")
    assert act is None and "unknown key 'z'" in status_line(st2) and "w/x speed" in st2.note
    assert (st2.speed, st2.height, st2.method) == (st.speed, st.height, st.method)
    st3, _ = on_key(st2, "s")
    assert st3.speed == 0.0 and st3.note == ""         # a known key clears the note
    assert "controller listening" in status_line(KeyState(0.0, 0.5, 1, controller=True))
    for _ in range(30):
        st3, _ = on_key(st3, "c")
    assert st3.height == 0.0                            # never below the ground
    assert on_key(st3, "\n") == (st3, None)             # line mode's Enter: nothing
    assert on_key(st3, "q")[1] == "quit"
    # a controller that answers: the line shows its own values
    now = from_controller(st3, {"control.speed": 0.7, "control.height": 0.55,
                                "control.method": 1, "control.K1": 0.3})
    assert (now.speed, now.height, now.method) == (0.7, 0.55, 1)
    assert "speed +0.70 m/s | height 0.55 m | method 1 (foot placement)" in status_line(now)
