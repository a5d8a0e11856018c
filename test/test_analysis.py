"""hopper_sim.analysis: bag loading, events, metrics, figures, CLI (no ROS needed)."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from hopper_sim.analysis import (
    BagError,
    BagNotFoundError,
    EmptyBagError,
    MissingTopicError,
    TruncatedBagWarning,
    WrongTypeError,
    load_run,
)
from hopper_sim.analysis import figures as F
from hopper_sim.analysis import report as R
from hopper_sim.analysis.derived import energy_series, load_model, vertical_energy_at
from hopper_sim.model import conventions as cv
from hopper_sim.model import energy
from hopper_sim.model.params import ModelParams
from hopper_sim.run import bag as hbag
from hopper_sim.run import frames, runner, scenario
from hopper_sim.run.bag import write_recording
from hopper_sim.run.rundata import Run

matplotlib = pytest.importorskip("matplotlib")
PIL = pytest.importorskip("PIL.Image")

TS = hbag.TYPESTORE


# ------------------------------------------------------------------ synthetic run
N = 6000              # 6 s at 1 kHz
TD = [200 + 1000 * k for k in range(6)]      # touchdown ticks: t = 0.2, 1.2, ... 5.2 s
LO = [600 + 1000 * k for k in range(6)]      # lift-off ticks
BOTTOM = [i + 200 for i in TD]               # y2' turns >= 0 here (mid-stance)
TOP = [100] + [lo + 300 for lo in LO]        # y2' turns <= 0 here (mid-flight)
APEX_FOOT = 0.32
SPEED = 0.55          # m/s from t = 1.0 s on (setpoint 0.5)


def synthetic() -> Run:
    """Known signals: contact square wave, y2' linear through zero at BOTTOM / TOP,
    foot parabola peaking at APEX_FOOT at mid-flight, x2' a constant per plateau."""
    t = np.arange(N) / 1000.0
    i = np.arange(N)
    contact = np.zeros(N, np.uint8)
    for a, b in zip(TD, LO):
        contact[a:b] = 1
    dy2 = np.empty(N)
    y0 = np.zeros(N)
    # flight before the first touchdown: top at 100
    flights = [(0, TD[0], 100)] + [(LO[k], TD[k + 1] if k + 1 < len(TD) else N, LO[k] + 300)
                                   for k in range(len(LO))]
    for a, b, mid in flights:
        dy2[a:b] = (mid - i[a:b] - 0.5) * 0.01   # no sample exactly at 0
        half = 300.0
        y0[a:b] = np.maximum(APEX_FOOT * (1.0 - ((i[a:b] - mid) / half) ** 2), 0.0)
    for a, b, bot in zip(TD, LO, BOTTOM):
        dy2[a:b] = (i[a:b] - bot + 0.5) * 0.01
        y0[a:b] = -0.01
    dx2 = np.where(t >= 1.0, SPEED, 0.0)
    theta2 = 0.1 * np.sin(2 * np.pi * t / 2.0)
    z = np.zeros(N)
    rec = Run(
        t=t, x0=np.cumsum(dx2) / 1000.0, y0=y0, theta1=0.05 * np.cos(2 * np.pi * t),
        theta2=theta2, w=np.full(N, 1.0), dtheta1=z + 0.01, dtheta2=z - 0.02,
        dw=z + 0.3, chi=np.full(N, 0.02), dchi=z, x2=np.cumsum(dx2) / 1000.0,
        y2=1.4 + y0, dx2=dx2, dy2=dy2, tau=np.sin(t), F_K=np.cos(t), Fx=z + 1.0, Fy=z + 2.0,
        contact=contact, cmd_tau=np.sin(t) * 2, cmd_chi=np.full(N, 0.05),
        phase=contact * 2,
        setpoints=[(0.0, "speed", 0.0), (0.0, "height", 0.3), (0.0, "position", 0.0),
                   (1.0, "speed", 0.5)])
    return rec


@pytest.fixture(scope="module")
def syn_bag(tmp_path_factory) -> tuple[Path, Run]:
    rec = synthetic()
    path = tmp_path_factory.mktemp("syn") / "bag"
    write_recording(path, rec)
    return path, rec


FIELDS = ("t", "x0", "y0", "theta1", "theta2", "w", "dtheta1", "dtheta2", "dw", "chi", "dchi",
          "x2", "y2", "dx2", "dy2", "tau", "F_K", "Fx", "Fy", "contact", "cmd_tau", "cmd_chi",
          "phase")


def assert_same(run, rec, n=None) -> None:
    n = run.n if n is None else n
    assert run.n == n
    for name in FIELDS:
        np.testing.assert_allclose(np.asarray(getattr(run, name), float),
                                   np.asarray(getattr(rec, name), float)[:n], rtol=0,
                                   atol=1e-12, err_msg=name)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_exact_events_and_metrics(tmp_path: Path, storage: str) -> None:
    rec = synthetic()
    path = tmp_path / "bag"
    write_recording(path, rec, storage=storage)
    run = load_run(path)
    assert run.storage == storage and run.recovery is None
    assert_same(run, rec, N)
    assert run.setpoints == rec.setpoints
    ev = run.events
    assert ev.touchdown.tolist() == TD
    assert ev.liftoff.tolist() == LO
    assert ev.bottom.tolist() == BOTTOM
    assert ev.top.tolist() == TOP
    np.testing.assert_array_equal(ev.times("touchdown"), rec.t[TD])

    model = ModelParams()
    rep = R.build(run, model)
    assert len(rep.hops) == 5                        # the 6th touchdown has no successor
    for k, h in enumerate(rep.hops):
        assert h.t_touchdown == rec.t[TD[k]] and h.t_liftoff == rec.t[LO[k]]
        assert h.t_bottom == rec.t[BOTTOM[k]] and h.t_top == rec.t[LO[k] + 300]
        assert h.stance_time == pytest.approx(0.4, abs=1e-12)
        assert h.flight_time == pytest.approx(0.6, abs=1e-12)
        assert h.apex_foot == pytest.approx(APEX_FOOT, abs=1e-12)
        assert h.apex_hip == pytest.approx(np.max((rec.y0 + np.cos(rec.theta1))[LO[k]:TD[k + 1]]),
                                           abs=1e-12)
        assert h.touchdown_angle == pytest.approx(rec.theta1[TD[k]], abs=1e-12)
        sl = slice(TD[k], TD[k + 1])
        assert h.mean_speed == pytest.approx(np.mean(rec.dx2[sl]), abs=1e-12)
        assert h.theta2_min == pytest.approx(rec.theta2[sl].min(), abs=1e-12)
        assert h.theta2_max == pytest.approx(rec.theta2[sl].max(), abs=1e-12)
    # energies are hopper_sim.model.energy.vertical_energy of the sample's state
    h = rep.hops[2]
    i = TD[2] - 1
    dy0 = rec.dy2[i] - rec.dw[i] * np.cos(rec.theta1[i]) + rec.w[i] * np.sin(rec.theta1[i]) * \
        rec.dtheta1[i] + model.r2 * np.sin(rec.theta2[i]) * rec.dtheta2[i]
    y1 = rec.y0[i] + model.r1 * np.cos(rec.theta1[i])
    dy1 = dy0 - model.r1 * np.sin(rec.theta1[i]) * rec.dtheta1[i]
    e = energy.vertical_energy(y1, dy1, rec.y2[i], rec.dy2[i], rec.w[i], rec.chi[i], rec.y0[i],
                               model)
    assert h.e_before_td == pytest.approx(e, rel=1e-12)
    assert h.e_after_td == pytest.approx(vertical_energy_at(run, BOTTOM[2], model)[0])

    # plateaus: [0, 1) speed 0 (no complete hop), [1, 6) speed 0.5 with x2' = 0.55
    p0, p1 = rep.plateaus
    assert (p0.t_start, p0.t_end, p0.hops) == (0.0, 1.0, 0)
    assert p1.t_end == rec.t[-1]
    assert p1.t_start == 1.0 and p1.speed_setpoint == 0.5 and p1.height_setpoint == 0.3
    assert p1.hops == 4                              # touchdowns 1.2 .. 4.2 s
    assert p1.speed_mean_err == pytest.approx(SPEED - 0.5, abs=1e-12)
    assert p1.speed_rms_err == pytest.approx(SPEED - 0.5, abs=1e-12)
    assert p1.speed_settling == pytest.approx(0.2, abs=1e-12)   # first hop, all in band
    assert math.isnan(p1.height_settling)                        # height did not change
    assert p1.height_mean_err == pytest.approx(APEX_FOOT - 0.3, abs=1e-12)
    assert p1.theta2_maxabs == pytest.approx(
        np.max(np.abs(rec.theta2[TD[1]:TD[5]])), abs=1e-12)


def test_report_files(tmp_path: Path, syn_bag) -> None:
    run = load_run(syn_bag[0])
    rep = R.build(run, ModelParams())
    files = R.write_outputs(rep, tmp_path)
    doc = json.loads(files["json"].read_text())
    assert len(doc["hops"]) == 5 and len(doc["plateaus"]) == 2
    assert doc["events"]["touchdown"] == pytest.approx([x / 1000 for x in TD])
    lines = files["hops_csv"].read_text().splitlines()
    assert len(lines) == 6 and lines[0].startswith("hop,t_touchdown")
    text = R.format_table(rep)
    assert "5 hops" in text and "2 setpoint plateaus" in text


# --------------------------------------------------------- ros2-bag-record-like bags
def _msgs_like_ros2_record(rec: Run, i: int, odd_frame: bool, hip_sign: float = -1.0):
    """Messages of tick i built with the typestore: joints reordered plus an extra one;
    hip effort ``hip_sign * tau`` (-1: the joint's own sign, +1: bag format 1)."""
    T = TS.types
    ns = int(round(rec.t[i] * 1e9))
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    hdr = lambda f: T["std_msgs/msg/Header"](stamp=stamp, frame_id=f)
    th2 = rec.theta2[i]
    c, s = math.cos(th2), math.sin(th2)
    vec = lambda x=0.0, y=0.0, z=0.0: T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)
    pt = lambda x=0.0, y=0.0, z=0.0: T["geometry_msgs/msg/Point"](x=x, y=y, z=z)
    js = T["sensor_msgs/msg/JointState"](
        header=hdr(""), name=["leg_actuator", "extra", "hip", "leg"],
        position=np.array([rec.chi[i], 9.0, rec.theta1[i] - th2, rec.w[i]]),
        velocity=np.array([rec.dchi[i], 9.0, rec.dtheta1[i] - rec.dtheta2[i], rec.dw[i]]),
        effort=np.array([0.0, 9.0, hip_sign * rec.tau[i], rec.F_K[i]]))
    pose = T["geometry_msgs/msg/Pose"](
        position=pt(rec.x2[i], 0.0, rec.y2[i]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=math.sin(th2 / 2), z=0.0,
                                                      w=math.cos(th2 / 2)))
    twist = T["geometry_msgs/msg/Twist"](
        linear=vec(c * rec.dx2[i] - s * rec.dy2[i], 0.0, s * rec.dx2[i] + c * rec.dy2[i]),
        angular=vec(0.0, rec.dtheta2[i], 0.0))
    odom = T["nav_msgs/msg/Odometry"](
        header=hdr("world_frame_x" if odd_frame else "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.full(36, 0.1)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
    foot = T["geometry_msgs/msg/PointStamped"](header=hdr("odom"), point=pt(rec.x0[i], 0.0,
                                                                            rec.y0[i]))
    wrench = T["geometry_msgs/msg/WrenchStamped"](
        header=hdr("odom"), wrench=T["geometry_msgs/msg/Wrench"](force=vec(rec.Fx[i], 0.0,
                                                                           rec.Fy[i]),
                                                                 torque=vec()))
    contact = T["std_msgs/msg/UInt8"](data=int(rec.contact[i]))
    return [(cv.TOPIC_ODOM, odom), (cv.TOPIC_JOINT_STATES, js), (cv.TOPIC_CONTACT, contact),
            (cv.TOPIC_FOOT, foot), (cv.TOPIC_FOOT_WRENCH, wrench)]


def write_like_ros2_record(path: Path, rec: Run, n: int, storage: str = "mcap",
                           compression: str | None = None, old_format: bool = False,
                           namespaces=("/",), contact_stuck_from: int | None = None,
                           contact_lost: frozenset[int] = frozenset()) -> None:
    """A bag as ``ros2 bag record`` might leave it: log time = wall clock with jitter,
    other topics, no controller topics, joint order of its own, odd messages; the names
    resolved (/odom, or /ns/odom for a hopper in namespace /ns), one hopper per
    namespace given.  ``contact_stuck_from``: from that tick on, /hopper/contact is
    logged at that tick's time (as a recorder logs it when /joint_states is held back);
    ``contact_lost``: the ticks whose /hopper/contact message is not written (lost in DDS).

    Its metadata names the distro as ``ros2 bag record`` does (no hopper bag format:
    the current one is read); ``old_format``: as this package's writers wrote before the
    bag format key (metadata by rosbags, hip effort = tau)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    w = Writer(path, version=Writer.VERSION_LATEST,
               storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    if compression:
        w.set_compression(getattr(CompressionMode, compression.upper()), CompressionFormat.ZSTD)
    rng = np.random.default_rng(1)
    wall0 = 1_700_000_000 * 10**9
    with w:
        conns = {"/rosout": w.add_connection("/rosout", "rcl_interfaces/msg/Log", typestore=TS)}
        for ns in namespaces:
            for topic in (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_CONTACT,
                          cv.TOPIC_FOOT, cv.TOPIC_FOOT_WRENCH):
                conns[ns, topic] = w.add_connection(cv.resolve(topic, ns),
                                                    cv.TOPIC_TYPES[topic], typestore=TS)
        log = TS.types["rcl_interfaces/msg/Log"](
            stamp=TS.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), level=20,
            name="sim", msg="hello", file="x.py", function="f", line=1)
        w.write(conns["/rosout"], wall0, TS.serialize_cdr(log, "rcl_interfaces/msg/Log"))
        for i in range(n):
            base = wall0 + int(rec.t[i] * 1e9 * 1.7)   # not sim time: 1.7x slower, offset
            for k, (topic, msg) in enumerate(_msgs_like_ros2_record(
                    rec, i, odd_frame=i == 7, hip_sign=1.0 if old_format else -1.0)):
                jitter = int(rng.integers(0, 200_000)) + k * 1000
                log = base + jitter
                if topic == cv.TOPIC_CONTACT and i in contact_lost:
                    continue
                if topic == cv.TOPIC_CONTACT and contact_stuck_from is not None and \
                        i >= contact_stuck_from:
                    log = wall0 + int(rec.t[contact_stuck_from] * 1e9 * 1.7) + 150_000
                for ns in namespaces:
                    w.write(conns[ns, topic], log, TS.serialize_cdr(msg, cv.TOPIC_TYPES[topic]))
    if not old_format:
        meta = path / "metadata.yaml"
        text = meta.read_text()
        assert "ros_distro: rosbags" in text
        meta.write_text(text.replace("ros_distro: rosbags", "ros_distro: jazzy"))


@pytest.mark.parametrize("storage,compression,old", [
    ("mcap", None, False), ("mcap", "storage", False), ("mcap", "message", False),
    ("mcap", "file", False), ("sqlite3", None, False), ("mcap", None, True),
    ("sqlite3", None, True)])
def test_bag_recorded_elsewhere(tmp_path: Path, storage: str, compression: str | None,
                                old: bool) -> None:
    """Also the hip effort's two conventions: tau read back with its sign either way."""
    rec = synthetic()
    assert np.abs(rec.tau).max() > 0.1
    n = 1500
    path = tmp_path / "rec"
    write_like_ros2_record(path, rec, n, storage, compression, old_format=old)
    run = load_run(path)
    assert run.cmd_tau is None and run.phase is None and run.setpoints == []
    names = [f for f in FIELDS if f not in ("cmd_tau", "cmd_chi", "phase")]
    for name in names:
        np.testing.assert_allclose(np.asarray(getattr(run, name), float),
                                   np.asarray(getattr(rec, name), float)[:n], atol=1e-12,
                                   err_msg=name)
    assert run.topics[cv.TOPIC_ODOM].slow == 1          # the odd frame_id went the slow way
    assert run.topics[cv.TOPIC_ODOM].name == "/odom"    # as the bag names it
    assert run.events.touchdown.tolist() == [200, 1200]


def test_header_less_contact_is_paired_with_the_states_by_order(tmp_path: Path) -> None:
    """/hopper/contact has no stamp: the recorder logs it at the latest /joint_states
    stamp, stale while /joint_states samples are held back (a DDS repair).  With one
    message per state the loader pairs them by order: every state keeps its own value
    and the run is not cut where the contact log times stopped."""
    rec = synthetic()
    n = 400
    write_like_ros2_record(tmp_path / "b", rec, n, contact_stuck_from=n - 48)
    run = load_run(tmp_path / "b")
    assert len(run.t) == n
    np.testing.assert_array_equal(run.contact, rec.contact[:n])


def test_header_less_contact_with_some_lost_keeps_every_state(tmp_path: Path) -> None:
    """DDS lost 8 /hopper/contact messages (3 at the end) while the log times went
    stale: the states stay whole (a CI run cut 3000 to 2845 when 8 phases were lost)
    and each tick's contact is the recorded one of a tick at most 8 away."""
    rec = synthetic()
    n = 400
    lost = frozenset({5, 120, 121, 200, 333, n - 3, n - 2, n - 1})
    write_like_ros2_record(tmp_path / "b", rec, n, contact_stuck_from=n - 48, contact_lost=lost)
    run = load_run(tmp_path / "b")
    assert len(run.t) == n
    np.testing.assert_allclose(run.x2, rec.x2[:n], atol=1e-12)
    d = len(lost)
    near = [{int(c) for c in rec.contact[max(0, i - d):i + d + 1]} for i in range(n)]
    off = [i for i in range(n) if int(run.contact[i]) not in near[i]]
    assert not off, f"contact off by more than {d} ticks at {off[:10]}"
    assert (run.contact == rec.contact[:n]).mean() > 0.9


def test_bag_of_a_namespaced_hopper(tmp_path: Path) -> None:
    """A recorder in namespace /hopper1 stores /hopper1/odom ...: the loader reads it as
    it reads /odom; a bag of two hoppers needs the namespace named."""
    rec = synthetic()
    n = 300
    write_like_ros2_record(tmp_path / "ns", rec, n, namespaces=("/hopper1",))
    run = load_run(tmp_path / "ns")
    assert run.topics[cv.TOPIC_ODOM].name == "/hopper1/odom"
    for name in ("x2", "y2", "theta1", "theta2", "w", "x0", "y0", "contact"):
        np.testing.assert_allclose(np.asarray(getattr(run, name), float),
                                   np.asarray(getattr(rec, name), float)[:n], atol=1e-12,
                                   err_msg=name)
    write_like_ros2_record(tmp_path / "two", rec, n, namespaces=("/a", "/b/c"))
    with pytest.raises(BagError, match=r"2 namespaces \(/a, /b/c\)"):
        load_run(tmp_path / "two")
    for ns in ("/a", "b/c"):
        run = load_run(tmp_path / "two", namespace=ns)
        assert run.topics[cv.TOPIC_ODOM].name == cv.resolve(cv.TOPIC_ODOM, ns)
        np.testing.assert_allclose(run.x2, rec.x2[:n], atol=1e-12)
    with pytest.raises(MissingTopicError, match="/d/odom"):
        load_run(tmp_path / "two", namespace="/d")


# ------------------------------------------------------------------ truncated bags
def test_truncated_mcap_recovered_with_warning(tmp_path: Path, syn_bag) -> None:
    src, rec = syn_bag
    mcap = next(src.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: int(len(data) * 0.6) + 13])   # no metadata.yaml
    with pytest.warns(TruncatedBagWarning, match=r"recovered \d+ messages.*s of sim time"):
        run = load_run(cut)
    assert run.recovery is not None
    rv = run.recovery
    assert 0.5 * N < run.n < 0.65 * N
    assert_same(run, rec, run.n)
    assert rv.bytes_total == int(len(data) * 0.6) + 13
    assert 0.99 * rv.bytes_total < rv.bytes_read <= rv.bytes_total
    assert rv.t_last == pytest.approx(rec.t[run.n - 1])
    assert "no metadata.yaml" in rv.reasons
    assert "MCAP" in rv.describe() or "bytes" in rv.describe()
    # the figures still come out of what was recovered
    F.make_figures(run, tmp_path / "figs", ["vertical"])
    assert (tmp_path / "figs" / "vertical.png").stat().st_size > 10_000


def test_truncated_mcap_keeps_metadata_count(tmp_path: Path, syn_bag) -> None:
    src, rec = syn_bag
    d = tmp_path / "cut"
    shutil.copytree(src, d)
    mcap = next(d.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 3])
    with pytest.warns(TruncatedBagWarning, match=r"of \d+ in metadata.yaml"):
        run = load_run(d)
    # + the drawing topics: model and fixed frames once, /tf and markers per 10 ms slot
    slots = len(np.unique(hbag.stamps_ns(rec.t) // frames.VIZ_PERIOD_NS))
    assert run.recovery.expected_messages == 7 * N + 4 + 2 + 2 * slots


def test_truncated_to_nothing_is_empty(tmp_path: Path, syn_bag) -> None:
    src, _ = syn_bag
    data = next(src.glob("*.mcap")).read_bytes()
    for size, exc in ((0, EmptyBagError), (30, EmptyBagError), (5, BagError)):
        f = tmp_path / f"c{size}.mcap"
        f.write_bytes(data[:size])
        with pytest.raises(exc):
            load_run(f)


# ------------------------------------------------------------------------ errors
def _partial_bag(path: Path, topics: dict[str, str], n: int = 10) -> None:
    """A bag with the given topic -> type, each holding n messages (or none if n = 0)."""
    from rosbags.rosbag2 import Writer

    rec = synthetic()
    with Writer(path, version=Writer.VERSION_LATEST) as w:
        for topic, typ in topics.items():
            conn = w.add_connection(cv.resolve(topic), typ, typestore=TS)
            for i in range(n):
                msgs = dict(_msgs_like_ros2_record(rec, i, False))
                if topic in msgs and cv.TOPIC_TYPES[topic] == typ:
                    raw = TS.serialize_cdr(msgs[topic], typ)
                else:
                    raw = TS.serialize_cdr(TS.types["std_msgs/msg/Bool"](data=True),
                                           "std_msgs/msg/Bool")
                w.write(conn, i * 1_000_000, raw)


OURS = {t: cv.TOPIC_TYPES[t] for t in (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_CONTACT,
                                       cv.TOPIC_FOOT)}


def test_missing_topic(tmp_path: Path) -> None:
    topics = {k: v for k, v in OURS.items() if k != cv.TOPIC_CONTACT}
    _partial_bag(tmp_path / "b", topics)
    with pytest.raises(MissingTopicError, match="/hopper/contact") as err:
        load_run(tmp_path / "b")
    assert err.value.topic == cv.resolve(cv.TOPIC_CONTACT)      # the name the bag would have
    assert cv.resolve(cv.TOPIC_ODOM) in err.value.present


def test_topic_without_messages_is_missing(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    _partial_bag(tmp_path / "b", {k: v for k, v in OURS.items() if k != cv.TOPIC_FOOT})
    # add /hopper/foot declared but empty: write a second bag with an empty connection
    with Writer(tmp_path / "c", version=Writer.VERSION_LATEST) as w:
        w.add_connection(cv.resolve(cv.TOPIC_FOOT), OURS[cv.TOPIC_FOOT], typestore=TS)
        conn = w.add_connection(cv.resolve(cv.TOPIC_ODOM), OURS[cv.TOPIC_ODOM], typestore=TS)
        rec = synthetic()
        w.write(conn, 0, TS.serialize_cdr(dict(_msgs_like_ros2_record(rec, 0, False))[
            cv.TOPIC_ODOM], OURS[cv.TOPIC_ODOM]))
    with pytest.raises(MissingTopicError):
        load_run(tmp_path / "c")


def test_empty_bag(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "e", version=Writer.VERSION_LATEST) as w:
        for topic, typ in OURS.items():
            w.add_connection(cv.resolve(topic), typ, typestore=TS)
    with pytest.raises(EmptyBagError, match="no messages"):
        load_run(tmp_path / "e")


def test_wrong_type(tmp_path: Path) -> None:
    _partial_bag(tmp_path / "w", {**OURS, cv.TOPIC_CONTACT: "std_msgs/msg/Bool"})
    with pytest.raises(WrongTypeError, match="std_msgs/msg/Bool") as err:
        load_run(tmp_path / "w")
    assert err.value.expected == "std_msgs/msg/UInt8"


def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagNotFoundError):
        load_run(tmp_path / "nope")
    (tmp_path / "d").mkdir()
    with pytest.raises(BagNotFoundError, match="no .mcap or .db3"):
        load_run(tmp_path / "d")
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="bad magic"):
        load_run(tmp_path / "x.mcap")


# ----------------------------------------------------------- scenario bags, figures
#: scenario -> shortened duration [s] (keeps each figure's point: steps, pumping, running)
SCENARIOS = {"fig2": 10.0, "fig5": 20.0, "fig10": 8.0, "fig11": 20.0, "fig13": 20.0}
FIG_OF = {"fig2": ["vertical", "phase", "energy"], "fig5": ["vertical"],
          "fig10": ["horizontal", "cartoon"], "fig11": ["horizontal"], "fig13": ["horizontal"]}


@pytest.fixture(scope="module")
def scenario_bags(tmp_path_factory) -> dict[str, Path]:
    out = {}
    root = tmp_path_factory.mktemp("scenarios")
    for name, duration in SCENARIOS.items():
        sc = scenario.load(name)
        sc.duration = duration
        sc.schedule = [e for e in sc.schedule if e.t <= duration]
        res = runner.run(sc)
        out[name] = root / name
        runner.write_bag(res, out[name])
    return out


def reference_arrays(path: Path) -> dict[str, np.ndarray]:
    """What the bag holds, read with the slow reference reader (hopper_sim.run.bag)."""
    cols: dict[str, list] = {k: [] for k in ("t", "x2", "y2", "th2", "vx", "vz", "hip", "w",
                                             "chi", "x0", "y0")}
    odom, js = cv.resolve(cv.TOPIC_ODOM), cv.resolve(cv.TOPIC_JOINT_STATES)
    for topic, _, msg in hbag.read_messages(path, [odom, js, cv.resolve(cv.TOPIC_FOOT)]):
        if topic == odom:
            cols["t"].append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
            cols["x2"].append(p.x)
            cols["y2"].append(p.z)
            cols["th2"].append(2 * math.atan2(q.y, q.w))
            cols["vx"].append(v.x)
            cols["vz"].append(v.z)
        elif topic == js:
            idx = {n: k for k, n in enumerate(msg.name)}
            cols["hip"].append(msg.position[idx["hip"]])
            cols["w"].append(msg.position[idx["leg"]])
            cols["chi"].append(msg.position[idx["leg_actuator"]])
        else:
            cols["x0"].append(msg.point.x)
            cols["y0"].append(msg.point.z)
    a = {k: np.array(v) for k, v in cols.items()}
    a["th1"] = a["th2"] + a["hip"]
    c, s = np.cos(a["th2"]), np.sin(a["th2"])
    a["dx2"] = c * a["vx"] + s * a["vz"]
    a["hip_y"] = a["y0"] + a["w"] * np.cos(a["th1"])
    a["hip_x"] = a["x0"] + a["w"] * np.sin(a["th1"])
    return a


def assert_png_ok(path: Path, min_bytes: int = 15_000) -> None:
    assert path.exists() and path.stat().st_size > min_bytes, path
    img = np.asarray(PIL.open(path).convert("L"), float)
    assert img.shape[0] > 200 and img.shape[1] > 300
    assert img.std() > 10.0, f"{path} looks blank"
    assert (img < 128).mean() > 0.005, f"{path} has almost no ink"


def line_data(ax, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
    ln = ax.lines[k]
    return np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_figures_match_bag(tmp_path: Path, scenario_bags, name: str) -> None:
    path = scenario_bags[name]
    run = load_run(path)
    ref = reference_arrays(path)
    np.testing.assert_allclose(run.t, ref["t"], atol=1e-12)
    files = F.make_figures(run, tmp_path, FIG_OF[name])
    for fig_name in FIG_OF[name]:
        assert_png_ok(files[fig_name][0])
        fig = F.figure_for(run, fig_name)
        axes = fig.axes
        if fig_name == "vertical":
            for ax, key in zip(axes, ("hip_y", "y0", "chi")):
                x, y = line_data(ax)
                np.testing.assert_allclose(x, ref["t"], atol=1e-12)
                np.testing.assert_allclose(y, ref[key], atol=1e-12)
            if name == "fig5":   # the height steps are drawn stippled on the foot panel
                _, sp = line_data(axes[1], 1)
                assert len(set(np.round(sp, 6))) >= 3
        elif fig_name == "horizontal":
            for ax, key in zip(axes, ("x2", "dx2", "th2", "th1")):
                x, y = line_data(ax)
                np.testing.assert_allclose(x, ref["t"], atol=1e-12)
                np.testing.assert_allclose(y, ref[key], atol=1e-12)
            _, sp = line_data(axes[1], 1)                 # the desired speed, stippled
            wanted = [v for _, k, v in run.setpoints if k == "speed"]
            assert set(np.unique(sp)) == set(wanted)
        elif fig_name == "phase":
            x, y = line_data(axes[0])
            sl = slice(len(ref["t"]) - len(x), None)
            np.testing.assert_allclose(y, ref["y2"][sl], atol=1e-12)
            assert ref["t"][sl][0] == pytest.approx(ref["t"][-1] - 2.0, abs=1.5e-3)
            labels = {ln.get_label() for ln in axes[0].lines}
            assert {"TOUCHDOWN", "BOTTOM", "LIFT-OFF", "TOP"} <= labels
        elif fig_name == "energy":
            model = load_model()
            lines = axes[0].lines
            t, total = line_data(axes[0], 0)
            parts = [line_data(axes[0], k)[1] for k in (1, 2, 3)]
            np.testing.assert_allclose(total, sum(parts), rtol=1e-12)
            tops = run.events.times("top")
            assert t[0] == tops[-3] and t[-1] == tops[-1]          # two strides, TOP to TOP
            # gravitational part straight from the bag: g (M1 y1 + M2 y2)
            i = np.searchsorted(ref["t"], t)
            y1 = ref["y0"][i] + model.r1 * np.cos(ref["th1"][i])
            np.testing.assert_allclose(parts[1], model.g * (model.M1 * y1 + model.M2 *
                                                             ref["y2"][i]), rtol=1e-9)
            ev = np.concatenate([run.events.times("touchdown"), run.events.times("liftoff")])
            n_ev = int(((ev >= t[0]) & (ev <= t[-1])).sum())
            assert n_ev == 4 and len(lines) == 4 + n_ev           # + the dotted event lines
            assert {tuple(ln.get_xdata()) for ln in lines[4:]} == {(x, x) for x in ev
                                                                   if t[0] <= x <= t[-1]}
        elif fig_name == "cartoon":
            x, y = line_data(axes[0], 0)
            every = F._every(ref["t"], 0.02)
            np.testing.assert_allclose(x, ref["hip_x"][every], atol=1e-12)
            np.testing.assert_allclose(y, ref["hip_y"][every], atol=1e-12)
            sticks = F._every(ref["t"], 0.6)
            assert len(axes[0].lines) == 2 + 2 * len(sticks) + 1     # + the ground line
            for k, i in enumerate(sticks):                            # leg: foot -> hip
                lx, ly = line_data(axes[0], 2 + 2 * k)
                assert (lx[0], ly[0]) == pytest.approx((ref["x0"][i], ref["y0"][i]), abs=1e-12)
                bx, by = line_data(axes[0], 3 + 2 * k)                # body: hip -> CG
                assert (bx[1], by[1]) == pytest.approx((ref["x2"][i], ref["y2"][i]), abs=1e-12)


def test_energy_matches_vertical_energy_in_vertical_hopping(scenario_bags) -> None:
    """Fig. 4's parts (physics.sim.energy_parts) sum to eq. 7 (energy.vertical_energy) in stance."""
    run = load_run(scenario_bags["fig2"])
    model = load_model()
    sl = slice(8000, 8800)
    es = energy_series(run, model, sl)
    idx = np.arange(8000, 8800)
    stance = run.contact[idx] == 1
    spring = (model.k0 - run.w[idx] + run.chi[idx]) > 0
    ev = vertical_energy_at(run, idx, model)
    ok = stance & spring
    assert ok.sum() > 100
    np.testing.assert_allclose(es.total[ok], ev[ok], rtol=1e-9)


def test_animation(tmp_path: Path, scenario_bags) -> None:
    run = load_run(scenario_bags["fig10"])
    files = F.animate(run, tmp_path / "anim", t0=3.0, t1=3.5, fps=10)
    gif = files[0]
    assert gif.suffix == ".gif" and gif.exists()
    im = PIL.open(gif)
    assert im.n_frames == 6
    assert np.asarray(im.convert("L"), float).std() > 5


def test_resolve_names() -> None:
    assert F.resolve_names("fig2,fig3,fig11") == ["vertical", "phase", "horizontal"]
    assert F.resolve_names("all") == list(F.FIGURES)
    with pytest.raises(ValueError, match="unknown figure"):
        F.resolve_names("fig99")


# ---------------------------------------------------------------------------- CLI
def test_cli_analyze_and_compare(tmp_path: Path, scenario_bags, capsys) -> None:
    from hopper_sim.app.cli import main

    out = tmp_path / "an"
    assert main(["analyze", str(scenario_bags["fig11"]), "--out", str(out),
                 "--figures", "fig11,fig3", "--svg"]) == 0
    captured = capsys.readouterr()
    assert "setpoint plateaus" in captured.out and "figure horizontal" in captured.err
    for f in ("index.html", "horizontal.png", "horizontal.svg", "phase.png", "hops.csv",
              "plateaus.csv", "metrics.json"):
        assert (out / f).exists(), f
    page = (out / "index.html").read_text()
    assert "horizontal.png" in page and "<table>" in page
    doc = json.loads((out / "metrics.json").read_text())
    assert [p["speed_setpoint"] for p in doc["plateaus"]] == [0.0, 1.0, 2.0]

    cmp_out = tmp_path / "cmp"
    assert main(["compare", str(scenario_bags["fig11"]), str(scenario_bags["fig13"]),
                 "--out", str(cmp_out), "--labels", "Method 2,Method 3", "--quiet"]) == 0
    for f in ("compare.html", "compare_horizontal.png", "compare_vertical.png", "compare.json"):
        assert (cmp_out / f).exists(), f
    assert_png_ok(cmp_out / "compare_horizontal.png")
    doc = json.loads((cmp_out / "compare.json").read_text())
    assert set(doc["summary"]) == {"Method 2", "Method 3"}

    assert main(["analyze", str(tmp_path / "missing"), "--quiet"]) == 2
    assert "no such bag" in capsys.readouterr().err


def test_first_sample_of_a_stamp_counts() -> None:
    """A state's command is the first one stamped with it: the sim ignores repeats (the
    controller's watchdog re-sends its safe output with the last state's stamp)."""
    from hopper_sim.analysis.load import _on_base
    t = np.array([0.0, 0.001, 0.002, 0.003])
    src = np.array([0.0, 0.001, 0.001, 0.001, 0.002, 0.003])
    vals = np.array([10.0, 11.0, 0.0, 0.0, 12.0, 13.0])   # 0.0: the repeats
    for hold in (False, True):
        np.testing.assert_array_equal(_on_base(t, src, vals, hold), [10.0, 11.0, 12.0, 13.0])


def test_bag_format_names_the_hip_effort_sign(tmp_path: Path, syn_bag) -> None:
    """Our bags say their format; the same messages read as format 1 flip tau's sign; a
    format this version does not know is refused, naming it."""
    from hopper_sim.run.errors import BagError

    syn_bag, _ = syn_bag
    ours = load_run(syn_bag)
    assert np.abs(ours.tau).max() > 0.1 and np.abs(ours.cmd_tau).max() > 0.1
    for fmt, sign in ((1, -1.0), (99, None)):
        copy = tmp_path / f"fmt{fmt}"
        shutil.copytree(syn_bag, copy)
        meta = copy / "metadata.yaml"
        text = meta.read_text()
        key = f"{cv.BAG_FORMAT_KEY}: '{cv.BAG_FORMAT}'"
        assert key in text, text
        meta.write_text(text.replace(key, f"{cv.BAG_FORMAT_KEY}: '{fmt}'"))
        if sign is None:
            with pytest.raises(BagError, match=f"bag format '{fmt}'"):
                load_run(copy)
            continue
        old = load_run(copy)
        np.testing.assert_array_equal(old.tau, sign * ours.tau)
        np.testing.assert_array_equal(old.cmd_tau, sign * ours.cmd_tau)
