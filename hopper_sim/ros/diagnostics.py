"""/diagnostics of each node and its fault log (counted by kind, logged once per burst)."""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from rclpy.node import Node

from hopper_sim.model import conventions as cv
from hopper_sim.ros.qos import DIAGNOSTICS_QOS


def apply_safety(node, safety) -> None:
    """``safety.*`` changed while running: the fault logs and /diagnostics follow."""
    node.faults.quiet = node.gaps.quiet = safety.log_quiet
    node.diag.set_period(safety.diag_period)


class Diagnostics:
    """This node's status on /diagnostics (diagnostic_msgs/DiagnosticArray).

    One DiagnosticStatus named ``hopper_sim: NODE`` (the node's name as it runs;
    ``hopper_sim: NS/NODE`` in
    namespace ``/NS``: /diagnostics is global) (hardware_id ``hopper``),
    sent every ``period`` seconds of wall time, and at once by :meth:`update`
    when ``status()`` -> (level, message) has changed; ``values()`` gives its
    key/value pairs.  Levels as DiagnosticStatus: OK 0, WARN 1, ERROR 2, STALE 3.
    The header stamp is ``now_ns()`` (sim and controller pass the sim time of their
    last state), else the node's clock (the recorder).
    """

    OK, WARN, ERROR, STALE = 0, 1, 2, 3

    def __init__(self, node: Node, period: float,
                 values: Callable[[], Mapping[str, Any]],
                 status: Callable[[], tuple[int, str]],
                 now_ns: Callable[[], int] | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.clock import Clock, ClockType
        self.Array, self.Status, self.KeyValue = DiagnosticArray, DiagnosticStatus, KeyValue
        # /diagnostics is global: in a namespace the status names it (hopper_sim: a/sim),
        # and a node renamed (-r __node:=record2) goes by its new name
        ns = node.get_namespace().strip("/")
        self.node, self.values, self.status = node, values, status
        self.name = f"hopper_sim: {ns + '/' if ns else ''}{node.get_name()}"
        self.now_ns = now_ns
        self.pub = node.create_publisher(DiagnosticArray, cv.TOPIC_DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.level, self.message = self.OK, "ok"
        self.sent = 0
        self._clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.period = period
        self.timer = node.create_timer(period, self.publish, clock=self._clock)

    def set_period(self, period: float) -> None:
        """A new period (``safety.diag_period`` set while running)."""
        if period != self.period:
            self.node.destroy_timer(self.timer)
            self.period = period
            self.timer = self.node.create_timer(period, self.publish, clock=self._clock)

    def update(self) -> None:
        """Publish now if the status has changed."""
        if self.status() != (self.level, self.message):
            self.publish()

    def publish(self) -> None:
        self.level, self.message = self.status()
        st = self.Status(level=bytes([self.level]), name=self.name, message=self.message,
                         hardware_id="hopper")
        st.values = [self.KeyValue(key=str(k), value=str(v)) for k, v in self.values().items()]
        msg = self.Array(status=[st])
        if self.now_ns is None:
            msg.header.stamp = self.node.get_clock().now().to_msg()
        else:
            msg.header.stamp.sec, msg.header.stamp.nanosec = cv.split_ns(self.now_ns())
        self.pub.publish(msg)
        self.sent += 1

    def flush(self, timeout: float = 1.0) -> None:
        """Before exiting: every reliable reader has the last status."""
        from rclpy.duration import Duration
        self.pub.wait_for_all_acked(Duration(seconds=timeout))


class Faults:
    """Bad input of one node: every fault counted by kind, logged once per burst."""

    @property
    def quiet(self) -> float:
        return self.log.quiet

    @quiet.setter
    def quiet(self, seconds: float) -> None:
        self.log.quiet = seconds

    def __init__(self, node: Node, quiet: float) -> None:
        from hopper_control.safety import FaultLog
        self.node = node
        self.log = FaultLog(quiet=quiet)

    def __call__(self, key: str, detail: str = "") -> None:
        line = self.log.record(key, time.monotonic())
        if line is not None:
            self.node.get_logger().warning(line + (f": {detail}" if detail else "")
                                           + " (further faults of this burst are only counted)")

    @property
    def counts(self) -> dict[str, int]:
        return self.log.counts

    @property
    def total(self) -> int:
        return self.log.total
