"""Every use of rosbags beyond its public API, in one place.

Written against rosbags 0.11.9 (setup.py pins ``rosbags~=0.11.9``).  What is used
and why:

* the message definitions of a typestore (``typestore.fielddefs`` and the
  ``Nodetype`` tags of ``rosbags.typesys.base``): the wire codec walks them to
  find where each field of a fixed-layout message lies (hopper_sim.run.wire);
* the MCAP writer's pending chunk (``storage.chunk``, ``storage.close_chunk()``,
  ``storage.bio``) and the sqlite3 writer's connection (``storage.conn``): the
  recorder flushes them periodically so that a killed recorder leaves a bag
  that can be repaired (rosbags writes the chunk / commits only at close);
* the MCAP writer's per-message bookkeeping (its pending chunk, time range and
  channel counts, and the Writer's counts and time range): :func:`fast_write`
  does what ``Writer.write`` does for an uncompressed MCAP bag with one struct
  pack instead of seven small writes and no search of the connection list --
  most of the recorder's time per message went there (``bench/bench_record.py``);
* ``rosbags.rosbag2.storage_mcap.decompress`` for lz4 / zstd MCAP chunks;
* ``rosbags.interfaces.Qos`` and its enums, the offered QoS profiles a connection
  records in metadata.yaml (:func:`qos_profiles`).

If a rosbags release changes one of these, this module is the one to adapt;
its tests (test/test_rosbags_compat.py) say which.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from rosbags.typesys.base import Nodetype

__all__ = ["Flusher", "decompress", "fast_write", "fields_of", "flusher", "qos_profiles",
           "NAME", "BASE", "ARRAY", "SEQUENCE"]

#: node kinds of a field definition (rosbags.typesys.base.Nodetype)
NAME, BASE, ARRAY, SEQUENCE = Nodetype.NAME, Nodetype.BASE, Nodetype.ARRAY, Nodetype.SEQUENCE


def fields_of(typestore: Any, msgtype: str) -> Iterator[tuple[str, int, Any]]:
    """(field name, node kind, detail) of each field of ``msgtype`` in serialization order.

    detail: NAME -> the nested type name; BASE -> (primitive type name, string
    bound); ARRAY -> ((kind, detail) of the element, length); SEQUENCE ->
    ((kind, detail) of the element, bound).
    """
    for name, (kind, detail) in typestore.fielddefs[msgtype][1]:
        yield name, kind, detail


#: rmw's "infinite" duration (RMW_DURATION_INFINITE), as rosbag2 writes it
_INFINITE = (9223372036, 854775807)


def qos_profiles(spec: dict[str, Any] | None) -> list[Any]:
    """The offered QoS of one publisher (a ``conventions.QOS_*`` mapping) as rosbags
    wants it for ``Writer.add_connection``; [] for None (unknown)."""
    if spec is None:
        return []
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    inf = QosTime(*_INFINITE)
    return [Qos(QosHistory.KEEP_LAST, int(spec["depth"]),
                QosReliability[spec["reliability"].upper()],
                QosDurability[spec["durability"].upper()], inf, inf, QosLiveliness.AUTOMATIC,
                inf, False)]


def decompress(data: bytes, compression: str, size: int, crc: int) -> bytes:
    """The records of an lz4 / zstd MCAP chunk (``size`` bytes, CRC32 ``crc`` or 0)."""
    from rosbags.rosbag2.storage_mcap import decompress as _decompress
    return _decompress(data, compression, size, crc)


@dataclass
class Flusher:
    """Puts what a rosbags Writer has taken on disk, the writer still open.

    ``flush()`` -> whether anything new was written; ``before_close()`` must be
    called before ``writer.close()`` (it restores what the flusher changed).
    """

    flush: Callable[[], bool]
    before_close: Callable[[], None]


def flusher(writer: Any) -> Flusher | None:
    """A :class:`Flusher` for an open rosbags Writer, or None if its storage has none
    of the internals used here (then the bag is written only at close)."""
    st = writer.storage
    chunk, close_chunk = getattr(st, "chunk", None), getattr(st, "close_chunk", None)
    bio_flush = getattr(getattr(st, "bio", None), "flush", None)
    if callable(close_chunk) and callable(bio_flush) and hasattr(chunk, "msgs"):
        def flush_mcap() -> bool:
            if not st.chunk.msgs:       # nothing new (schemas/channels wait for messages)
                return False
            st.close_chunk()            # chunk record and its message indexes
            st.bio.flush()
            return True
        return Flusher(flush_mcap, lambda: None)
    conn = getattr(st, "conn", None)
    if callable(getattr(conn, "commit", None)) and callable(getattr(conn, "execute", None)):
        # WAL, synchronous=NORMAL (rosbag2's "resilient" preset) while recording: a
        # commit is an append without fsync (one can stall the recorder for 100s of ms
        # on a busy disk) that a killed process cannot lose, and no hot rollback journal
        # that read-only readers refuse.  At close: rosbags' modes (a plain .db3).
        # (SQLite refuses these inside a transaction: commit first.)
        conn.commit()
        modes = [(k, conn.execute(f"PRAGMA {k}").fetchone()[0])
                 for k in ("journal_mode", "synchronous")]
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")

        def restore() -> None:
            conn.commit()
            for key, value in modes:
                conn.execute(f"PRAGMA {key}={value}")

        def flush_sqlite() -> bool:
            if not conn.in_transaction:  # rosbags' inserts open one; nothing new otherwise
                return False
            conn.commit()
            return True
        return Flusher(flush_sqlite, restore)
    return None


#: an MCAP Message record's opcode, length and fixed fields: channel id, sequence 0,
#: log time, publish time (rosbags writes the log time twice)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_CHUNK_LIMIT = 2 ** 20     #: rosbags closes a pending chunk past this many bytes


def fast_write(writer: Any) -> Callable[[Any, int, bytes], None]:
    """``write(connection, timestamp, data)`` for an open rosbags Writer: the same bag,
    byte for byte, as ``writer.write`` (test/test_rosbags_compat.py), faster; for a
    storage or compression this module does not know, ``writer.write`` itself.

    The connection must be one ``writer.add_connection`` returned (``Writer.write``
    checks that by searching its list; this does not).
    """
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter
    st = writer.storage
    if type(st) is not McapWriter or writer.compression_mode != CompressionMode.NONE or \
            not all(hasattr(writer, k) for k in ("counts", "min_timestamp", "max_timestamp")) \
            or not all(hasattr(st, k) for k in ("chunk", "close_chunk", "channel_stats",
                                                "message_start_time", "message_end_time")):
        return writer.write
    head, fixed, limit = _MESSAGE_HEAD.pack, _MESSAGE_FIXED, _CHUNK_LIMIT
    counts, stats = writer.counts, st.channel_stats

    def write(connection: Any, timestamp: int, data: bytes) -> None:
        cid = connection.id
        # Writer.write's bookkeeping, then McapWriter.write's, in their order
        counts[cid] += 1
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp
        if timestamp < st.message_start_time:
            st.message_start_time = timestamp
        if timestamp > st.message_end_time:
            st.message_end_time = timestamp
        stats[cid] += 1
        chunk = st.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(head(0x05, fixed + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > limit:
            st.close_chunk()
    return write
