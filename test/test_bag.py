"""Tests for hopper_sim.run.bag: exact round trips, fast == typestore bytes, input checks."""
from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from hopper_sim.model import conventions as cv
from hopper_sim.run import bag, frames, wire
from hopper_sim.run.bag import RecordingWriter, read_messages, write_recording
from hopper_sim.run.rawbag import read_bag
from hopper_sim.run.rundata import Run

FLOAT_FIELDS = ("x0", "y0", "theta1", "theta2", "w", "dx0", "dy0", "dtheta1", "dtheta2", "dw",
                "chi", "dchi", "x2", "y2", "dx2", "dy2", "tau", "F_K", "Fx", "Fy")
# the headless writer stores the names resolved at the root namespace (/odom), as a
# recorder there does
SENSED = tuple(map(cv.resolve, (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT,
                                cv.TOPIC_FOOT, cv.TOPIC_FOOT_WRENCH)))
TYPES = {cv.resolve(t): ty for t, ty in {**cv.TOPIC_TYPES, **cv.VIZ_TOPIC_TYPES}.items()}
SETPOINTS = [(0.010, "speed", 0.7), (0.020, "height", 0.95), (0.0305, "position", -1.25)]


def make_recording(n: int = 50, controller: bool = True, seed: int = 1) -> Run:
    rng = np.random.default_rng(seed)
    arrays = {name: rng.standard_normal(n) * 3.0 for name in FLOAT_FIELDS}
    ctrl = {}
    if controller:
        ctrl = {"cmd_tau": rng.standard_normal(n), "cmd_chi": rng.standard_normal(n),
                "phase": rng.integers(0, 4, n).astype(np.uint8)}
    return Run(t=0.001 * np.arange(n), contact=rng.integers(0, 2, n).astype(np.uint8),
               setpoints=list(SETPOINTS) if controller else [], **arrays, **ctrl)


def assert_stamp(header: object, t_ns: int, expected_ns: int, frame_id: str) -> None:
    assert t_ns == expected_ns
    assert header.stamp.sec * 1_000_000_000 + header.stamp.nanosec == expected_ns
    assert header.frame_id == frame_id


def viz_counts(rec: Run) -> dict[str, int]:
    """The drawing topics of a bag of ``rec``: the model and fixed frames once, the moving
    frames and markers once per 1 / VIZ_RATE_HZ slot of sim time (test_viz checks values)."""
    slots = len(np.unique(bag.stamps_ns(rec.t) // frames.VIZ_PERIOD_NS))
    return {cv.resolve(cv.TOPIC_ROBOT_DESCRIPTION): 1, cv.TOPIC_TF_STATIC: 1,
            cv.TOPIC_TF: slots, cv.resolve(cv.TOPIC_MARKERS): slots}


def check_bag(path: Path, rec: Run) -> None:
    """Every message of every topic equals what the Run implies, bit for bit."""
    n = len(rec.t)
    ns = [1_000_000 * k for k in range(n)]  # t = 0.001*k must give exact ms
    by_topic: dict[str, list[tuple[int, object]]] = {}
    for topic, t_ns, msg in read_messages(path):
        by_topic.setdefault(topic, []).append((t_ns, msg))

    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    # the bag format (the hip effort's sign) is named in the metadata's custom data
    assert read_bag(path).custom_data.get(cv.BAG_FORMAT_KEY) == str(cv.BAG_FORMAT)
    assert all(types[t] == TYPES[t] for t in types)
    expected_counts = dict.fromkeys(SENSED, n) | viz_counts(rec)
    if rec.has_controller:
        expected_counts |= {cv.resolve(cv.TOPIC_COMMAND): n,
                            cv.resolve(cv.TOPIC_CONTROLLER_PHASE): n}
    for _, kind, _ in rec.setpoints:
        topic = bag.SETPOINT_TOPICS[kind]
        expected_counts[topic] = expected_counts.get(topic, 0) + 1
    assert {t: len(v) for t, v in by_topic.items()} == expected_counts
    assert set(types) == set(expected_counts)

    th1, th2 = rec.theta1, rec.theta2
    c, s = np.cos(th2), np.sin(th2)
    vx, vz = c * rec.dx2 - s * rec.dy2, s * rec.dx2 + c * rec.dy2
    qy, qw = np.sin(th2 / 2), np.cos(th2 / 2)
    for k in range(n):
        t_ns, js = by_topic[cv.resolve(cv.TOPIC_JOINT_STATES)][k]
        assert_stamp(js.header, t_ns, ns[k], "")
        assert js.name == list(cv.JOINT_NAMES)
        assert js.position.tolist() == [th1[k] - th2[k], rec.w[k], rec.chi[k]]
        assert js.velocity.tolist() == [rec.dtheta1[k] - rec.dtheta2[k], rec.dw[k], rec.dchi[k]]
        # the hip's own sign: the torque on the leg, -tau (conventions.py)
        assert js.effort.tolist() == [-rec.tau[k], rec.F_K[k], 0.0]

        t_ns, od = by_topic[cv.resolve(cv.TOPIC_ODOM)][k]
        assert_stamp(od.header, t_ns, ns[k], cv.FRAME_ODOM)
        assert od.child_frame_id == cv.FRAME_BASE
        p, q = od.pose.pose.position, od.pose.pose.orientation
        assert (p.x, p.y, p.z) == (rec.x2[k], 0.0, rec.y2[k])
        assert (q.x, q.y, q.z, q.w) == (0.0, qy[k], 0.0, qw[k])
        lin, ang = od.twist.twist.linear, od.twist.twist.angular
        assert (lin.x, lin.y, lin.z) == (vx[k], 0.0, vz[k])
        assert (ang.x, ang.y, ang.z) == (0.0, rec.dtheta2[k], 0.0)
        assert not od.pose.covariance.any() and not od.twist.covariance.any()

        t_ns, ct = by_topic[cv.resolve(cv.TOPIC_CONTACT)][k]
        assert t_ns == ns[k] and ct.data == rec.contact[k]

        t_ns, ft = by_topic[cv.resolve(cv.TOPIC_FOOT)][k]
        assert_stamp(ft.header, t_ns, ns[k], cv.FRAME_ODOM)
        assert (ft.point.x, ft.point.y, ft.point.z) == (rec.x0[k], 0.0, rec.y0[k])

        t_ns, wr = by_topic[cv.resolve(cv.TOPIC_FOOT_WRENCH)][k]
        assert_stamp(wr.header, t_ns, ns[k], cv.FRAME_ODOM)
        f, tq = wr.wrench.force, wr.wrench.torque
        assert (f.x, f.y, f.z, tq.x, tq.y, tq.z) == (rec.Fx[k], 0.0, rec.Fy[k], 0.0, 0.0, 0.0)

        if rec.has_controller:
            t_ns, cmd = by_topic[cv.resolve(cv.TOPIC_COMMAND)][k]
            assert_stamp(cmd.header, t_ns, ns[k], "")
            assert cmd.name == [cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR]
            assert cmd.position.tolist() == [0.0, rec.cmd_chi[k]]
            assert cmd.velocity.tolist() == []
            assert cmd.effort.tolist() == [-rec.cmd_tau[k], 0.0]
            t_ns, ph = by_topic[cv.resolve(cv.TOPIC_CONTROLLER_PHASE)][k]
            assert t_ns == ns[k] and ph.data == rec.phase[k]

    for t, kind, value in rec.setpoints:
        t_ns, msg = next(m for m in by_topic[bag.SETPOINT_TOPICS[kind]]
                         if m[0] == round(t * 1e9))
        if kind == "speed":
            assert_stamp(msg.header, t_ns, round(t * 1e9), cv.FRAME_BASE)
            lin, ang = msg.twist.linear, msg.twist.angular
            assert (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z) == (value, 0, 0, 0, 0, 0)
        elif kind == "height":
            assert msg.data == value
        else:
            assert_stamp(msg.header, t_ns, round(t * 1e9), cv.FRAME_ODOM)
            assert (msg.point.x, msg.point.y, msg.point.z) == (value, 0.0, 0.0)


def raw_messages(path: Path) -> list[tuple[int, str, bytes]]:
    with Reader(path) as reader:
        return sorted((t, c.topic, bytes(raw)) for c, t, raw in reader.messages())


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("controller", [True, False])
def test_round_trip(tmp_path: Path, storage: str, controller: bool) -> None:
    rec = make_recording(controller=controller)
    count = write_recording(tmp_path / "bag", rec, storage=storage)
    assert count == 50 * (7 if controller else 5) + len(rec.setpoints) + \
        sum(viz_counts(rec).values())
    check_bag(tmp_path / "bag", rec)


def test_stamps_exact_for_long_runs() -> None:
    k = np.arange(0, 10_000_000, 997)
    assert (bag.stamps_ns(0.001 * k) == k * 1_000_000).all()


def test_streaming_equals_one_write(tmp_path: Path) -> None:
    rec = make_recording(n=50)
    write_recording(tmp_path / "one", rec, storage="mcap")
    with RecordingWriter(tmp_path / "two", storage="mcap") as writer:
        writer.write_chunk(bag._slice(rec, 0, 17, [SETPOINTS[0]]))
        writer.write_setpoint(*SETPOINTS[1])
        writer.write_chunk(bag._slice(rec, 17, 50, [SETPOINTS[2]]))
    assert writer.message_count == 50 * 7 + 3 + sum(viz_counts(rec).values())
    assert raw_messages(tmp_path / "two") == raw_messages(tmp_path / "one")
    check_bag(tmp_path / "two", rec)


def test_foot_velocity_is_optional_and_not_written(tmp_path: Path) -> None:
    """A bag carries no dx0, dy0: a Run without them (as loaded) writes the same bytes, and
    when present they are still checked."""
    rec = make_recording()
    write_recording(tmp_path / "with", rec)
    write_recording(tmp_path / "without", replace(rec, dx0=None, dy0=None))
    assert raw_messages(tmp_path / "without") == raw_messages(tmp_path / "with")
    rec.dy0 = rec.dy0.copy()
    rec.dy0[3] = np.nan
    with pytest.raises(ValueError, match=r"Run\.dy0 is not finite at index 3"):
        write_recording(tmp_path / "b", rec)
    assert not (tmp_path / "b").exists()


def test_controller_mismatch_rejected(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "b", with_controller=False) as writer:
        with pytest.raises(ValueError, match="controller"):
            writer.write_chunk(make_recording(controller=True))
        writer.write_chunk(make_recording(controller=False))
    counts = Counter(topic for topic, _, _ in read_messages(tmp_path / "b"))
    assert counts == dict.fromkeys(SENSED, 50) | viz_counts(make_recording(controller=False))


@pytest.mark.parametrize("name", ["x2", "contact", "cmd_tau", "phase", "t"])
def test_length_mismatch_names_field(tmp_path: Path, name: str) -> None:
    rec = make_recording()
    setattr(rec, name, getattr(rec, name)[:-1])
    with pytest.raises(ValueError, match=rf"Run\.{name}\b.*length"):
        write_recording(tmp_path / "b", rec)
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("name", ["theta2", "dy2", "cmd_chi", "t"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_names_field_and_index(tmp_path: Path, name: str, bad: float) -> None:
    rec = make_recording()
    arr = getattr(rec, name).copy()
    arr[13] = bad
    arr[20] = bad
    setattr(rec, name, arr)
    with pytest.raises(ValueError, match=rf"Run\.{name} is not finite at index 13"):
        write_recording(tmp_path / "b", rec)
    assert not (tmp_path / "b").exists()


def test_bad_values_rejected(tmp_path: Path) -> None:
    rec = make_recording()
    rec.contact = rec.contact.astype(np.int64) * 2
    with pytest.raises(ValueError, match="contact"):
        write_recording(tmp_path / "a", rec)
    rec = make_recording()
    rec.cmd_chi = None
    with pytest.raises(ValueError, match="cmd_chi"):
        write_recording(tmp_path / "b", rec)
    rec = make_recording()
    rec.setpoints = [(0.01, "speed", float("nan"))]
    with pytest.raises(ValueError, match="not finite"):
        write_recording(tmp_path / "c", rec)
    rec.setpoints = [(0.01, "yaw", 1.0)]
    with pytest.raises(ValueError, match="yaw"):
        write_recording(tmp_path / "d", rec)
    with pytest.raises(ValueError, match="storage"):
        write_recording(tmp_path / "e", make_recording(), storage="bag1")


def test_chunked_write_recording(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """write_recording's internal chunking (and setpoint placement) is invisible in the bag."""
    rec = make_recording(n=50)
    write_recording(tmp_path / "one", rec)
    monkeypatch.setattr(bag, "_CHUNK_TICKS", 7)
    write_recording(tmp_path / "many", rec, storage="sqlite3")
    assert raw_messages(tmp_path / "many") == raw_messages(tmp_path / "one")


def test_fallback_when_fast_check_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A codec whose fast bytes disagree with serialize_cdr writes through the typestore
    (test_wire checks that such a codec warns and disables itself): the bag is the same."""
    rec = make_recording()
    write_recording(tmp_path / "fast", rec)
    monkeypatch.setattr(wire.ODOM, "fast", False)
    write_recording(tmp_path / "b", rec)
    check_bag(tmp_path / "b", rec)
    assert raw_messages(tmp_path / "b") == raw_messages(tmp_path / "fast")
