"""The wire codec: bytes equal rosbags' and rclpy's, parse never raises, odd layouts by
name, writer -> reader exact, and the runner's fused path is bit-identical to the messages'."""
from __future__ import annotations

import importlib
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.physics.sim import COL, RECORD_COLUMNS, Simulator
from hopper_sim.run import wire
from hopper_sim.run.wire import TYPESTORE

CODECS = sorted(wire.CODECS)


def random_rows(n=500, seed=7):
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, len(RECORD_COLUMNS)))
    rows[:, COL.t] = rng.uniform(0.0, 1e4, n)
    rows[:, COL.theta2] = rng.uniform(-3.0, 3.0, n)      # pitch over nearly the full circle
    rows[:, COL.contact] = rng.integers(0, 2, n)
    return rows


def random_values(codec: wire.Codec, rng: np.random.Generator, extreme: bool = False) -> list:
    """Values for every field of ``codec`` (floats over 600 decades with ``extreme``)."""
    out: list = []
    for name, code in zip(codec.names, codec.codes):
        if name == "sec":
            out.append(int(rng.integers(0, 2**31)))
        elif name == "nanosec":
            out.append(int(rng.integers(0, wire.NS)))
        elif code == "B":
            out.append(int(rng.integers(0, 256)))
        else:
            decades = 300 if extreme else 6
            out.append(float(rng.standard_normal() * 10.0 ** rng.integers(-decades, decades)))
    return out


def by_paths(codec: wire.Codec, msg) -> tuple:
    """The codec's fields read from a message object (rosbags' or rclpy's) by their paths."""
    return tuple(wire.resolve(msg, f.path) for f in codec.fields)


# ------------------------------------------------------------- the mapping
def test_fused_path_is_bit_identical_to_the_message_path():
    # the lockstep-equals-headless guarantee rests on this: what the controller node
    # senses from the sim's bytes is what the headless runner senses from the row
    for row in random_rows():
        js, od, ct = (c.parse(p) for c, p in zip(wire.STATE[:3],
                                                  wire.state_payloads(row)[:3]))
        a = wire.sensed_from_messages(js, od, ct[0])
        b = wire.sensed_from_row(row.tolist(), Sensed())
        for k in Sensed.__slots__:
            if k != "t":
                assert getattr(a, k) == getattr(b, k), k
        # time: the stamp (ns) the messages carry, the row's t rounded
        assert a.t == wire.row_stamp_ns(row) / 1e9
        assert abs(a.t - b.t) <= 0.5e-9 * (1 + 1e-12) + 1e-16 * abs(b.t)


def test_the_messages_recover_the_row():
    for row in random_rows():
        r = row.tolist()
        s = wire.sensed_from_row(r, Sensed())
        od = dict(zip(wire.ODOM.values, wire.ODOM.values_from_row(r)))
        assert math.isclose(od["qy"] ** 2 + od["qw"] ** 2, 1.0, rel_tol=0, abs_tol=1e-15)
        scale = 1 + abs(r[COL.dx2]) + abs(r[COL.dy2])
        assert abs(s.theta2 - r[COL.theta2]) < 1e-14
        assert abs(s.theta1 - r[COL.theta1]) < 1e-14 * (1 + abs(r[COL.theta1]))
        assert abs(s.dx2 - r[COL.dx2]) < 1e-14 * scale
        assert abs(s.dy2 - r[COL.dy2]) < 1e-14 * scale
        assert s.dtheta1 == pytest.approx(r[COL.dtheta1], abs=1e-14 * (1 + abs(r[COL.dtheta2])))
        assert (s.w, s.dw, s.chi, s.x2, s.y2, s.dtheta2) == (
            r[COL.w], r[COL.dw], r[COL.chi], r[COL.x2], r[COL.y2], r[COL.dtheta2])
        assert s.contact == (r[COL.contact] != 0)
        foot, wrench = (dict(zip(c.values, c.values_from_row(r)))
                        for c in (wire.FOOT, wire.FOOT_WRENCH))
        assert (foot["x0"], foot["y0"], wrench["Fx"], wrench["Fy"]) == (
            r[COL.x0], r[COL.y0], r[COL.Fx], r[COL.Fy])


def test_body_frame_twist_points_along_the_pitched_axes():
    # pitched forward by 90 deg, body x points down (-z): moving down is +x in base_link
    row = np.zeros(len(RECORD_COLUMNS))
    row[COL.theta2], row[COL.dy2] = math.pi / 2, -1.0
    od = dict(zip(wire.ODOM.values, wire.ODOM.values_from_row(row.tolist())))
    assert abs(od["vx"] - 1.0) < 1e-15 and abs(od["vz"]) < 1e-15


def test_vector_mapping_equals_the_scalar_one():
    """The writer's column math gives the nodes' bytes (up to numpy's last-ulp sin/cos)."""
    rows = random_rows(200)
    cols = wire.RowColumns({n: rows[:, i] for i, n in enumerate(RECORD_COLUMNS)})
    for codec in wire.STATE:
        vec = codec.columns(cols)
        for i, row in enumerate(rows):
            for name, v in zip(codec.values, codec.values_from_row(row.tolist())):
                assert vec[name][i] == pytest.approx(v, rel=1e-15, abs=1e-15), (codec.topic, name)


# --------------------------------------------------- bytes: rosbags and rclpy
@pytest.mark.parametrize("topic", CODECS)
def test_pack_is_the_typestore_serialization(topic):
    codec = wire.CODECS[topic]
    assert codec.fast, "fast path disabled"
    rng = np.random.default_rng(3)
    for _ in range(20):
        values = random_values(codec, rng, extreme=True)
        data = codec.pack(values)
        assert data == codec.serialize(values)
        msg = TYPESTORE.deserialize_cdr(data, codec.msgtype)
        assert by_paths(codec, msg) == tuple(values)
        assert bytes(TYPESTORE.serialize_cdr(msg, codec.msgtype)) == data
        assert codec.parse(data) == tuple(values)


@pytest.mark.parametrize("topic", CODECS)
def test_fill_is_pack_for_many_messages(topic):
    codec = wire.CODECS[topic]
    rng = np.random.default_rng(7)
    samples = [random_values(codec, rng, extreme=True) for _ in range(20)]
    cols = {n: np.array([s[i] for s in samples], dtype=codec.dtype[n])
            for i, n in enumerate(codec.names)}
    assert codec.fill(cols, len(samples)) == [codec.serialize(s) for s in samples]


def _rclpy_class(codec: wire.Codec):
    pkg, _, name = codec.msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


@pytest.mark.parametrize("topic", CODECS)
def test_rclpy_reads_our_bytes_and_we_read_rclpys(topic):
    ser = pytest.importorskip("rclpy.serialization")
    codec = wire.CODECS[topic]
    cls = _rclpy_class(codec)
    rng = np.random.default_rng(11)
    for _ in range(20):
        values = random_values(codec, rng)
        msg = ser.deserialize_message(codec.pack(values), cls)
        assert by_paths(codec, msg) == tuple(values)
        raw = ser.serialize_message(msg)          # rclpy may pad the end: accepted
        assert codec.size <= len(raw) <= codec.size + 8
        assert codec.matches(raw)                  # the fast path, not the typestore's
        assert codec.parse(raw) == tuple(values)


def test_other_layouts_are_read_by_joint_and_field_names():
    ser = pytest.importorskip("rclpy.serialization")
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    # another publisher's joint order and array lengths
    m = JointState(name=["leg_actuator", "hip", "leg", "extra"], position=[3.0, 1.0, 2.0, 9.0],
                   velocity=[6.0, 4.0, 5.0, 9.0], effort=[0.0, 7.0, 8.0, 9.0])
    m.header.stamp.sec = 5
    assert wire.JOINT_STATES.parse(ser.serialize_message(m)) == (
        5, 0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    ns, v = wire.parse_joint_states(ser.serialize_message(m))
    assert ns == 5 * wire.NS and v[wire.JOINT_STATES.index("hip_effort")] == 7.0
    # a command without the leg_actuator joint cannot be read; one with both can
    assert wire.parse_command(ser.serialize_message(JointState(name=["hip"], effort=[1.0]))) \
        is None
    cmd = JointState(name=["leg_actuator", "hip"], position=[0.05, 0.0], effort=[0.0, -2.5])
    cmd.header.stamp.nanosec = 7
    # the hip effort on the wire is the joint's (torque on the leg): tau = -effort
    assert wire.parse_command(ser.serialize_message(cmd)) == (7, 2.5, 0.05)
    # another frame id: read by field names
    od = Odometry()
    od.header.frame_id, od.child_frame_id = "world", "body"
    od.pose.pose.position.x, od.twist.twist.angular.y = 1.5, -0.25
    ns, v = wire.parse_odom(ser.serialize_message(od))
    assert v[wire.ODOM.index("x2")] == 1.5 and v[wire.ODOM.index("wy")] == -0.25


@pytest.mark.parametrize("topic", CODECS)
def test_big_endian_bytes_are_read(topic):
    codec = wire.CODECS[topic]
    values = random_values(codec, np.random.default_rng(5))
    big = bytes(TYPESTORE.serialize_cdr(codec.message(values), codec.msgtype,
                                        little_endian=False))
    assert big[1] == 0 and codec.parse(big) == tuple(values)


@pytest.mark.parametrize("topic", CODECS)
def test_garbage_and_truncated_bytes_give_none_never_an_exception(topic):
    codec = wire.CODECS[topic]
    good = codec.pack(random_values(codec, np.random.default_rng(1)))
    for n in range(len(good)):
        assert codec.parse(good[:n]) is None, n            # every truncation
    assert codec.parse(b"") is None

    @settings(max_examples=150, deadline=None)
    @given(st.binary(max_size=2 * len(good) + 16), st.integers(0, len(good) - 1),
           st.integers(1, 255))
    def check(junk, at, flip):
        out = codec.parse(junk)
        assert out is None or len(out) == len(codec.names)
        bent = bytearray(good)
        bent[at] ^= flip                                   # one damaged byte
        out = codec.parse(bytes(bent))
        assert out is None or len(out) == len(codec.names)
    check()


def test_a_codec_that_disagrees_with_the_typestore_warns_and_uses_it(monkeypatch):
    monkeypatch.setattr(wire, "_agrees", lambda codec: False)
    with pytest.warns(RuntimeWarning, match=cv.TOPIC_FOOT):
        codec = wire.Codec(cv.TOPIC_FOOT, wire.FOOT.msgtype, wire.FOOT.fields,
                           {"header.frame_id": cv.FRAME_ODOM})
    assert not codec.fast
    values = [3, 4, 0.5, -0.25]
    assert codec.pack(values) == wire.FOOT.pack(values) and codec.parse(
        wire.FOOT.pack(values)) == tuple(values)
    cols = {n: np.array([v]) for n, v in zip(codec.names, values)}
    assert codec.fill(cols, 1) == [wire.FOOT.pack(values)]


# ---------------------------------------------------------- writer -> reader
def _buffer(messages: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sizes = np.array([len(m) for m in messages], np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    return np.frombuffer(b"".join(messages), np.uint8), starts, sizes


@pytest.mark.parametrize("topic", CODECS)
def test_reader_gathers_what_the_writer_filled(topic):
    codec = wire.CODECS[topic]
    rng = np.random.default_rng(2)
    samples = [random_values(codec, rng, extreme=True) for _ in range(50)]
    cols = {n: np.array([s[i] for s in samples], dtype=codec.dtype[n])
            for i, n in enumerate(codec.names)}
    out, slow = wire.extract(codec, *_buffer(codec.fill(cols, len(samples))))
    assert slow == 0
    for n in codec.names:
        assert out[n].dtype == np.dtype(codec.out_dtypes[n])
        assert np.array_equal(out[n], cols[n]), n


def test_reader_takes_odd_messages_by_names_and_marks_what_they_lack():
    codec = wire.JOINT_STATES
    ours = [codec.pack([1, k, 0.1 * k, 1.0, 0.05, 0, 0, 0, 2.0, 3.0]) for k in range(10)]
    js = TYPESTORE.types["sensor_msgs/msg/JointState"]
    hdr = codec.message().header
    other = js(header=hdr, name=["leg", "hip"], position=np.array([7.0, 8.0]),
               velocity=np.array([0.0, 0.0]), effort=np.array([0.0]))
    msgs = ours[:5] + [bytes(TYPESTORE.serialize_cdr(other, codec.msgtype))] + ours[5:]
    out, slow = wire.extract(codec, *_buffer(msgs))
    assert slow == 1
    assert out["hip"][5] == 8.0 and out["w"][5] == 7.0
    assert np.isnan(out["chi"][5])                 # no leg_actuator joint
    assert np.isnan(out["hip_effort"][5])          # effort too short for hip (index 1)
    assert out["F_K"][5] == 0.0                    # effort[leg] is there
    assert list(out["nanosec"][[0, 6]]) == [0, 5]
    assert np.allclose(out["hip"][np.r_[0:5, 6:11]], 0.1 * np.arange(10))


# ---------------------------------------------------------------- the nodes' API
def test_node_entry_points_round_trip():
    sim = Simulator()
    sim.reset(sim.resting_state())
    for _ in range(3):
        sim.step(0.5, 0.08)
    row = sim.record_row()
    ns = wire.row_stamp_ns(row)
    payloads = wire.state_payloads(row)
    assert [len(p) for p in payloads] == [c.size for c in wire.STATE]
    got_ns, js = wire.parse_joint_states(payloads[0])
    assert got_ns == ns == round(row[COL.t] * 1e9)
    # the joint's own sign: the torque on the leg, -tau (conventions.py)
    assert row[COL.tau] != 0.0
    assert js[wire.JOINT_STATES.index("hip_effort")] == -row[COL.tau]
    assert wire.parse_odom(payloads[1])[0] == ns
    assert wire.parse_contact(payloads[2]) == int(row[COL.contact])
    assert wire.parse_clock(wire.clock_payload(ns)) == ns
    assert wire.parse_command(wire.pack_command(ns, -1.25, 0.07)) == (ns, -1.25, 0.07)
    ser = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import JointState
    cmd = ser.deserialize_message(wire.pack_command(ns, -1.25, 0.07), JointState)
    assert list(cmd.name) == [cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR]
    assert cmd.effort[0] == 1.25 and cmd.position[1] == 0.07   # tau -1.25: +1.25 on the leg
    # no negative zero on the wire for a zero torque
    assert math.copysign(1.0, ser.deserialize_message(wire.pack_command(ns, 0.0, 0.07),
                                                      JointState).effort[0]) == 1.0
    assert wire.parse_phase(wire.phase_payload(cv.ControllerPhase.SAFE)) == \
        int(cv.ControllerPhase.SAFE)
    for kind, codec in wire.SETPOINTS.items():
        v = codec.parse(wire.setpoint_payload(kind, 2_500_000_000, 0.75))
        assert v == ((2, 500_000_000, 0.75) if codec.stamped else (0.75,))
    odom = wire.parse_odom(payloads[1])[1]
    assert wire.sensed_finite(js, odom)
    # any value the controller senses (sensed_from_messages reads these), NaN or inf:
    # not finite; the efforts, which it does not read, do not count
    j = list(js)
    j[wire.JOINT_STATES.index("hip_effort")] = j[wire.JOINT_STATES.index("F_K")] = math.nan
    assert wire.sensed_finite(j, odom)
    sensed = [("js", n) for n in ("hip", "w", "chi", "dhip", "dw", "dchi")] + \
        [("odom", n) for n in ("x2", "z2", "qy", "qw", "vx", "vz", "wy")]
    for which, name in sensed:
        for value in (math.nan, math.inf):
            j, o = list(js), list(odom)
            codec, values = (wire.JOINT_STATES, j) if which == "js" else (wire.ODOM, o)
            values[codec.index(name)] = value
            assert not wire.sensed_finite(j, o), (which, name, value)


def test_struct_codes_are_the_message_types():
    # sec int32, nanosec uint32, UInt8 data, all else float64
    assert wire.JOINT_STATES.codes == "iI" + "d" * 8
    assert wire.CONTACT.codes == wire.CONTROLLER_PHASE.codes == "B"
    assert struct.calcsize("<" + wire.CLOCK.codes) == 8
