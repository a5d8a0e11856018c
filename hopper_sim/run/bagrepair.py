"""``hopper bag-repair BAG``: rebuild a readable rosbag2 from what a killed recorder left.

A recorder killed with SIGKILL leaves an MCAP file without its summary, footer
and end magic, and no ``metadata.yaml`` (rosbag2 writes it on close), so
``rosbags``' Reader refuses it.  We recover every complete record with the
analysis package's tolerant reader and write them, in log-time order, into a
fresh bag through ``rosbags``' Writer, which produces the indexes and the
metadata.  The damaged original is kept beside it (``BAG.broken``), never deleted.
"""
from __future__ import annotations

import heapq
import shutil
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from hopper_sim.model import conventions as cv
from hopper_sim.run.errors import BagError
from hopper_sim.run.rawbag import read_bag
from hopper_sim.run.wire import TYPESTORE, bag_format


@dataclass(frozen=True)
class RepairReport:
    path: Path
    backup: Path | None
    messages: int
    topics: dict[str, int]
    skipped_topics: dict[str, str]
    complete_before: bool
    notes: list[str]

    def summary(self) -> str:
        lines = [f"{self.path}: wrote {self.messages} messages on {len(self.topics)} topics"
                 + (f" (damaged original kept as {self.backup})" if self.backup else "")]
        for topic, n in sorted(self.topics.items()):
            lines.append(f"  {topic}: {n}")
        for topic, why in sorted(self.skipped_topics.items()):
            lines.append(f"  skipped {topic}: {why}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _messages(raw_topic, conn):
    """(log_ns, index, bytes, connection) of one topic in recorded order."""
    i = 0
    for seg in raw_topic.segments:
        buf = seg.buf
        for start, size, log in zip(seg.starts.tolist(), seg.sizes.tolist(),
                                    seg.log_ns.tolist()):
            yield log, i, bytes(buf[start:start + size]), conn
            i += 1


def repair(bag: str | Path, out: str | Path | None = None,
           storage: str = "mcap") -> RepairReport:
    """Rebuild ``bag``; in place (original moved to ``BAG.broken``) unless ``out`` is given."""
    src = Path(bag)
    raw = read_bag(src)  # BagError for what cannot be read at all
    if not raw.topics:
        raise BagError(f"{src}: no complete message on disk, nothing to rebuild")
    in_place = out is None
    dst = src.with_name(src.name + ".repair-tmp") if in_place else Path(out)
    if dst.exists():
        raise BagError(f"{dst}: already exists")
    known = set(TYPESTORE.fielddefs)
    skipped: dict[str, str] = {}
    counts: dict[str, int] = {}
    writer = Writer(dst, version=Writer.VERSION_LATEST,
                    storage_plugin=StoragePlugin.MCAP if storage == "mcap"
                    else StoragePlugin.SQLITE3)
    writer.open()
    # the format as read (a killed recorder's bag has no metadata: the current one),
    # named explicitly: the rebuilt metadata is rosbags', which alone would say format 1
    try:
        fmt = bag_format(raw.custom_data, raw.written_by_rosbags)
    except ValueError as exc:
        writer.close()
        shutil.rmtree(dst, ignore_errors=True)
        raise BagError(f"{src}: {exc}") from exc
    for key, value in raw.custom_data.items():
        writer.set_custom_data(key, value)
    writer.set_custom_data(cv.BAG_FORMAT_KEY, str(fmt))
    try:
        streams = []
        for rt in raw.topics:
            if rt.msgtype not in known:
                skipped[rt.topic] = f"type {rt.msgtype} unknown to the ROS 2 Jazzy typestore"
                continue
            conn = writer.add_connection(rt.topic, rt.msgtype, typestore=TYPESTORE)
            counts[rt.topic] = counts.get(rt.topic, 0) + rt.count
            streams.append(_messages(rt, conn))
        n = 0
        for log, _, data, conn in heapq.merge(*streams, key=lambda m: (m[0], m[1])):
            writer.write(conn, log, data)
            n += 1
    except BaseException:
        writer.close()
        shutil.rmtree(dst, ignore_errors=True)
        raise
    writer.close()
    backup = None
    if in_place:
        backup = src.with_name(src.name + ".broken")
        k = 1
        while backup.exists():
            backup = src.with_name(f"{src.name}.broken{k}")
            k += 1
        src.rename(backup)
        dst.rename(src)
        dst = src
    return RepairReport(dst, backup, n, counts, skipped, raw.complete, list(raw.notes))
