"""The rosbags internals hopper_sim relies on (run/rosbags_compat.py), each checked directly:
a rosbags release that changes one fails here, not deep in a recorder or a reader."""
from __future__ import annotations

import shutil
import sys
import zlib
from types import SimpleNamespace

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from hopper_sim.model import conventions as cv
from hopper_sim.run import rosbags_compat as rc
from hopper_sim.run import wire
from hopper_sim.run.rawbag import read_bag

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

MS = 1_000_000


def test_field_definitions_walk_in_serialization_order():
    fields = list(rc.fields_of(wire.TYPESTORE, "sensor_msgs/msg/JointState"))
    assert [name for name, _, _ in fields] == ["header", "name", "position", "velocity",
                                              "effort"]
    (_, k_header, d_header), (_, k_name, d_name), (_, k_pos, d_pos) = fields[:3]
    assert k_header == rc.NAME and d_header == "std_msgs/msg/Header"
    assert k_name == rc.SEQUENCE and d_name[0] == (rc.BASE, ("string", 0))
    assert k_pos == rc.SEQUENCE and d_pos[0] == (rc.BASE, ("float64", 0))
    (_, k_cov, d_cov), = [f for f in rc.fields_of(wire.TYPESTORE,
                                                   "geometry_msgs/msg/PoseWithCovariance")
                          if f[0] == "covariance"]
    assert k_cov == rc.ARRAY and d_cov == ((rc.BASE, ("float64", 0)), 36)


def test_decompress_gives_the_chunk_records_back():
    records = bytes(np.random.default_rng(0).integers(0, 8, 5000, dtype=np.uint8))
    packed = zstd.compress(records)
    assert rc.decompress(packed, "zstd", len(records), zlib.crc32(records)) == records
    assert rc.decompress(packed, "zstd", len(records), 0) == records     # CRC 0: unchecked


def _js(k: int) -> bytes:
    return wire.JOINT_STATES.pack([0, k * MS] + [0.5] * 8)


def _count(path) -> int:
    got = read_bag(path)
    return sum(t.count for t in got.topics if t.topic == cv.TOPIC_JOINT_STATES)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_flush_makes_the_messages_readable_in_the_cut_file(tmp_path, storage):
    """What a killed recorder leaves (the storage file as it is, writer still open) holds
    every message written before the flush."""
    bag = tmp_path / "bag"
    writer = Writer(bag, version=Writer.VERSION_LATEST,
                    storage_plugin=StoragePlugin.MCAP if storage == "mcap"
                    else StoragePlugin.SQLITE3)
    writer.open()
    conn = writer.add_connection(cv.TOPIC_JOINT_STATES, wire.JOINT_STATES.msgtype,
                                 typestore=wire.TYPESTORE)
    flusher = rc.flusher(writer)
    assert flusher is not None
    assert not flusher.flush()                                   # nothing written yet
    try:
        for batch in range(3):
            for k in range(100 * batch, 100 * batch + 100):
                writer.write(conn, k * MS, _js(k))
            assert flusher.flush()
            assert not flusher.flush()                           # nothing new
            cut = tmp_path / f"cut{batch}"
            cut.mkdir()
            for f in bag.iterdir():                              # the files as a kill leaves them
                shutil.copy(f, cut / f.name)
            assert not (cut / "metadata.yaml").exists()
            assert _count(cut) == 100 * batch + 100
    finally:
        flusher.before_close()
        writer.close()
    # closed as rosbags closes it: one storage file (no -wal/-shm left) and metadata.yaml
    assert sorted(p.suffix for p in bag.iterdir()) == \
        sorted([".yaml", ".mcap" if storage == "mcap" else ".db3"])
    with Reader(bag) as reader:
        assert reader.message_count == 300


def test_a_storage_without_the_internals_has_no_flusher(tmp_path):
    assert rc.flusher(SimpleNamespace(storage=SimpleNamespace(path=tmp_path))) is None


def _bag_of(path, write_of, messages, flush_every: int = 0):
    """A bag at ``path`` of ``messages`` [(topic, type, ns, bytes)] written by
    ``write_of(writer)``; flushed (rosbags_compat.flusher) every ``flush_every`` messages."""
    w = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    w.open()
    write = write_of(w)
    flush = rc.flusher(w) if flush_every else None
    conns = {}
    for i, (topic, msgtype, ns, data) in enumerate(messages):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, msgtype, typestore=wire.TYPESTORE)
        write(conns[topic], ns, data)
        if flush is not None and i % flush_every == flush_every - 1:
            flush.flush()
    if flush is not None:
        flush.before_close()
    w.close()
    return (path / f"{path.name}.mcap").read_bytes(), (path / "metadata.yaml").read_text()


@pytest.mark.parametrize("flush_every", [0, 97])
def test_fast_write_gives_the_bag_writer_write_gives_byte_for_byte(tmp_path, flush_every):
    """Out-of-order stamps (time ranges), three channels, > 1 MiB (rosbags closes a
    chunk on its own past that) and periodic flushes (the recorder's) included."""
    rng = np.random.default_rng(3)
    msgs = []
    for k in range(6000):
        ns = int(k * MS + rng.integers(-3, 4) * MS)    # a few out of order
        msgs.append((cv.resolve(cv.TOPIC_JOINT_STATES), wire.JOINT_STATES.msgtype, ns,
                     wire.JOINT_STATES.pack([ns // 10**9, ns % 10**9] + [k * 1e-3] * 8)))
        if k % 3 == 0:
            msgs.append(("/blob", "std_msgs/msg/String", ns, bytes(rng.integers(
                0, 256, int(rng.integers(8, 400)), dtype=np.uint8))))
        if k % 7 == 0:
            msgs.append((cv.resolve(cv.TOPIC_CONTROLLER_PHASE), "std_msgs/msg/UInt8", ns,
                         wire.phase_payload(k % 4)))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    slow = _bag_of(tmp_path / "a" / "bag", lambda w: w.write, msgs, flush_every)
    fast = _bag_of(tmp_path / "b" / "bag", rc.fast_write, msgs, flush_every)
    assert len(slow[0]) > 2 ** 20
    assert fast[0] == slow[0]
    assert fast[1] == slow[1]


def test_fast_write_falls_back_to_the_public_write_for_other_storages(tmp_path):
    w = Writer(tmp_path / "bag", version=Writer.VERSION_LATEST,
               storage_plugin=StoragePlugin.SQLITE3)
    w.open()
    try:
        assert rc.fast_write(w) == w.write
    finally:
        w.close()
