"""What the nodes say: the sim waits for a controller (no watchdog trip before the first
command), and the controller logs a fall with its time and cause."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import domain, procs, ros_env, ros_node, spin_until  # noqa: F401
from test_safety_ros import Watch

from hopper_sim.ros import sim_node

pytestmark = pytest.mark.ros


def test_sim_waits_for_a_controller_then_its_watchdog_counts(tmp_path, procs, ros_node):
    dom = domain(66)
    procs("sim", ["-p", "mode:=realtime", "-p", "start_delay:=0.2"], dom, tmp_path / "sim.log")
    node, ex = ros_node(dom)
    w = Watch(node, ex, js=False)
    # diag_period is 1 s: two reports of a sim running with nobody answering
    w.until(lambda: len(w.diags("sim")) >= 3 and int(w.diags("sim")[-1][4]["states"]) > 1500,
            60, "the sim's reports")
    before = w.diags("sim")
    assert all(d[2] == 0 and d[3] == sim_node.WAITING for d in before[1:]), \
        [(d[2], d[3]) for d in before]
    assert all(d[4]["command_timeouts"] == "0" for d in before), before[-1][4]
    assert int(before[-1][4]["safe_ticks"]) > 1000     # its safe command meanwhile
    assert "no command for" not in (tmp_path / "sim.log").read_text()
    # a controller comes: the status is ok, and still no trip was counted
    procs("controller", ["-p", "wait_for_subscribers:=0"], dom, tmp_path / "controller.log")
    w.until(lambda: len(w.phase) > 500, 60, "the controller's answers")
    w.until(lambda: any(d[3] == "ok" for d in w.diags("sim")), 10, "the sim's ok")
    assert "first command: a controller answers" in (tmp_path / "sim.log").read_text()


def test_controller_logs_a_fall_with_time_and_cause(tmp_path, procs, ros_node):
    dom = domain(67)
    # the hip starts below fall_hip: the first state is a fall (the latch's own rule)
    procs("controller", ["-p", "wait_for_subscribers:=0", "-p", "control.fall_hip:=2.0"], dom,
          tmp_path / "controller.log")
    procs("sim", ["-p", "mode:=realtime", "-p", "start_delay:=0.2"], dom, tmp_path / "sim.log")
    node, ex = ros_node(dom)
    w = Watch(node, ex, js=False)
    w.until(lambda: len(w.phase) > 200, 60, "the controller's answers")
    w.until(lambda: any(d[3].startswith("fell at t = ") for d in w.diags("controller")), 10,
            "the fall in the controller's report")
    status = next(d for d in w.diags("controller") if d[3].startswith("fell at t = "))
    assert status[2] == 1 and "hip at" in status[3] and "< fall_hip = 2.0 m" in status[3], status
    assert spin_until(ex, lambda: "fell at t = " in (tmp_path / "controller.log").read_text(), 5)
    log = [x for x in (tmp_path / "controller.log").read_text().splitlines() if "fell at" in x]
    assert len(log) == 1 and "[ERROR]" in log[0] and "(sim time): hip at" in log[0], log
    assert "until ~/reset" in log[0]
    assert all(ph == 10 for _, _, ph in w.phase[-100:])   # the latch holds: SAFE
