"""``record`` node: every hopper topic into a rosbag2 (rosbags writer; no rosbag2 needed).

Subscribes to each topic of ``conventions.TOPIC_TYPES`` with ``raw=True``: the
CDR bytes of the hopper nodes' own messages (known length) are written as
received; others are checked with the rosbags deserializer and trimmed of the
trailing padding rclpy adds to some (an empty array, a UInt8) but rosbag
readers refuse.  Log time = the
message's header stamp (for stamped types; stamp 0, "now", counts as absent),
else the receive sim time: the stamp of the message its publisher sends just
before it -- /hopper/contact: the last /joint_states, /hopper/controller_phase:
the last /hopper/command, so both carry the stamp of their state -- or, for
the rest (/hopper/desired_height), the last /joint_states stamp (or the
node's /clock time, with use_sim_time, if that is later).

Parameters: ``bag`` (output directory, must not exist), ``storage`` (mcap |
sqlite3), ``topics`` (subset; default all).  SIGINT/SIGTERM: what is already
queued is still written (until 0.3 s pass without a message, 2 s at most),
then the bag is closed (metadata.yaml written).
"""
from __future__ import annotations

import importlib
import struct
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from hopper_sim import conventions as cv
from hopper_sim.bag import TYPESTORE
from hopper_sim.params import ParameterError

from . import common as c

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: header-less topic -> the stamped topic its publisher sends just before it
COMPANION = {cv.TOPIC_CONTACT: cv.TOPIC_JOINT_STATES,
             cv.TOPIC_CONTROLLER_PHASE: cv.TOPIC_COMMAND}
_STAMP = struct.Struct("<iI").unpack_from


def msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class RecordNode(c.HopperNode):
    batch_period = 0.01  # take what is queued every 10 ms: one wake-up per batch, not per message

    def progress(self) -> int:
        return sum(self.counts.values()) + self.unreadable

    def __init__(self):
        super().__init__("record")
        v = c.declare(self, {"bag": "", "storage": "mcap", "topics": [""]},
                      read_only=("bag", "storage", "topics"))
        if not v["bag"]:
            raise ParameterError("record: the parameter 'bag' (output directory) is required")
        if v["storage"] not in STORAGES:
            raise ParameterError(f"storage must be one of {sorted(STORAGES)}, got {v['storage']!r}")
        topics = [t for t in v["topics"] if t] or list(cv.TOPIC_TYPES)
        unknown = sorted(set(topics) - set(cv.TOPIC_TYPES))
        if unknown:
            raise ParameterError(f"unknown topics {unknown}; known: {sorted(cv.TOPIC_TYPES)}")
        self.path = Path(str(v["bag"]))
        if self.path.exists():
            raise ParameterError(f"{self.path} exists; the bag must be a new directory")
        self.writer = Writer(self.path, version=Writer.VERSION_LATEST,
                             storage_plugin=STORAGES[v["storage"]])
        self.writer.open()
        self.counts = dict.fromkeys(topics, 0)
        self.unreadable = 0
        L = c.layouts()
        self.latest = {cv.TOPIC_JOINT_STATES: 0, cv.TOPIC_COMMAND: 0}
        self.clock = self.get_clock()
        self.sim_time = self.get_parameter("use_sim_time").value
        for topic in topics:
            type_name = cv.TOPIC_TYPES[topic]
            cls = msg_class(type_name)
            conn = self.writer.add_connection(topic, type_name, typestore=TYPESTORE)
            stamped = next(iter(cls.get_fields_and_field_types())) == "header"
            known = len(L[topic].template) if topic in L else -1
            self.create_subscription(cls, topic, self._callback(topic, conn, stamped, known),
                                     c.RECORD_QOS, raw=True)
        self.get_logger().info(f"recording {len(topics)} topics to {self.path}")

    def _canonical(self, data: bytes, msgtype: str) -> bytes | None:
        for cut in (0, 4, 8):
            if cut and data[-cut:] != bytes(cut):
                return None
            try:
                TYPESTORE.deserialize_cdr(data[:len(data) - cut], msgtype)
                return data[:len(data) - cut]
            except Exception:  # noqa: BLE001 - rosbags refuses it: try without the padding
                continue
        return None

    def _callback(self, topic: str, conn, stamped: bool, known: int):
        write, counts, latest = self.writer.write, self.counts, self.latest
        track = topic in latest
        companion = COMPANION.get(topic, cv.TOPIC_JOINT_STATES)

        def cb(data: bytes) -> None:
            if len(data) != known:
                data = self._canonical(data, conn.msgtype)
                if data is None:
                    self.unreadable += 1
                    return
            ns = 0
            if stamped and data[1] == 1:  # little-endian CDR: the header stamp leads
                sec, nsec = _STAMP(data, 4)
                ns = sec * c.NS + nsec
                if track and ns > latest[topic]:
                    latest[topic] = ns
            if ns == 0:
                ns = latest[companion]
                if self.sim_time and companion == cv.TOPIC_JOINT_STATES:
                    ns = max(ns, self.clock.now().nanoseconds)
            write(conn, ns, data)
            counts[topic] += 1
        return cb

    def drain(self, executor, quiet: float = 0.3, limit: float = 2.0) -> None:
        """After the stop signal: write what is still queued (until 0.3 s pass without news)."""
        if executor is None:
            return
        start = last = c.monotonic()
        seen = sum(self.counts.values())
        while c.monotonic() - last < quiet and c.monotonic() - start < limit:
            executor.spin_once(timeout_sec=0.05)
            now_seen = sum(self.counts.values())
            if now_seen != seen:
                seen, last = now_seen, c.monotonic()

    def close(self) -> None:
        self.writer.close()
        total = sum(self.counts.values())
        self.get_logger().info(f"closed {self.path}: {total} messages ({self.unreadable} "
                               f"unreadable dropped) "
                               + ", ".join(f"{t} {n}" for t, n in self.counts.items()))


def main(argv: list[str] | None = None) -> int:
    return c.run(RecordNode, argv, __doc__)


if __name__ == "__main__":
    import sys
    sys.exit(main())
