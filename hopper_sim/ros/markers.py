"""visualization_msgs/MarkerArray of the hopper for RViz and Foxglove."""
from __future__ import annotations

import math
from typing import Any

from rclpy.node import Node

from hopper_sim.model import conventions as cv
from hopper_sim.physics.columns import COL
from hopper_sim.ros.qos import MARKER_QOS


class Markers:
    """visualization_msgs/MarkerArray of body, leg, foot and the last CG print, ~30 Hz.

    Frame ``odom``; the paper's y is z.  The CG print is the ground segment the
    body CG travelled over during the last stance (touchdown to lift-off).
    """

    def __init__(self, node: Node, sim) -> None:
        from visualization_msgs.msg import Marker, MarkerArray
        self.Marker, self.MarkerArray = Marker, MarkerArray
        self.sim = sim
        self.pub = node.create_publisher(MarkerArray, cv.TOPIC_MARKERS, MARKER_QOS)
        rate = node.get_parameter("marker_rate").value
        self.every = max(1, round(sim.params.integrator.rate_hz / max(rate, 1e-3)))
        self.print_x = [0.0, 0.0]
        self.contact = False

    def _marker(self, mid: int, kind: int, stamp, rgb, scale) -> Any:
        m = self.Marker()
        m.header.frame_id, m.header.stamp = cv.FRAME_ODOM, stamp
        m.ns, m.id, m.type, m.action = "hopper", mid, kind, 0
        m.scale.x, m.scale.y, m.scale.z = scale
        m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
        m.pose.orientation.w = 1.0
        return m

    def update(self, row, k: int) -> None:
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import Point
        contact = row[COL.contact] != 0.0
        if contact != self.contact:
            self.print_x[0 if contact else 1] = row[COL.x2]
            self.contact = contact
        if k % self.every:
            return
        sec, nsec = cv.split_ns(cv.t_to_ns(row[COL.t]))
        stamp = Time(sec=sec, nanosec=nsec)
        M, model = self.Marker, self.sim.params.model
        x2, z2, th2 = row[COL.x2], row[COL.y2], row[COL.theta2]
        body = self._marker(0, M.CUBE, stamp, (0.2, 0.4, 0.8), (0.15, 0.3, 2 * model.r2 + 0.1))
        body.pose.position.x, body.pose.position.z = x2, z2
        body.pose.orientation.y, body.pose.orientation.w = math.sin(th2 / 2), math.cos(th2 / 2)
        hip = Point(x=x2 - model.r2 * math.sin(th2), z=z2 - model.r2 * math.cos(th2))
        foot = Point(x=row[COL.x0], z=row[COL.y0])
        leg = self._marker(1, M.LINE_STRIP, stamp, (0.9, 0.5, 0.1), (0.04, 0.0, 0.0))
        leg.points = [hip, foot]
        ball = self._marker(2, M.SPHERE, stamp, (0.9, 0.1, 0.1) if contact else (0.3, 0.3, 0.3),
                            (0.06, 0.06, 0.06))
        ball.pose.position = Point(x=row[COL.x0], z=row[COL.y0])
        cg = self._marker(3, M.LINE_LIST, stamp, (0.1, 0.8, 0.2), (0.02, 0.0, 0.0))
        cg.points = [Point(x=self.print_x[0]), Point(x=self.print_x[1])]
        self.pub.publish(self.MarkerArray(markers=[body, leg, ball, cg]))
