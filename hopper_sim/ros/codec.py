"""The rclpy message class of a type name: what rclpy needs to publish and subscribe bytes.

The bytes themselves are packed and read by :mod:`hopper_sim.run.wire`.
"""
from __future__ import annotations

import importlib


def msg_class(type_name: str):
    """The rclpy message class of a type name (``sensor_msgs/msg/JointState``)."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)
