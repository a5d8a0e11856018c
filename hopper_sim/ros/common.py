"""Fixed-layout CDR for the hopper's 1 kHz messages (rclpy side).

Fixed-layout CDR
----------------
Every hot message (1 kHz) has fixed strings and fixed array lengths, so its
serialized bytes have a fixed layout: a :class:`Layout` serializes one template
with rclpy, locates each numeric field by writing a sentinel into it, checks
itself against ``serialize_message`` and then packs/parses messages with
``struct``, many times cheaper than rclpy's own conversions of these types.  A
received message whose fixed bytes differ
from the template (another publisher's names, frame ids or array lengths) is
deserialized normally and read by its field names, so nothing depends on the
sender being ours.
"""

from __future__ import annotations

import os
import random
import struct
import sys
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message

from hopper_sim.model import conventions as cv

# ---------------------------------------------------------------- fixed-layout CDR
# two sentinels per struct code, every byte distinct: a field is where A and B land
_SENTINELS = {"d": (b"\x11\x22\x33\x44\x55\x66\x77\x3f", b"\x21\x32\x43\x54\x65\x76\x17\x3e"),
              "i": (b"\x44\x33\x22\x11", b"\x45\x36\x27\x18"),
              "I": (b"\x44\x33\x22\x11", b"\x45\x36\x27\x18"),
              "B": (b"\x5a", b"\xa5")}


class _quiet_stderr:
    """Silence fd 2 (C-level output) for a moment."""

    def __enter__(self):
        sys.stderr.flush()
        self.saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)

    def __exit__(self, *exc):
        os.dup2(self.saved, 2)
        os.close(self.saved)


def _locate(msg, path: str):
    *head, last = path.split(".")
    obj = msg
    for part in head:
        obj = getattr(obj, part)
    if last.endswith("]"):
        name, idx = last[:-1].split("[")
        return obj, name, int(idx)
    return obj, last, None


def get_field(msg, path: str):
    obj, name, idx = _locate(msg, path)
    return getattr(obj, name) if idx is None else getattr(obj, name)[idx]


def set_field(msg, path: str, value) -> None:
    obj, name, idx = _locate(msg, path)
    if idx is None:
        setattr(obj, name, value)
    else:
        getattr(obj, name)[idx] = value


class Layout:
    """Pack and parse one message type with fixed strings/lengths via ``struct``.

    ``fields`` are (attribute path, struct code) in serialization order, e.g.
    ``("header.stamp.sec", "i")``, ``("position[0]", "d")``; every other field
    keeps the template's value.  ``fallback(msg) -> tuple`` reads a message of
    a different layout (default: by the same paths).
    """

    def __init__(self, msg_type, template, fields: Sequence[tuple[str, str]],
                 fallback: Callable[[Any], tuple] | None = None):
        self.msg_type = msg_type
        self.paths = [p for p, _ in fields]
        for path, code in fields:
            set_field(template, path, 0.0 if code == "d" else 0)
        self.template = serialize_message(template)
        offsets = []
        for path, code in fields:
            old = get_field(template, path)
            probes = []
            for sentinel in _SENTINELS[code]:
                set_field(template, path, struct.unpack("<" + code, sentinel)[0])
                probes.append(serialize_message(template))
            set_field(template, path, old)
            (a, b), n = _SENTINELS[code], len(_SENTINELS[code][0])
            # padding bytes may hold leftovers of earlier serializations: only a place
            # where the field shows both sentinels is the field
            hits = [i for i in range(len(self.template) - n + 1)
                    if probes[0][i:i + n] == a and probes[1][i:i + n] == b]
            if len(hits) != 1:
                raise RuntimeError(f"Layout {msg_type.__name__}: cannot locate {path}")
            offsets.append(hits[0])
        if offsets != sorted(offsets):
            raise RuntimeError(f"Layout {msg_type.__name__}: fields not in serialization order")
        self._unpack = struct.Struct("<" + "".join(
            "x" * (off - (offsets[i - 1] + struct.calcsize(fields[i - 1][1])) if i else off) + code
            for i, (off, (_, code)) in enumerate(zip(offsets, fields)))).unpack_from
        # contiguous runs of fields -> one pack_into each
        self._runs: list[tuple[Any, int, int, int]] = []
        i = 0
        while i < len(fields):
            j, end = i + 1, offsets[i] + struct.calcsize(fields[i][1])
            while j < len(fields) and offsets[j] == end:
                end += struct.calcsize(fields[j][1])
                j += 1
            fmt = "<" + "".join(code for _, code in fields[i:j])
            self._runs.append((struct.Struct(fmt).pack_into, offsets[i], i, j))
            i = j
        covered = set()
        for off, (_, code) in zip(offsets, fields):
            covered.update(range(off, off + struct.calcsize(code)))
        # Alignment padding is whatever was in rclpy's buffer: find it (a byte whose
        # change leaves the message unchanged), zero it in the template, never compare it.
        ref = deserialize_message(self.template, msg_type)
        tpl = bytearray(self.template)
        with _quiet_stderr():  # the C deserializer complains about the bad probes
            self._find_padding(tpl, covered, ref)
        # rclpy pads some messages at the end (UInt8: 8 bytes, a JointState with an
        # empty array: +8) beyond what rosbag readers accept; publish without it
        end = len(tpl)
        while end > 0 and (end - 1) in covered and not any(
                off <= end - 1 < off + struct.calcsize(code)
                for off, (_, code) in zip(offsets, fields)):
            end -= 1
        self.template = bytes(tpl[:end])
        self.lengths = {end, len(tpl)}
        self._fixed: list[tuple[int, int, bytes]] = []
        start = None
        for k in range(len(self.template) + 1):
            fixed = k < len(self.template) and k not in covered
            if fixed and start is None:
                start = k
            elif not fixed and start is not None:
                self._fixed.append((start, k, self.template[start:k]))
                start = None
        self._fallback = fallback or (lambda m: tuple(get_field(m, p) for p in self.paths))
        self._check(template, fields)

    def _find_padding(self, tpl: bytearray, covered: set, ref) -> None:
        for k in range(len(tpl)):
            if k in covered:
                continue
            probe = bytearray(tpl)
            probe[k] ^= 0xFF
            try:
                same = deserialize_message(bytes(probe), self.msg_type) == ref
            except Exception:
                same = False
            if same:
                covered.add(k)
                tpl[k] = 0

    def _check(self, template, fields) -> None:
        """Packed bytes must deserialize to the values, and rclpy's bytes must parse to them."""
        rng = random.Random(1)
        values = []
        for path, code in fields:
            v = rng.uniform(-9, 9) if code == "d" else rng.randrange(1, 2 if code == "B" else 10**9)
            set_field(template, path, v)
            values.append(v)
        back = deserialize_message(self.pack(values), self.msg_type)
        if tuple(get_field(back, p) for p in self.paths) != tuple(values) or \
                self.parse(serialize_message(template)) != tuple(values) or \
                self._unpack(self.pack(values)) != tuple(values):
            raise RuntimeError(f"Layout {self.msg_type.__name__}: self-check failed")
        for path, code in fields:
            set_field(template, path, 0.0 if code == "d" else 0)

    def pack(self, values: Sequence) -> bytes:
        buf = bytearray(self.template)
        for pack_into, off, i, j in self._runs:
            pack_into(buf, off, *values[i:j])
        return bytes(buf)

    def fits(self, data: bytes) -> bool:
        """``data`` is the template with other field values: same length, same other bytes."""
        if len(data) != len(self.template):
            return False
        return all(data[a:b] == seg for a, b, seg in self._fixed)

    def parse(self, data: bytes) -> tuple | None:
        """The field values of serialized ``data``; None if it cannot be read."""
        if len(data) in self.lengths:
            for a, b, seg in self._fixed:
                if data[a:b] != seg:
                    break
            else:
                return self._unpack(data)
        try:
            return tuple(self._fallback(deserialize_message(data, self.msg_type)))
        except Exception:  # rclpy raises RMWError on bytes it cannot read: unreadable
            return None


def _by_name(names: Sequence[str], picks: Sequence[tuple[str, str]]):
    """Fallback reader of a JointState: values by joint name, not by index."""
    def read(msg):
        out = [msg.header.stamp.sec, msg.header.stamp.nanosec]
        index = {n: i for i, n in enumerate(msg.name)}
        for field, joint in picks:
            out.append(getattr(msg, field)[index[joint]])
        return out
    return read


_LAYOUTS: dict[str, Layout] = {}


def layouts() -> dict[str, Layout]:
    """The hot topics' layouts (built on first use: message imports are slow)."""
    if _LAYOUTS:
        return _LAYOUTS
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt8

    stamp = [("header.stamp.sec", "i"), ("header.stamp.nanosec", "I")]
    js = JointState(name=list(cv.JOINT_NAMES), position=[0.0] * 3, velocity=[0.0] * 3,
                    effort=[0.0] * 3)
    js_fields = stamp + [(f"{f}[{i}]", "d") for f in ("position", "velocity") for i in range(3)]
    js_fields += [("effort[0]", "d"), ("effort[1]", "d")]
    js_picks = [(f, j) for f in ("position", "velocity") for j in cv.JOINT_NAMES]
    js_picks += [("effort", cv.JOINT_HIP), ("effort", cv.JOINT_LEG)]
    _LAYOUTS[cv.TOPIC_JOINT_STATES] = Layout(JointState, js, js_fields,
                                             _by_name(cv.JOINT_NAMES, js_picks))
    od = Odometry()
    od.header.frame_id = cv.FRAME_ODOM
    od.child_frame_id = cv.FRAME_BASE
    _LAYOUTS[cv.TOPIC_ODOM] = Layout(Odometry, od, stamp + [
        ("pose.pose.position.x", "d"), ("pose.pose.position.z", "d"),
        ("pose.pose.orientation.y", "d"), ("pose.pose.orientation.w", "d"),
        ("twist.twist.linear.x", "d"), ("twist.twist.linear.z", "d"),
        ("twist.twist.angular.y", "d")])
    _LAYOUTS[cv.TOPIC_CONTACT] = Layout(UInt8, UInt8(), [("data", "B")])
    _LAYOUTS[cv.TOPIC_CONTROLLER_PHASE] = _LAYOUTS[cv.TOPIC_CONTACT]
    foot = PointStamped()
    foot.header.frame_id = cv.FRAME_ODOM
    _LAYOUTS[cv.TOPIC_FOOT] = Layout(PointStamped, foot,
                                     stamp + [("point.x", "d"), ("point.z", "d")])
    wr = WrenchStamped()
    wr.header.frame_id = cv.FRAME_ODOM
    _LAYOUTS[cv.TOPIC_FOOT_WRENCH] = Layout(WrenchStamped, wr, stamp + [
        ("wrench.force.x", "d"), ("wrench.force.z", "d")])
    _LAYOUTS[cv.TOPIC_CLOCK] = Layout(Clock, Clock(), [("clock.sec", "i"),
                                                        ("clock.nanosec", "I")])
    cmd = JointState(name=[cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR], position=[0.0, 0.0],
                     effort=[0.0, 0.0])
    _LAYOUTS[cv.TOPIC_COMMAND] = Layout(
        JointState, cmd, stamp + [("position[1]", "d"), ("effort[0]", "d")],
        _by_name((), [("position", cv.JOINT_LEG_ACTUATOR), ("effort", cv.JOINT_HIP)]))
    return _LAYOUTS
