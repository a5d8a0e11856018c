"""rclpy QoS profiles of the hopper topics, built from the plain data in conventions."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hopper_sim.model import conventions as cv

_REL = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DUR = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos(spec: Mapping[str, Any]) -> QoSProfile:
    """An rclpy profile from a ``conventions.QOS_*`` mapping."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(spec["depth"]),
                      reliability=_REL[spec["reliability"]], durability=_DUR[spec["durability"]])


SENSOR_QOS = qos(cv.QOS_SENSOR)
COMMAND_QOS = qos(cv.QOS_COMMAND)
SETPOINT_QOS = qos(cv.QOS_SETPOINT)
CONTROL_IN_QOS = qos(cv.QOS_CONTROL_IN)
COMMAND_IN_QOS = qos(cv.QOS_COMMAND_IN)
CLOCK_QOS = qos(cv.QOS_CLOCK)
RECORD_QOS = qos(cv.QOS_RECORD)
MARKER_QOS = qos(cv.QOS_MARKERS)
DIAGNOSTICS_QOS = qos(cv.QOS_DIAGNOSTICS)
ESTOP_QOS = qos(cv.QOS_ESTOP)
TF_QOS = qos(cv.QOS_TF)
LATCHED_QOS = qos(cv.QOS_LATCHED)
VIZ_IN_QOS = qos(cv.QOS_VIZ_IN)
