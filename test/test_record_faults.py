"""The recorder under faults: stop signals, SIGKILL, non-finite values (real DDS, processes).

Each test runs ten recorders at once on one domain (each its own bag), so
their start-up (~1-4 s of imports and discovery on a loaded 2-core machine)
is paid once, and stops them at seeded random times while the test publishes
/joint_states at ~1 kHz with stamps 1, 2, 3 ... ms.  Recorders 3 and 7 use
sqlite3 storage, the others MCAP.
"""
from __future__ import annotations

import math
import os
import random
import signal
import struct
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import ReaderSide, domain, procs, ros_env, ros_node, spin_until  # noqa: F401

from hopper_sim.app import cli, launcher
from hopper_sim.model import conventions as cv
from hopper_sim.ros import diagnostics
from hopper_sim.run import wire
from hopper_sim.run.bag import TYPESTORE

pytestmark = pytest.mark.ros

RUNS = 10
RATE = 1000.0          #: Hz of the test's /joint_states
MS = 1_000_000
SQLITE_RUNS = (3, 7)   #: recorders with sqlite3 storage
START_TIMEOUT = 90.0   #: s for ten recorders to start and match on a busy machine


def reliable(depth: int = 2000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def joint_state(k: int):
    """The k-th published message: stamp k ms, positions k-dependent (to compare payloads)."""
    from sensor_msgs.msg import JointState
    m = JointState(name=list(cv.JOINT_NAMES), position=[k * 1e-3, -k * 1e-3, 0.5],
                   velocity=[1.0, 2.0, float(k)], effort=[0.0, 0.0, 0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * MS, 1_000_000_000)
    return m


def start_recorders(procs, recs: dict, dom: int, tmp_path: Path) -> None:
    """RUNS recorders into ``recs`` (bags tmp_path/bag{i}); the caller stops them:
    procs keys its children by command name, so it would stop only the last."""
    for i in range(RUNS):
        storage = "sqlite3" if i in SQLITE_RUNS else "mcap"
        recs[f"record{i}"] = procs("record", ["-r", f"__node:=record{i}", "-p",
                                              f"bag:={tmp_path / f'bag{i}'}", "-p",
                                              f"storage:={storage}"], dom,
                                   tmp_path / f"record{i}.log")


def wait_matched(node, ex, pubs, recs: dict, log_dir: Path) -> None:
    """Until every publisher and every recorder have matched each other (failing at once
    if one has died).

    Both sides (``ReaderSide``): the writer's is its subscription count, the reader's
    the recorder's ``publishers <topic>`` on /diagnostics.  A grace of 0.5 s for the
    reader's side was not enough on a loaded CI machine: one of ten recorders took 1 of
    the first 300 messages.
    """
    side = ReaderSide(node)
    want = {name: {p.topic_name: 1 for p in pubs} for name in recs}

    def ready():
        launcher.reap(recs)
        dead = [name for name, r in recs.items() if r.code is not None]
        assert not dead, (dead, [(log_dir / f"{d}.log").read_text() for d in dead])
        return all(p.get_subscription_count() >= len(recs) for p in pubs) and side.has(want)
    try:
        assert spin_until(ex, ready, START_TIMEOUT), (
            f"{[p.get_subscription_count() for p in pubs]} of {len(recs)} recorders matched; "
            f"not yet on the recorders' side: {side.missing(want)}")
    finally:
        side.close()


def publish_until(pub, stops: list[tuple[float, object]], tail: float) -> list[int]:
    """Publish joint_state(1), (2), ... at RATE; at each (t, stop) call stop() and note how
    many were published before it; end ``tail`` s after the last.  Returns those counts."""
    before = [0] * len(stops)
    order = sorted(range(len(stops)), key=lambda i: stops[i][0])
    start = time.monotonic()
    end = start + max(t for t, _ in stops) + tail
    k, j = 0, 0
    while True:
        now = time.monotonic()
        while j < len(order) and now - start >= stops[order[j]][0]:
            before[order[j]] = k
            stops[order[j]][1]()
            j += 1
        if now >= end:
            return before
        k += 1
        pub.publish(joint_state(k))
        delay = start + k / RATE - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def wait_exit(recs: dict, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while any(r.code is None for r in recs.values()) and time.monotonic() < deadline:
        launcher.reap(recs)
        time.sleep(0.02)


def read_all(path: Path):
    """Every message of the bag deserialized (all must be, as many as the reader counts);
    the /joint_states as [(stamp ns, log ns, position, velocity)]."""
    from rosbags.rosbag2 import Reader
    js, n = [], 0
    with Reader(path) as reader:
        count = reader.message_count
        for conn, log_ns, raw in reader.messages():
            msg = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            n += 1
            if conn.topic == cv.resolve(cv.TOPIC_JOINT_STATES):   # as the recorder stores it
                st = msg.header.stamp
                js.append((st.sec * 1_000_000_000 + st.nanosec, log_ns,
                           tuple(msg.position), tuple(msg.velocity)))
    assert n == count, (path, n, count)
    return js


def expected(k: int):
    m = joint_state(k)
    return (k * MS, k * MS, tuple(m.position), tuple(m.velocity))


def check_prefix(js, name: str) -> int:
    """The /joint_states of a bag are joint_state(1), (2), ... (N) exactly: returns N."""
    assert js, f"{name}: no /joint_states recorded"
    for k, got in enumerate(js, start=1):
        assert got == expected(k), (name, k, got)   # no gap, no duplicate, in order
    return len(js)


def recorders_with_publisher(procs, ros_node, recs: dict, dom: int, tmp_path: Path):
    """RUNS recorders and an in-test /joint_states publisher matched to all of them."""
    from sensor_msgs.msg import JointState
    start_recorders(procs, recs, dom, tmp_path)
    node, ex = ros_node(dom)
    pub = node.create_publisher(JointState, cv.TOPIC_JOINT_STATES, reliable())
    wait_matched(node, ex, [pub], recs, tmp_path)
    return pub


def stop_with(rec, sig):
    return lambda: os.killpg(rec.proc.pid, sig)


# ------------------------------------------------------------------------------ tests
def test_stop_signals_leave_complete_bags(tmp_path, procs, ros_node):
    """SIGINT/SIGTERM at random times: a proper bag holding everything published before.

    Tolerance: none.  The signal only ends the spin loop; the reliable
    subscriptions stay and the recorder takes its whole backlog and what arrives
    within 0.3 s, until nothing is queued (5 s at most), so a message in flight
    at the signal -- published, not yet delivered -- is taken then.  So each bag is joint_state(1..N)
    with N >= what was published before the signal (more: taken while draining).
    """
    dom = domain(60)
    rng = random.Random(6)
    recs = {}
    try:
        pub = recorders_with_publisher(procs, ros_node, recs, dom, tmp_path)
        sigs = [signal.SIGINT if i % 2 == 0 else signal.SIGTERM for i in range(RUNS)]
        stops = [(rng.uniform(0.3, 1.5), stop_with(recs[f"record{i}"], sigs[i]))
                 for i in range(RUNS)]
        before = publish_until(pub, stops, tail=0.3)
        wait_exit(recs, 30.0)
    finally:
        launcher.stop(recs, list(recs), sigint_wait=5.0, sigterm_wait=2.0)
    for i in range(RUNS):
        name = f"record{i} ({sigs[i].name}, {before[i]} before it)"
        log = (tmp_path / f"record{i}.log").read_text()
        assert recs[f"record{i}"].code == 0, (name, log)
        assert (tmp_path / f"bag{i}" / "metadata.yaml").exists(), name
        n = check_prefix(read_all(tmp_path / f"bag{i}"), name)
        assert n >= before[i], (name, n, log[-2000:])


def test_sigkill_loses_at_most_the_last_flush(tmp_path, procs, ros_node):
    """SIGKILL at random times: bag-repair rebuilds a bag with >= 95 % of what was published.

    What may be lost: the messages since the last flush (flush_period 0.1 s)
    plus the 10 ms batch not yet taken; killed after 3-4.5 s, that is < 5 %.
    """
    dom = domain(61)
    rng = random.Random(66)
    recs = {}
    try:
        pub = recorders_with_publisher(procs, ros_node, recs, dom, tmp_path)
        stops = [(rng.uniform(3.0, 4.5), stop_with(recs[f"record{i}"], signal.SIGKILL))
                 for i in range(RUNS)]
        before = publish_until(pub, stops, tail=0.0)
        wait_exit(recs, 10.0)
    finally:
        launcher.stop(recs, list(recs), sigint_wait=1.0, sigterm_wait=1.0)
    fractions = []
    for i in range(RUNS):
        bag = tmp_path / f"bag{i}"
        name = f"record{i} ({before[i]} published before SIGKILL)"
        assert recs[f"record{i}"].code == -signal.SIGKILL, name
        assert not (bag / "metadata.yaml").exists(), name   # it really died mid-recording
        assert cli.main(["bag-repair", str(bag)]) == 0, name
        n = check_prefix(read_all(bag), name)    # rosbags' Reader opens the repaired bag
        assert n <= before[i], name
        fractions.append(n / before[i])
        lost_ms = (before[i] - n) / RATE * 1e3
        print(f"{name}: recovered {n} ({n / before[i]:.1%}, lost {lost_ms:.0f} ms)")
    print(f"recovered fraction: min {min(fractions):.3f} mean {sum(fractions) / RUNS:.3f}")
    assert min(fractions) >= 0.95, fractions


def _float_like_nan_low_word() -> float:
    """A finite double whose low word has all float32 exponent bits set (the screen's
    false positive: must be read field by field and kept)."""
    return struct.unpack("<d", struct.pack("<II", 0x7F800000, 0x3FF00000))[0]


def test_non_finite_messages_are_dropped_and_counted(tmp_path, procs, ros_node):
    """NaN/inf in any float field (hot layout or not, any joint, Float64) never reaches the bag."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    dom = domain(62)
    bag = tmp_path / "bag"
    rec = procs("record", ["-p", f"bag:={bag}"], dom, tmp_path / "record.log")
    node, ex = ros_node(dom)
    js_pub = node.create_publisher(JointState, cv.TOPIC_JOINT_STATES, reliable(1000))
    h_pub = node.create_publisher(Float64, cv.TOPIC_DESIRED_HEIGHT, reliable(1000))
    status = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == "hopper_sim: record":
                status.update(level=st.level[0], message=st.message,
                              values={kv.key: kv.value for kv in st.values})
                status.setdefault("levels", set()).add(st.level[0])
    node.create_subscription(DiagnosticArray, cv.TOPIC_DIAGNOSTICS, on_diag, reliable(100))
    wait_matched(node, ex, [js_pub, h_pub], {"record": rec}, tmp_path)

    nan, inf = math.nan, math.inf
    layout = wire.JOINT_STATES
    good, bad = [], []

    def send_js(k: int, finite: bool, how: str, value: float) -> None:
        """Joint state k with ``value`` placed ``how``: as the hopper's packed bytes, in a
        field the fixed layout does not read, or for another joint order."""
        sec, nsec = divmod(k * MS, 1_000_000_000)
        if how == "packed":
            vals = [sec, nsec] + [0.1 * k] * 8
            vals[2 + k % 8] = value
            js_pub.publish(layout.pack(vals))
        else:
            m = joint_state(k)
            if how == "effort2":
                m.effort = [1.0, 2.0, value]
            else:   # another publisher: reversed joint order plus one more joint
                m.name = list(reversed(cv.JOINT_NAMES)) + ["extra"]
                m.position, m.velocity = [0.0, 0.0, 0.0, value], [1.0] * 4
                m.effort = [0.0] * 4
            js_pub.publish(m)
        (good if finite else bad).append(k)

    odd = _float_like_nan_low_word()
    k = 0
    heights_good, heights_bad = [], []
    for burst in range(3):
        for how in ("packed", "effort2", "foreign"):
            for value in (0.25, nan, odd, inf, -inf, -1.5):
                k += 1
                send_js(k, math.isfinite(value), how, value)
        for value in (0.3 + burst, nan, inf, odd, -inf, 0.4 + burst):
            h_pub.publish(Float64(data=value))
            (heights_good if math.isfinite(value) else heights_bad).append(value)
        spin_until(ex, lambda: False, 0.2 if burst < 2 else 0.05)
    n_bad = len(bad) + len(heights_bad)

    assert spin_until(ex, lambda: status.get("values", {}).get("dropped_nonfinite")
                      == str(n_bad), 20), status
    v = status["values"]
    assert v["dropped_nonfinite /joint_states"] == str(len(bad)), v   # the bag's name
    assert v[f"dropped_nonfinite {cv.resolve(cv.TOPIC_DESIRED_HEIGHT)}"] == \
        str(len(heights_bad)), v
    assert v["unreadable"] == "0", v
    assert diagnostics.Diagnostics.WARN in status["levels"], status  # while dropping
    os.killpg(rec.proc.pid, signal.SIGINT)
    wait_exit({"record": rec}, 20.0)
    log = (tmp_path / "record.log").read_text()
    assert rec.code == 0, log
    # logged once per burst: ours, 0.2 s apart, are one burst of record_node.LOG_QUIET
    warnings = [line for line in log.splitlines() if "WARN" in line and "non-finite" in line]
    assert 1 <= len(warnings) <= 2, log
    js = read_all(bag)
    assert [s // MS for s, *_ in js] == good
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        conns = [c for c in reader.connections
                 if c.topic == cv.resolve(cv.TOPIC_DESIRED_HEIGHT)]
        heights = [TYPESTORE.deserialize_cdr(raw, c.msgtype).data
                   for c, _, raw in reader.messages(connections=conns)]
    assert sorted(heights) == sorted(heights_good)


# ------------------------------------------------------------- the pieces, without DDS
def test_a_stalled_recorder_gets_all_its_publishers_history_still_holds(tmp_path, procs,
                                                                         ros_node):
    """A recorder stalled for less than its publisher's history loses nothing.

    The recorder is stopped (SIGSTOP) for 1.5 s while the test publishes 1 kHz
    /joint_states of 300 joints (~10 kB each, 15 MB in the stall: far beyond a
    socket's or a shared-memory segment's buffer, so they come as repairs) from a
    publisher keeping all 3000 (the sim's keep 1 s).  Tolerance: none.  Every message
    is in the bag, in order, once; the closing line counts them all.
    """
    from sensor_msgs.msg import JointState

    dom = domain(68)
    bag = tmp_path / "bag"
    log = tmp_path / "record.log"
    rec = procs("record", ["-p", f"bag:={bag}"], dom, log)
    node, ex = ros_node(dom)
    sent = 3000
    pub = node.create_publisher(JointState, cv.TOPIC_JOINT_STATES, reliable(sent))
    wait_matched(node, ex, [pub], {"record": rec}, tmp_path)
    names = [f"j{i}" for i in range(300)]

    def big(k: int):
        m = JointState(name=names, position=[k * 1e-3] * 300, velocity=[1.0] * 300,
                       effort=[0.0] * 300)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * MS, 1_000_000_000)
        return m
    start = time.monotonic()
    for k in range(1, sent + 1):
        if k == 500:
            os.killpg(rec.proc.pid, signal.SIGSTOP)
        if k == 2000:
            os.killpg(rec.proc.pid, signal.SIGCONT)
        pub.publish(big(k))
        delay = start + k / RATE - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    from rclpy.duration import Duration
    assert pub.wait_for_all_acked(Duration(seconds=30.0)), "the recorder never had them all"
    os.killpg(rec.proc.pid, signal.SIGINT)
    wait_exit({"record": rec}, 30.0)
    text = log.read_text()
    assert rec.code == 0, text
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        stamps = [TYPESTORE.deserialize_cdr(raw, c.msgtype).header.stamp
                  for c, _, raw in reader.messages()
                  if c.topic == cv.resolve(cv.TOPIC_JOINT_STATES)]
    ks = [(st.sec * 1_000_000_000 + st.nanosec) // MS for st in stamps]
    assert ks == list(range(1, sent + 1)), (len(ks), ks[:3], ks[-3:])
    assert f"{cv.resolve(cv.TOPIC_JOINT_STATES)} {sent}" in text, text[-2000:]


def test_screen_flags_exactly_the_words_with_all_exponent_bits():
    """may_hold_nonfinite == "some aligned 32-bit word has the float32 exponent bits set",
    so it cannot miss a NaN/inf float32 or float64 (CDR aligns both to 4 bytes)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from hopper_sim.ros.record_node import may_hold_nonfinite

    def reference(data: bytes) -> bool:
        padded = data + bytes(-len(data) % 4)
        return any(w & 0x7F800000 == 0x7F800000
                   for w in struct.unpack(f"<{len(padded) // 4}I", padded))

    specials = st.sampled_from([math.nan, math.inf, -math.inf, -math.nan])

    @settings(max_examples=400, deadline=None)
    @given(st.binary(max_size=300), st.integers(0, 80), specials, st.booleans())
    def check(body, slot, value, double):
        data = b"\x00\x01\x00\x00" + body                    # little-endian CDR header
        assert may_hold_nonfinite(data) == reference(data)
        off = 4 + 4 * (slot % (len(body) // 8 + 1)) * (2 if double else 1)
        buf = bytearray(data + bytes(max(0, off + 8 - len(data))))
        struct.pack_into("<d" if double else "<f", buf, off, value)
        assert may_hold_nonfinite(bytes(buf))
    check()
    assert may_hold_nonfinite(b"\x00\x00\x00\x00")          # big-endian: not screened


def test_all_finite_walks_nested_messages_and_arrays():
    from hopper_sim.ros.record_node import all_finite
    odom = TYPESTORE.types["nav_msgs/msg/Odometry"]
    msg = TYPESTORE.deserialize_cdr(wire.ODOM.template,
                                    "nav_msgs/msg/Odometry")
    assert isinstance(msg, odom) and all_finite(msg)
    cov = msg.twist.covariance.copy()      # (read-only: a view of the CDR bytes)
    cov[35] = math.inf
    msg.twist.covariance = cov
    assert not all_finite(msg)
    diag = TYPESTORE.types["diagnostic_msgs/msg/DiagnosticArray"]
    status = TYPESTORE.types["diagnostic_msgs/msg/DiagnosticStatus"]
    assert all_finite(diag(header=msg.header, status=[status(
        level=1, name="n", message="nan", hardware_id="", values=[])]))


class _Logger:
    def __init__(self):
        self.warnings = []

    def warning(self, text):
        self.warnings.append(text)


def _fake_node(writer):
    from types import SimpleNamespace
    log = _Logger()
    return SimpleNamespace(writer=writer, handled=0, get_logger=lambda: log,
                           _before_close=None), log


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_flush_puts_the_messages_on_disk(tmp_path, storage):
    """After flush() another reader sees every message, the writer still open (as if killed)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from hopper_sim.ros.record_node import RecordNode
    from hopper_sim.run.rawbag import read_bag

    layout = wire.JOINT_STATES
    writer = Writer(tmp_path / "bag", version=Writer.VERSION_LATEST,
                    storage_plugin=StoragePlugin.MCAP if storage == "mcap"
                    else StoragePlugin.SQLITE3)
    writer.open()
    conn = writer.add_connection(cv.resolve(cv.TOPIC_JOINT_STATES), "sensor_msgs/msg/JointState",
                                 typestore=TYPESTORE)
    node, log = _fake_node(writer)
    flush = RecordNode._flusher(node)
    assert flush is not None and not log.warnings
    assert not flush()                                   # nothing written yet
    try:
        for batch in range(3):
            for k in range(100 * batch, 100 * batch + 100):
                writer.write(conn, k * MS, layout.pack([0, k * MS] + [0.5] * 8))
                node.handled += 1
            assert flush()
            assert not flush()                           # nothing new
            got = read_bag(tmp_path / "bag")
            (js,) = [t for t in got.topics if t.topic == cv.resolve(cv.TOPIC_JOINT_STATES)]
            assert js.count == 100 * batch + 100
    finally:
        if node._before_close is not None:
            node._before_close()
        writer.close()
    # closed as rosbags closes it: one storage file (no -wal/-shm left) and metadata.yaml
    from rosbags.rosbag2 import Reader
    assert sorted(p.suffix for p in (tmp_path / "bag").iterdir()) == \
        sorted([".yaml", ".mcap" if storage == "mcap" else ".db3"])
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 300


def test_flush_without_the_rosbags_internals_warns_and_records_on(tmp_path):
    from types import SimpleNamespace

    from hopper_sim.ros.record_node import RecordNode
    node, log = _fake_node(SimpleNamespace(storage=SimpleNamespace(path=tmp_path)))
    assert RecordNode._flusher(node) is None
    assert len(log.warnings) == 1 and "only at close" in log.warnings[0]
