"""The robot model and what bags carry to draw it: URDF, /tf, /tf_static, markers, metadata.

Acceptance (issue 13): the URDF read back from a bag parses with a URDF library
(yourdfpy), its moving joints are the /joint_states joints, and its forward
kinematics with the recorded joint positions and the /odom pose put the foot on
/hopper/foot to 1e-9 m.
"""
from __future__ import annotations

import io
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import yaml
import yourdfpy
from rosbags.rosbag2 import Reader

from hopper_sim.model import conventions as cv
from hopper_sim.model import urdf
from hopper_sim.model.params import ModelParams, ParameterError, SimParams, default_config_dir
from hopper_sim.run import bag, frames, runner, wire
from hopper_sim.run.scenario import load, load_params

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "urdf" / "hopper.urdf"
FK_TOL = 1e-9   # m: the acceptance bound; float64 FK of ~1 m lengths errs by ~1e-15


def _config_sim() -> SimParams:
    return load_params(default_config_dir() / "hopper.yaml")[0]


def _robot(text: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)


# ------------------------------------------------------------------------ the model
def test_shipped_urdf_is_the_generated_one() -> None:
    assert SHIPPED.read_text() == urdf.robot_urdf(_config_sim()), \
        "urdf/hopper.urdf is stale: regenerate it with `hopper urdf -o urdf/hopper.urdf`"


def test_urdf_carries_the_params_file_model() -> None:
    """Masses, inertias and lengths are config/hopper.yaml's (read here from the YAML
    itself, not through the generator's inputs)."""
    raw = yaml.safe_load((default_config_dir() / "hopper.yaml").read_text())
    m = raw["/**"]["ros__parameters"]["model"]
    robot = _robot(SHIPPED.read_text())
    links = robot.link_map
    assert links[cv.FRAME_BASE].inertial.mass == m["M2"]
    assert links[cv.FRAME_LEG].inertial.mass == m["M1"]
    assert links[cv.FRAME_BASE].inertial.inertia[1, 1] == m["I2"]
    assert links[cv.FRAME_LEG].inertial.inertia[1, 1] == m["I1"]
    hip, leg = robot.joint_map[cv.JOINT_HIP], robot.joint_map[cv.JOINT_LEG]
    foot = robot.joint_map[cv.JOINT_FOOT]
    assert hip.origin[2, 3] == -m["r2"]           # the hip r2 below the body CG
    assert leg.origin[2, 3] == m["r1"] and foot.origin[2, 3] == -m["r1"]
    act = raw["/**"]["ros__parameters"]["actuator"]
    assert leg.limit.upper == m["k0"] + act["chi_max"]      # the stop (eq. 45)
    a = robot.joint_map[cv.JOINT_LEG_ACTUATOR]
    assert (a.limit.lower, a.limit.upper) == (act["chi_min"], act["chi_max"])
    assert hip.limit.effort == act["tau_max"]
    assert hip.type == "revolute" and leg.type == a.type == "prismatic"
    assert foot.type == "fixed"
    assert robot.actuated_joint_names == list(cv.JOINT_NAMES)


def test_urdf_also_parses_with_urdf_parser_py() -> None:
    from urdf_parser_py.urdf import URDF
    robot = URDF.from_xml_string(SHIPPED.read_text())
    assert {j.name for j in robot.joints if j.type != "fixed"} == set(cv.JOINT_NAMES)
    assert robot.get_root() == cv.FRAME_BASE


@pytest.mark.parametrize("r1, k0", [(1.5, 1.0), (-0.1, 1.0)])
def test_a_model_that_cannot_be_drawn_is_refused(r1: float, k0: float) -> None:
    # ModelParams refuses it on its own ...
    with pytest.raises(ParameterError, match="r1"):
        ModelParams(r1=r1, k0=k0)
    # ... and the generator does not rely on that: anything shaped like the parameters
    sim = SimParams()
    odd = types.SimpleNamespace(model=types.SimpleNamespace(**{**sim.model.as_dict(),
                                                               "r1": r1, "k0": k0}),
                                actuator=sim.actuator, integrator=sim.integrator)
    with pytest.raises(urdf.GeometryError, match=r"model\.r1 = .* cannot be drawn"):
        urdf.robot_urdf(odd)


def test_hopper_urdf_cli(tmp_path: Path) -> None:
    out = tmp_path / "h.urdf"
    env_py = [sys.executable, "-m", "hopper_sim.app.cli", "urdf"]
    proc = subprocess.run(env_py + ["-o", str(out)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() == SHIPPED.read_text()
    bad = subprocess.run(env_py + ["--set", "model.r1=1.5"], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert bad.returncode == 2 and "r1" in bad.stderr and "Traceback" not in bad.stderr


def test_planar_pose_algebra_is_forward_kinematics() -> None:
    """urdf.compose over the joints equals Fig. 1's positions (kinematics.py)."""
    from hopper_sim.model import kinematics as kin
    sim = SimParams()
    fr = frames.Frames(urdf.joints(sim))
    rng = np.random.default_rng(3)
    th1, th2 = rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50)
    w, x0, y0 = rng.uniform(0.5, 1.2, 50), rng.uniform(-3, 3, 50), rng.uniform(-0.1, 1, 50)
    x2, y2 = kin.body_cg(x0, y0, th1, th2, w, sim.model)
    js = {"hip": th1 - th2, "w": w, "chi": np.full(50, 0.1)}
    odom = {"x2": x2, "z2": y2, "qy": np.sin(th2 / 2), "qw": np.cos(th2 / 2)}
    world = fr.world(js, odom)
    hx, hy = kin.hip(x0, y0, th1, w)
    np.testing.assert_allclose(world[cv.FRAME_HIP][0], hx, atol=1e-12)
    np.testing.assert_allclose(world[cv.FRAME_HIP][1], hy, atol=1e-12)
    np.testing.assert_allclose(world[cv.FRAME_FOOT][0], x0, atol=1e-12)
    np.testing.assert_allclose(world[cv.FRAME_FOOT][1], y0, atol=1e-12)
    lx, ly = kin.leg_cg(x0, y0, th1, sim.model)
    np.testing.assert_allclose(world[cv.FRAME_LEG][0], lx, atol=1e-12)
    np.testing.assert_allclose(world[cv.FRAME_LEG][1], ly, atol=1e-12)
    # the pitch of the leg frames is theta1
    pitch = 2 * np.arctan2(world[cv.FRAME_LEG][2], world[cv.FRAME_LEG][3])
    np.testing.assert_allclose(pitch, th1, atol=1e-12)


def test_cg_print_streamed_equals_scalar() -> None:
    """The bag writer's chunked CG print equals the one-state-at-a-time rule."""
    rng = np.random.default_rng(5)
    contact = np.repeat(rng.integers(0, 2, 40), rng.integers(1, 30, 40))
    x2 = np.cumsum(rng.uniform(0, 0.01, len(contact)))
    one = frames.CgPrint()
    ref = np.array([one.update(float(x), bool(c)) for x, c in zip(x2, contact)])
    cuts = np.sort(rng.choice(np.arange(1, len(x2)), 12, replace=False))
    many = frames.CgPrint()
    parts = [many.columns(x2[a:b], contact[a:b])
             for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(x2)])]
    got = np.column_stack([np.concatenate([p[0] for p in parts]),
                           np.concatenate([p[1] for p in parts])])
    assert (got == ref).all()
    # the rule itself: after a stance, the print spans x2 at touchdown to x2 at lift-off
    td = int(np.argmax(contact == 1))
    lo = td + int(np.argmax(contact[td:] == 0))
    assert tuple(ref[lo]) == (x2[td], x2[lo])


# ------------------------------------------------------------ a headless run's bag
@pytest.fixture(scope="module")
def headless_bag(tmp_path_factory):
    sc = load("fig11")
    sc.duration = 1.5
    sc.schedule = [e for e in sc.schedule if e.t <= sc.duration]
    run = runner.run(sc)
    path = tmp_path_factory.mktemp("viz") / "bag"
    runner.write_bag(run, path)
    return path, run, sc


_ALL = {**cv.TOPIC_TYPES, **cv.VIZ_TOPIC_TYPES}


def _table_name(topic: str) -> str:
    """A bag's (resolved, root-namespace) name as the conventions table writes it."""
    got = cv.relative(topic, _ALL)
    assert got is not None and got[0] == "/", topic
    return got[1]


def _by_topic(path: Path) -> dict[str, list]:
    """The bag's messages by the table's names (/odom -> odom)."""
    out: dict[str, list] = {}
    for topic, t_ns, msg in bag.read_messages(path):
        out.setdefault(_table_name(topic), []).append((t_ns, msg))
    return out


def check_drawable_bag(path: Path, expect_markers: bool = True) -> int:
    """The acceptance checks on any hopper bag; returns the number of /tf messages checked."""
    msgs = _by_topic(path)
    for topic in cv.VIZ_TOPIC_TYPES:
        assert topic in msgs, f"{topic} missing from {path}"
    (desc_ns, desc), = msgs[cv.TOPIC_ROBOT_DESCRIPTION]
    robot = _robot(desc.data)
    js = dict(msgs[cv.TOPIC_JOINT_STATES])
    odom = dict(msgs[cv.TOPIC_ODOM])
    foot = dict(msgs[cv.TOPIC_FOOT])
    names = {tuple(m.name) for m in js.values()}
    assert names == {tuple(robot.actuated_joint_names)}, "URDF joints != /joint_states names"
    (_, static), = msgs[cv.TOPIC_TF_STATIC]
    (st,) = static.transforms
    assert (st.header.frame_id, st.child_frame_id) == (cv.FRAME_LEG, cv.FRAME_FOOT)
    fixed = robot.get_transform(cv.FRAME_FOOT, cv.FRAME_LEG)
    assert abs(st.transform.translation.z - fixed[2, 3]) <= FK_TOL
    tfs = msgs[cv.TOPIC_TF]
    assert tfs, "no /tf"
    stamps = [t for t, _ in tfs]
    # the first state of each 10 ms slot has its frames (where the bag has the state)
    slots = {}
    for t in sorted(js):
        slots.setdefault(t // frames.VIZ_PERIOD_NS, t)
    assert set(stamps) <= set(js)
    assert len(stamps) >= 0.9 * len(slots) and set(stamps) <= set(slots.values())
    checked = 0
    for t_ns, tf in tfs[:: max(1, len(tfs) // 60)]:
        j, o, f = js[t_ns], odom[t_ns], foot[t_ns]
        robot.update_cfg(dict(zip(j.name, j.position.tolist())))
        p, q = o.pose.pose.position, o.pose.pose.orientation
        th2 = 2 * np.arctan2(q.y, q.w)
        c, s = np.cos(th2), np.sin(th2)
        base = np.array([[c, 0, s, p.x], [0, 1, 0, p.y], [-s, 0, c, p.z], [0, 0, 0, 1]])
        foot_w = base @ robot.get_transform(cv.FRAME_FOOT, cv.FRAME_BASE)
        err = np.abs(foot_w[:3, 3] - [f.point.x, f.point.y, f.point.z]).max()
        assert err <= FK_TOL, f"FK foot off /hopper/foot by {err} m at t = {t_ns} ns"
        # each /tf transform: the URDF's joint transform (or the odom pose), same stamp
        for tr in tf.transforms:
            assert tr.header.stamp.sec * cv.NS + tr.header.stamp.nanosec == t_ns
            parent, child = tr.header.frame_id, tr.child_frame_id
            want = base if parent == cv.FRAME_ODOM else robot.get_transform(child, parent)
            v, r = tr.transform.translation, tr.transform.rotation
            assert np.abs(np.array([v.x, v.y, v.z]) - want[:3, 3]).max() <= FK_TOL
            pitch = 2 * np.arctan2(r.y, r.w)
            assert (r.x, r.z) == (0.0, 0.0)
            assert abs(np.cos(pitch) - want[0, 0]) <= FK_TOL
            assert abs(np.sin(pitch) - want[0, 2]) <= FK_TOL
        checked += 1
    if expect_markers:
        mk = dict(msgs[cv.TOPIC_MARKERS])
        assert set(mk) == set(stamps)
        for t_ns in stamps[:: max(1, len(stamps) // 30)]:
            parts = {m.id: m for m in mk[t_ns].markers}
            assert len(parts) == len(wire.MARKER_PARTS)
            f, o = foot[t_ns], odom[t_ns]
            fm = parts[2].pose.position
            assert abs(fm.x - f.point.x) <= FK_TOL and abs(fm.z - f.point.z) <= FK_TOL
            bm = parts[0].pose
            assert (bm.position.x, bm.position.z) == (o.pose.pose.position.x,
                                                      o.pose.pose.position.z)
            assert all(m.header.frame_id == cv.FRAME_ODOM for m in parts.values())
    return checked


def test_headless_bag_draws_the_robot(headless_bag) -> None:
    path, run, _ = headless_bag
    assert check_drawable_bag(path) >= 50


def test_headless_bag_cg_print_marker(headless_bag) -> None:
    """The CG print marker spans x2 at the last touchdown to x2 at the next lift-off."""
    path, run, _ = headless_bag
    mk = dict(_by_topic(path)[cv.TOPIC_MARKERS])
    ev = run.events
    td, lo = int(ev.touchdown[0]), int(ev.liftoff[0])
    ns = bag.stamps_ns(run.t)
    after = [t for t in sorted(mk) if ns[lo] <= t < (ns[int(ev.touchdown[1])]
                                                     if len(ev.touchdown) > 1 else ns[-1] + 1)]
    assert after, "no drawn state between the first lift-off and the next touchdown"
    for t in after:
        cg = mk[t].markers[3]
        assert (cg.points[0].x, cg.points[1].x) == (run.x2[td], run.x2[lo])
        assert cg.points[0].z == cg.points[1].z == 0.0


def test_headless_bag_metadata(headless_bag) -> None:
    path, run, sc = headless_bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    import hopper_sim
    assert meta["custom_data"] == {"hopper_sim.scenario": "fig11",
                                   "hopper_sim.params_digest": bag.params_digest(sc),
                                   "hopper_sim.version": hopper_sim.__version__,
                                   cv.BAG_FORMAT_KEY: str(cv.BAG_FORMAT)}
    assert len(meta["custom_data"]["hopper_sim.params_digest"]) == 64
    for entry in meta["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        (q,) = tm["offered_qos_profiles"]
        spec = cv.OFFERED_QOS[_table_name(tm["name"])]
        assert (q["reliability"], q["durability"], q["depth"]) == (
            spec["reliability"], spec["durability"], spec["depth"]), tm["name"]
    with Reader(path) as reader:
        latched = {c.topic for c in reader.connections
                   if c.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"}
    assert latched == {cv.TOPIC_TF_STATIC, cv.resolve(cv.TOPIC_ROBOT_DESCRIPTION)}


def test_params_digest_tells_runs_apart() -> None:
    a, b = load("fig11"), load("fig11", {"model.K_L": 1100.0})
    assert bag.params_digest(a) == bag.params_digest(load("fig11"))
    assert bag.params_digest(a) != bag.params_digest(b)


# -------------------------------------------------------------- viewer configurations
def test_shipped_viewer_files_are_the_generated_ones() -> None:
    from hopper_sim.app import vizfiles
    for name, text in vizfiles.texts().items():
        assert (ROOT / "viz" / name).read_text() == text, \
            f"viz/{name} is stale: regenerate with python -m hopper_sim.app.vizfiles"


def test_viewer_files_name_what_is_served_and_recorded() -> None:
    """The layout's plots read the Foxglove server's plot fields; the 3D view and RViz2
    read the model, frames and markers of the bags and the live topics."""
    import json

    from hopper_sim.ros import viz_node
    layout = json.loads((ROOT / "viz" / "hopper.foxglove.json").read_text())
    panels = layout["configById"]
    paths = {p["value"] for c in panels.values() for p in c.get("paths", [])}
    assert paths == {f"{cv.FOXGLOVE_PLOT_CHANNEL}.{f}" for f in viz_node.PLOT_FIELDS
                     if f != "t"}
    urdf_layer = panels["3D!hopper"]["layers"]["urdf"]
    assert urdf_layer["topic"] == cv.resolve(cv.TOPIC_ROBOT_DESCRIPTION)
    rviz = yaml.safe_load((ROOT / "viz" / "hopper.rviz").read_text())
    vm = rviz["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == cv.FRAME_ODOM
    by_class = {d["Class"].split("/")[1]: d for d in vm["Displays"]}
    assert by_class["RobotModel"]["Description Topic"]["Value"] == \
        cv.resolve(cv.TOPIC_ROBOT_DESCRIPTION)
    assert by_class["RobotModel"]["Description Topic"]["Durability Policy"] == "Transient Local"
    assert by_class["MarkerArray"]["Topic"]["Value"] == cv.resolve(cv.TOPIC_MARKERS)


def test_recorder_rule_makes_the_headless_bytes(headless_bag) -> None:
    """frames.StateJoiner (the recorder's and the Foxglove server's path: one message at a
    time, the URDF as received) turns the run's sensor messages into the very /tf and
    marker bytes the headless writer put in the bag (its column path)."""
    path, run, _ = headless_bag
    with Reader(path) as reader:
        raw = {}
        for c, t, data in reader.messages():
            raw.setdefault(_table_name(c.topic), []).append((t, bytes(data)))
    (_, desc), = raw[cv.TOPIC_ROBOT_DESCRIPTION]
    fr = frames.Frames.from_urdf(wire.parse_robot_description(desc))
    joiner = frames.StateJoiner()
    rows = runner.record_rows(run, run.scenario.sim.model)
    tf, mk = [], []
    order = (cv.TOPIC_ODOM, cv.TOPIC_CONTACT, cv.TOPIC_JOINT_STATES)  # any arrival order
    for row in rows:
        ns = wire.row_stamp_ns(row)
        payloads = dict(zip((c.topic for c in wire.STATE), wire.state_payloads(row)))
        for topic in order:
            got = joiner.offer(topic, payloads[topic], ns)
            if got is not None:
                t, js, odom, contact, cg = got
                sec, nsec = divmod(t, cv.NS)
                tf.append((t, frames.pack(wire.TF, fr.tf(sec, nsec, js, odom))))
                mk.append((t, frames.pack(wire.MARKERS,
                                          fr.markers(sec, nsec, js, odom, contact, cg))))
    assert tf == raw[cv.TOPIC_TF]
    assert mk == raw[cv.TOPIC_MARKERS]
    assert frames.pack(wire.TF_STATIC, fr.tf_static(0, 0)) == raw[cv.TOPIC_TF_STATIC][0][1]
