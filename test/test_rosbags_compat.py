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
