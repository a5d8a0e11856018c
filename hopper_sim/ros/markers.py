"""The sim's own visualization_msgs/MarkerArray (``publish_markers``) for RViz and Foxglove.

The same markers as every bag carries (body, leg, foot red in stance, CG print,
ground; hopper_sim.run.frames, wire.MARKERS), at ``marker_rate`` rather than the
bags' VIZ_RATE_HZ.
"""
from __future__ import annotations

from rclpy.node import Node

from hopper_sim.model import conventions as cv
from hopper_sim.model import urdf
from hopper_sim.physics.columns import COL
from hopper_sim.ros.codec import msg_class
from hopper_sim.ros.qos import MARKER_QOS
from hopper_sim.run import frames, wire


class Markers:
    """Publishes wire.MARKERS of every ``every``-th state; the CG print follows every state."""

    def __init__(self, node: Node, sim) -> None:
        self.sim = sim
        self.pub = node.create_publisher(msg_class(wire.MARKERS.msgtype), cv.TOPIC_MARKERS,
                                         MARKER_QOS)
        rate = node.get_parameter("marker_rate").value
        self.every = max(1, round(sim.params.integrator.rate_hz / max(rate, 1e-3)))
        self.cg = frames.CgPrint()
        self.frames = frames.Frames(urdf.joints(sim.params))

    def update(self, row, k: int) -> None:
        cg = self.cg.update(row[COL.x2], row[COL.contact] != 0.0)
        if k % self.every:
            return
        r = row.tolist() if hasattr(row, "tolist") else row
        js = dict(zip(wire.JOINT_STATES.values, wire.JOINT_STATES.values_from_row(r)))
        odom = dict(zip(wire.ODOM.values, wire.ODOM.values_from_row(r)))
        sec, nsec = cv.split_ns(cv.t_to_ns(r[COL.t]))
        self.pub.publish(frames.pack(wire.MARKERS, self.frames.markers(
            sec, nsec, js, odom, int(r[COL.contact]), cg)))
