"""Message classes for rclpy, and reading untrusted low-rate messages: bytes in, message or None.

The low-rate topics (setpoints, pushes, the e-stop) are subscribed raw and read
here with rosbags' typestore, which raises only Python exceptions on bad bytes
(rclpy's deserializer raises out of the executor).  Anything that does not
parse is None: the caller counts it.
"""
from __future__ import annotations

import importlib
from typing import Any

from hopper_sim.run.wire import TYPESTORE


def msg_class(type_name: str):
    """The rclpy message class of a type name (``sensor_msgs/msg/JointState``).

    The hot topics go over the wire as bytes (hopper_sim.run.wire); rclpy needs the
    class only to create their publishers and raw subscriptions.
    """
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def decode(data: bytes, msgtype: str) -> Any | None:
    """The message of ``msgtype`` (e.g. ``std_msgs/msg/Bool``) in ``data``, or None."""
    try:
        return TYPESTORE.deserialize_cdr(bytes(data), msgtype)
    except Exception:  # any malformed input: truncated, garbage, another type
        return None
