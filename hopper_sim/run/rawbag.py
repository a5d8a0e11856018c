"""rosbag2 storage read into numpy: raw CDR bytes of every message, located, not parsed.

Why not ``rosbags.rosbag2.Reader``: it needs ``metadata.yaml`` (a killed
``ros2 bag record`` may leave none) and its MCAP reader needs the footer (it reads
the last 37 bytes first and refuses a file without them); its lower-level
``McapReader`` has the same check in ``open()``.  It also yields one message at a
time, in Python (slow for the ~560k messages of an 80 s run).  Here:

* MCAP (spec: https://mcap.dev/spec): the ``mcap`` package's stream reader walks
  the records in file order (it needs no footer; a record the file ends inside
  stops it).  Each chunk's message offsets come from the message-index records
  that follow it (checked against the chunk's bytes, vectorised; the reader is
  told to keep an index as one array, see :class:`_Records`); only the gaps
  between indexed messages (schema and channel records) and chunks without an
  index are walked record by record here.  A file that ends early is read up to
  the last complete record, including the complete records of a partial
  uncompressed chunk.  lz4 / zstd chunks are decompressed with rosbags' own
  ``decompress`` (run/rosbags_compat.py).  (The walk by the hand-written
  walker it replaced took 0.10 s for an 80 s run's 560k messages, this one
  0.11 s; the fields are then gathered from the chunks with numpy either way.)
* sqlite3: the ``topics`` and ``messages`` tables of rosbag2's schema, read-only.

``metadata.yaml`` is used only for what rosbag2 puts there (file list, storage
id, compression mode, message count) and is optional.
"""
from __future__ import annotations

import io
import mmap
import sqlite3
import struct
import sys
import tempfile
from collections import defaultdict
from collections.abc import Container, Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, DataEnd, Footer, Message
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader

from hopper_sim.run import rosbags_compat
from hopper_sim.run.errors import BagError, BagNotFoundError, EmptyBagError

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
_U8 = np.dtype("<u8")
_U2 = np.dtype("<u2")
_u16 = struct.Struct("<H").unpack_from
_u32 = struct.Struct("<I").unpack_from
_u64 = struct.Struct("<Q").unpack_from


@dataclass
class Segment:
    """Messages whose CDR bytes are ``buf[starts[i]:starts[i] + sizes[i]]``."""

    buf: np.ndarray          #: uint8
    starts: np.ndarray       #: int64
    sizes: np.ndarray        #: int64
    log_ns: np.ndarray       #: int64 log (receive) time of each message


@dataclass
class RawTopic:
    topic: str
    msgtype: str
    encoding: str
    segments: list[Segment] = field(default_factory=list)

    @property
    def count(self) -> int:
        return sum(len(s.starts) for s in self.segments)


@dataclass
class RawBag:
    """What a bag holds, per (topic, type); ``complete`` is False for a truncated bag."""

    path: Path
    storage: str                           #: "mcap" or "sqlite3"
    files: list[Path]
    topics: list[RawTopic]
    complete: bool = True
    notes: list[str] = field(default_factory=list)   #: why it is incomplete
    bytes_read: int = 0                    #: bytes of the storage files that could be used
    bytes_total: int = 0
    metadata_count: int | None = None      #: message count metadata.yaml promises
    declared: dict[str, set[str]] = field(default_factory=dict)  #: every topic -> its types
    total_messages: int = 0                #: messages on all topics, read or not
    has_metadata: bool = False
    compression: str = ""                  #: rosbag2 compression mode ("", file, message)
    custom_data: dict[str, str] = field(default_factory=dict)  #: metadata.yaml's custom_data
    ros_distro: str = ""                   #: metadata.yaml's ros_distro ("rosbags": rosbags wrote it)

    @property
    def written_by_rosbags(self) -> bool:
        """Whether rosbags wrote the metadata (ours; ``ros2 bag record`` names a distro)."""
        return self.has_metadata and self.ros_distro == "rosbags"

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    def by_topic(self, topic: str) -> list[RawTopic]:
        return [t for t in self.topics if t.topic == topic]

    @property
    def topic_names(self) -> list[str]:
        return sorted({t.topic for t in self.topics})


# ----------------------------------------------------------------------- opening
def read_bag(path: str | Path, topics: Iterable[str] | Container[str] | None = None) -> RawBag:
    """Locate every message of ``topics`` (None: all) in a rosbag2 directory or file."""
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f"{p}: no such bag (directory, .mcap or .db3 file)")
    # a Container (a set, or a filter with __contains__) as is: e.g. the loader's, which
    # takes /odom and /ns/odom alike
    wanted = None if topics is None else topics if isinstance(topics, Container) \
        else set(topics)
    meta: dict[str, Any] | None = None
    notes: list[str] = []
    if p.is_dir():
        meta, files, storage, note = _directory(p)
        if note:
            notes.append(note)
    else:
        files, storage = [p], _sniff(p)
    compression = str((meta or {}).get("compression_mode") or "").lower()
    compression = "" if compression == "none" else compression
    bag = RawBag(p, storage, files, [], has_metadata=meta is not None, compression=compression)
    if meta is not None and isinstance(meta.get("message_count"), int):
        bag.metadata_count = meta["message_count"]
    if meta is not None and isinstance(meta.get("custom_data"), dict):
        bag.custom_data = {str(k): str(v) for k, v in meta["custom_data"].items()}
    if meta is not None:
        bag.ros_distro = str(meta.get("ros_distro") or "")
    merged: dict[tuple[str, str], RawTopic] = {}
    for f in files:
        if compression == "file":
            part = _read_compressed_file(f, storage, wanted)
        elif storage == "mcap":
            part = read_mcap(f, wanted)
        else:
            part = read_sqlite(f, wanted)
        bag.complete &= part.complete
        bag.notes += part.notes
        bag.bytes_read += part.bytes_read
        bag.bytes_total += part.bytes_total
        bag.total_messages += part.total_messages
        for name, types in part.declared.items():
            bag.declared.setdefault(name, set()).update(types)
        for t in part.topics:
            merged.setdefault((t.topic, t.msgtype), RawTopic(t.topic, t.msgtype, t.encoding)
                              ).segments.extend(t.segments)
    bag.topics = list(merged.values())
    if compression == "message":
        for t in bag.topics:
            t.segments = [_decompress_messages(s) for s in t.segments]
    bag.notes = notes + bag.notes
    return bag


def _sniff(f: Path) -> str:
    if f.suffix == ".mcap":
        return "mcap"
    if f.suffix == ".db3":
        return "sqlite3"
    with f.open("rb") as fh:
        head = fh.read(16)
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite3"
    if not head:
        raise EmptyBagError(f"{f}: file is empty")
    raise BagError(f"{f}: neither an MCAP nor a sqlite3 rosbag2 file")


def _directory(d: Path) -> tuple[dict | None, list[Path], str, str]:
    """(metadata or None, storage files, storage id, note) of a bag directory."""
    meta = None
    note = ""
    mpath = d / "metadata.yaml"
    if mpath.exists():
        try:
            doc = yaml.safe_load(mpath.read_text())
            meta = doc["rosbag2_bagfile_information"]
            if not isinstance(meta, dict):
                raise TypeError("not a mapping")
        except Exception as exc:
            note = f"metadata.yaml unreadable ({exc}); storage files scanned instead"
            meta = None
    if meta is not None:
        storage = str(meta.get("storage_identifier") or "")
        names = [PurePath(str(x)).name for x in meta.get("relative_file_paths") or []]
        files = [d / n for n in names if (d / n).exists()]
        missing = [n for n in names if not (d / n).exists()]
        if missing:
            note = f"storage files named in metadata.yaml are missing: {missing}"
        if storage not in ("mcap", "sqlite3"):
            raise BagError(f"{d}: storage {storage!r} not supported (mcap, sqlite3)")
        if files:
            return meta, files, storage, note
    files = sorted(d.glob("*.mcap")) or sorted(d.glob("*.db3"))
    if not files:
        zfiles = sorted(d.glob("*.mcap.zstd")) or sorted(d.glob("*.db3.zstd"))
        if zfiles:
            meta = {"compression_mode": "file", **(meta or {})}
            storage = "mcap" if zfiles[0].name.endswith(".mcap.zstd") else "sqlite3"
            return meta, zfiles, storage, note
        raise BagNotFoundError(f"{d}: no .mcap or .db3 storage file in the bag directory")
    storage = "mcap" if files[0].suffix == ".mcap" else "sqlite3"
    return meta, files, storage, note


def _read_compressed_file(f: Path, storage: str, wanted: set[str] | None) -> RawBag:
    data = zstd.decompress(f.read_bytes())
    if storage == "mcap":
        return read_mcap(f, wanted, data=np.frombuffer(data, np.uint8))
    with tempfile.TemporaryDirectory() as tmp:
        plain = Path(tmp) / f.stem
        plain.write_bytes(data)
        return read_sqlite(plain, wanted)


def _decompress_messages(seg: Segment) -> Segment:
    parts = [zstd.decompress(bytes(seg.buf[a:a + n])) for a, n in zip(seg.starts, seg.sizes)]
    sizes = np.fromiter(map(len, parts), np.int64, len(parts))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    return Segment(np.frombuffer(b"".join(parts), np.uint8), starts, sizes, seg.log_ns)


# -------------------------------------------------------------------------- MCAP
class _Mcap:
    """State of one MCAP scan."""

    def __init__(self, buf: np.ndarray) -> None:
        self.buf = buf
        self.mv = memoryview(buf)
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int, str]] = {}   # id -> topic, schema id, encoding
        # per buffer (id) and channel: lists of (starts, sizes, log) arrays
        self.parts: dict[int, dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]] = \
            defaultdict(lambda: defaultdict(list))
        self.buffers: dict[int, np.ndarray] = {id(buf): buf}

    # -- records --------------------------------------------------------------
    def schema(self, mv: memoryview, p: int) -> None:
        sid = _u16(mv, p)[0]
        name, _ = _string(mv, p + 2)
        self.schemas[sid] = name

    def channel(self, mv: memoryview, p: int) -> None:
        cid, sid = _u16(mv, p)[0], _u16(mv, p + 2)[0]
        topic, q = _string(mv, p + 4)
        enc, _ = _string(mv, q)
        self.channels[cid] = (topic, sid, enc)

    def walk(self, buf: np.ndarray, base: int, lo: int, hi: int) -> int:
        """Walk records in ``buf[base+lo:base+hi]``; returns where the last complete one ends."""
        mv = memoryview(buf)
        cids: list[int] = []
        starts: list[int] = []
        sizes: list[int] = []
        logs: list[int] = []
        pos = lo
        while pos + 9 <= hi:
            op = buf[base + pos]
            ln = _u64(mv, base + pos + 1)[0]
            body = pos + 9
            if body + ln > hi:
                break
            a = base + body
            if op == 0x05 and ln >= 22:
                cids.append(_u16(mv, a)[0])
                logs.append(_u64(mv, a + 6)[0])
                starts.append(a + 22)
                sizes.append(ln - 22)
            elif op == 0x03:
                self.schema(mv, a)
            elif op == 0x04:
                self.channel(mv, a)
            pos = body + ln
        if cids:
            c = np.array(cids)
            s = np.array(starts, np.int64)
            z = np.array(sizes, np.int64)
            g = np.array(logs, np.int64)
            self.add(buf, c, s, z, g)
        return pos

    def add(self, buf: np.ndarray, cids: np.ndarray, starts: np.ndarray, sizes: np.ndarray,
            logs: np.ndarray) -> None:
        self.buffers[id(buf)] = buf
        for cid in np.unique(cids):
            m = cids == cid
            self.parts[id(buf)][int(cid)].append((starts[m], sizes[m], logs[m]))

    def chunk(self, records: np.ndarray, base: int, rlen: int,
              index: dict[int, np.ndarray]) -> None:
        """Messages of one complete chunk, from its message index where that checks out."""
        if index:
            offs = np.concatenate(list(index.values())).astype(np.int64)
            cids = np.concatenate([np.full(len(v), k) for k, v in index.items()])
            ok = offs.size > 0 and bool(((offs >= 0) & (offs + 31 <= rlen)).all())
            if ok:
                a = base + offs
                ln = _gather(records, a + 1, _U8).astype(np.int64)
                ok = bool((records[a] == 0x05).all()
                          and (_gather(records, a + 9, _U2) == cids).all()
                          and (ln >= 22).all() and (offs + 9 + ln <= rlen).all())
            if ok:
                order = np.argsort(offs, kind="stable")
                o, e = offs[order], (offs + 9 + ln)[order]
                if (o[1:] < e[:-1]).any():
                    ok = False
            if ok:
                self.add(records, cids, a + 31, ln - 22, _gather(records, a + 15, _U8).astype(
                    np.int64))
                gaps = np.flatnonzero(o[1:] != e[:-1])
                for lo, hi in [(0, int(o[0]))] + [(int(e[i]), int(o[i + 1])) for i in gaps] + [
                        (int(e[-1]), rlen)]:
                    if hi > lo:
                        self.walk(records, base, lo, hi)
                return
        self.walk(records, base, 0, rlen)

    def declared(self) -> dict[str, set[str]]:
        out: dict[str, set[str]] = {}
        for topic, sid, _ in self.channels.values():
            out.setdefault(topic, set()).add(self.schemas.get(sid, ""))
        return out

    def total(self) -> int:
        return sum(len(a[0]) for pc in self.parts.values() for arrs in pc.values() for a in arrs)

    def result(self, path: Path, wanted: set[str] | None) -> list[RawTopic]:
        out: dict[tuple[str, str], RawTopic] = {}
        for bid, per_channel in self.parts.items():
            buf = self.buffers[bid]
            for cid, arrs in per_channel.items():
                if cid not in self.channels:
                    continue  # a message of an undeclared channel: unreadable
                topic, sid, enc = self.channels[cid]
                if wanted is not None and topic not in wanted:
                    continue
                msgtype = self.schemas.get(sid, "")
                rt = out.setdefault((topic, msgtype), RawTopic(topic, msgtype, enc))
                rt.segments.append(Segment(buf, *(np.concatenate(x) for x in zip(*arrs))))
        for topic, sid, enc in self.channels.values():
            if wanted is None or topic in wanted:
                out.setdefault((topic, self.schemas.get(sid, "")),
                               RawTopic(topic, self.schemas.get(sid, ""), enc))
        return list(out.values())


def _map(path: Path) -> np.ndarray:
    """The file as a read-only uint8 array (memory-mapped: no copy, pages read on use)."""
    with path.open("rb") as fh:
        if fh.seek(0, 2) == 0:
            raise EmptyBagError(f"{path}: file is empty")
        return np.frombuffer(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ), np.uint8)


def _string(mv: memoryview, p: int) -> tuple[str, int]:
    n = _u32(mv, p)[0]
    return bytes(mv[p + 4:p + 4 + n]).decode("utf-8", "replace"), p + 4 + n


def _gather(buf: np.ndarray, pos: np.ndarray, dt: np.dtype) -> np.ndarray:
    return buf[pos[:, None] + np.arange(dt.itemsize)].view(dt).reshape(-1)


class _Cut(Exception):
    """The file ends inside the record that starts at ``start``."""

    def __init__(self, start: int, opcode: int) -> None:
        super().__init__(start, opcode)
        self.start, self.opcode = start, opcode


@dataclass
class _Index:
    """A message index record, its offsets as one array (mcap's own parse makes a tuple
    per message, ~1 us each: most of an 80 s run's scan)."""

    channel_id: int
    offsets: np.ndarray


class _Records(StreamReader):
    """mcap's stream reader over one file: records in order, chunks as they are (not
    broken up: their messages are located from the message indexes, vectorised), and
    the byte span of each record (to recover what precedes a cut).

    It overrides the reader's ``_read_record`` (mcap 1.x; test_analysis and
    test_bagrepair read whole and cut files through it) for the record spans and
    the message indexes.
    """

    def __init__(self, stream: Any, size: int) -> None:
        super().__init__(stream, emit_chunks=True, record_size_limit=None)
        self.size = size
        self.start = 8     #: where the record being read starts
        self.end = 8       #: where the last complete record ends

    def _read_record(self, opcode: int, length: int) -> Any:
        self.start = self._stream.count - 9
        if self.start + 9 + length > self.size:
            raise _Cut(self.start, opcode)
        if opcode == Opcode.MESSAGE_INDEX:
            body = self._stream.read(length)
            cid, k = _u16(body, 0)[0], _u32(body, 2)[0]
            rec: Any = _Index(cid, np.frombuffer(body, _U8, count=2 * (k // 16), offset=6
                                                 ).reshape(-1, 2)[:, 1])
        else:
            rec = super()._read_record(opcode, length)
        self.end = self.start + 9 + length
        return rec


def read_mcap(path: Path, wanted: set[str] | None = None,
              data: np.ndarray | None = None) -> RawBag:
    """Scan one MCAP file; a file cut short is read up to its last complete record."""
    buf = _map(path) if data is None else data
    n = len(buf)
    bag = RawBag(path, "mcap", [path], [], bytes_total=n)
    if n < 8 or bytes(buf[:8]) != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file (bad magic)")
    sc = _Mcap(buf)
    pending: tuple[np.ndarray, int, int] | None = None
    index: dict[int, np.ndarray] = {}
    loose: list[tuple[int, int, bytes]] = []     # messages outside chunks
    data_end = footer = False
    cut = ""
    with (path.open("rb") if data is None else io.BytesIO(memoryview(buf))) as fh:
        reader = _Records(fh, n)
        try:
            for rec in reader.records:
                if not isinstance(rec, _Index) and pending is not None:
                    sc.chunk(*pending, index)
                    pending, index = None, {}
                if isinstance(rec, Chunk):
                    if data_end:
                        continue
                    if rec.compression:
                        try:
                            raw = rosbags_compat.decompress(rec.data, rec.compression,
                                                            rec.uncompressed_size,
                                                            rec.uncompressed_crc)
                        except Exception as exc:
                            cut = f"chunk at byte {reader.start} does not decompress ({exc})"
                            break
                    else:
                        raw = rec.data
                    records = np.frombuffer(raw, np.uint8)
                    pending = (records, 0, len(records))
                elif isinstance(rec, _Index):
                    if pending is not None:
                        index[rec.channel_id] = rec.offsets
                elif isinstance(rec, McapSchema):
                    sc.schemas[rec.id] = rec.name
                elif isinstance(rec, McapChannel):
                    sc.channels[rec.id] = (rec.topic, rec.schema_id, rec.message_encoding)
                elif isinstance(rec, Message) and not data_end:
                    loose.append((rec.channel_id, rec.log_time, rec.data))
                elif isinstance(rec, DataEnd):
                    data_end = True
                elif isinstance(rec, Footer):
                    footer = True
                    break
        except _Cut as exc:
            cut = f"file ends at byte {n} inside a record (op 0x{exc.opcode:02x}) that " \
                f"starts at {exc.start}"
            if exc.opcode == Opcode.CHUNK and not data_end:
                reader.end = _partial_chunk(sc, buf, exc.start + 9, n) or reader.end
        except (EndOfFile, struct.error):
            if not footer:
                cut = f"file ends at byte {n} inside a record header" if reader.end != n \
                    else f"file ends at byte {n} without the MCAP footer"
    if pending is not None:
        sc.chunk(*pending, index)
    if loose:
        sizes = np.array([len(d) for _, _, d in loose], np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        sc.add(np.frombuffer(b"".join(d for _, _, d in loose), np.uint8),
               np.array([c for c, _, _ in loose]), starts, sizes,
               np.array([t for _, t, _ in loose], np.int64))
    pos = reader.end
    bag.topics = sc.result(path, wanted)
    bag.declared = sc.declared()
    bag.total_messages = sc.total()
    bag.bytes_read = pos if cut else n
    bag.complete = not cut or data_end
    if cut and not data_end:
        bag.notes.append(cut)
    return bag


def _chunk_header(mv: memoryview, body: int) -> tuple[int, str, int]:
    """(offset of records_length, compression, offset of the records) of a chunk record."""
    comp, q = _string(mv, body + 28)
    return q, comp, q + 8


def _partial_chunk(sc: _Mcap, buf: np.ndarray, body: int, n: int) -> int:
    """Recover the complete records of a chunk cut short (uncompressed only)."""
    if body + 32 > n:
        return 0
    mv = sc.mv
    clen = _u32(mv, body + 28)[0]
    if body + 32 + clen + 8 > n:
        return 0
    rlen_at, comp, rstart = _chunk_header(mv, body)
    if comp:
        return 0
    rlen = _u64(mv, rlen_at)[0]
    stop = sc.walk(buf, rstart, 0, min(rlen, n - rstart))
    return rstart + stop


# ------------------------------------------------------------------------ sqlite3
def read_sqlite(path: Path, wanted: set[str] | None = None) -> RawBag:
    """Messages of a rosbag2 sqlite3 file, per topic, read-only."""
    size = path.stat().st_size
    bag = RawBag(path, "sqlite3", [path], [], bytes_total=size, bytes_read=size)
    if size == 0:
        raise EmptyBagError(f"{path}: file is empty")
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise BagError(f"{path}: cannot open sqlite3 bag: {exc}") from exc
    try:
        try:
            rows = con.execute("SELECT id, name, type, serialization_format FROM topics"
                               ).fetchall()
        except sqlite3.DatabaseError as exc:
            raise BagError(f"{path}: not a rosbag2 sqlite3 file ({exc})") from exc
        for _, name, typ, _ in rows:
            bag.declared.setdefault(name, set()).add(typ)
        try:
            bag.total_messages = con.execute("SELECT count(*) FROM messages").fetchone()[0]
        except sqlite3.DatabaseError:
            bag.total_messages = -1
        for tid, name, typ, fmt in rows:
            if wanted is not None and name not in wanted:
                continue
            rt = RawTopic(name, typ, fmt or "cdr")
            try:
                msgs = con.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? "
                                   "ORDER BY timestamp, id", (tid,)).fetchall()
            except sqlite3.DatabaseError as exc:
                msgs = _salvage(con, tid)
                bag.complete = False
                bag.notes.append(f"{name}: database damaged ({exc}); {len(msgs)} rows salvaged")
            if msgs:
                stamps, blobs = zip(*msgs)
                sizes = np.fromiter(map(len, blobs), np.int64, len(blobs))
                starts = np.zeros(len(blobs), np.int64)
                np.cumsum(sizes[:-1], out=starts[1:])
                rt.segments.append(Segment(np.frombuffer(b"".join(blobs), np.uint8), starts,
                                           sizes, np.array(stamps, np.int64)))
            bag.topics.append(rt)
    finally:
        con.close()
    return bag


def _salvage(con: sqlite3.Connection, tid: int) -> list[tuple[int, bytes]]:
    out: list[tuple[int, bytes]] = []
    try:
        for row in con.execute("SELECT timestamp, data FROM messages WHERE topic_id = ?", (tid,)):
            out.append(row)
    except sqlite3.DatabaseError:
        pass
    out.sort(key=lambda r: r[0])
    return out

