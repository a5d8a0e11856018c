"""Reading untrusted serialized messages in the nodes: bytes in, a message or None out.

The low-rate topics (setpoints, pushes, the e-stop) are subscribed raw and read
here with rosbags' typestore, which raises only Python exceptions on bad bytes
(rclpy's deserializer raises out of the executor).  Anything that does not
parse is None: the caller counts it.
"""
from __future__ import annotations

from typing import Any

from hopper_sim.run.bag import TYPESTORE


def decode(data: bytes, msgtype: str) -> Any | None:
    """The message of ``msgtype`` (e.g. ``std_msgs/msg/Bool``) in ``data``, or None."""
    try:
        return TYPESTORE.deserialize_cdr(bytes(data), msgtype)
    except Exception:  # any malformed input: truncated, garbage, another type
        return None
