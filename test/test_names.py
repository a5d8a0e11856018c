"""Topic and service names (hopper_sim.model.conventions): relative, resolved in a namespace.

Checked without ROS: the table's names, ROS's expansion rules as conventions
implements them (and, where rclpy is installed, against rclpy's own resolution),
and the way back from a name in a bag to the table's name.
"""
import pytest

from hopper_sim.model import conventions as cv

TOPICS = {k: v for k, v in vars(cv).items() if k.startswith("TOPIC_") and isinstance(v, str)}
#: global by ROS convention (diagnostic_aggregator listens on /diagnostics; one tf tree)
GLOBAL = {"TOPIC_DIAGNOSTICS", "TOPIC_TF", "TOPIC_TF_STATIC"}


def test_the_table_is_relative_but_for_the_global_topics():
    for key, name in TOPICS.items():
        assert name.startswith("/") == (key in GLOBAL), (key, name)
        assert "~" not in name and "//" not in name and not name.endswith("/")
    assert set(cv.TOPIC_TYPES) <= set(TOPICS.values())
    for srv in (cv.SRV_PAUSE, cv.SRV_RESET, cv.SRV_RESET_ESTOP):
        assert srv.startswith("~/")                      # node-private
    # at the root every name is what it was before names became relative
    assert cv.resolve(cv.TOPIC_ODOM) == "/odom"
    assert cv.resolve(cv.TOPIC_CLOCK) == "/clock" == cv.GLOBAL_CLOCK
    assert cv.resolve(cv.TOPIC_FOOT_WRENCH) == "/hopper/foot/wrench"


@pytest.mark.parametrize("ns,want", [("", "/"), ("/", "/"), ("a", "/a"), ("/a/", "/a"),
                                     ("a/b_2", "/a/b_2"), ("_x", "/_x")])
def test_namespaces_normalized(ns, want):
    assert cv.normalize_namespace(ns) == want


@pytest.mark.parametrize("bad", ["1a", "a//b", "a b", "a-b", "ä", "a/2"])
def test_bad_namespaces_refused(bad):
    with pytest.raises(ValueError, match="not a ROS namespace"):
        cv.normalize_namespace(bad)


def test_resolve_and_back():
    known = cv.TOPIC_TYPES
    for ns in ("/", "/a", "/a/b"):
        for rel in known:
            name = cv.resolve(rel, ns)
            assert cv.relative(name, known) == (ns if not rel.startswith("/") else "/", rel)
    assert cv.resolve(cv.TOPIC_DIAGNOSTICS, "/a") == "/diagnostics"   # absolute stays
    # the longest tail wins: /hopper/foot/wrench is not /hopper/foot in namespace .../
    assert cv.relative("/a/hopper/foot/wrench", known) == ("/a", cv.TOPIC_FOOT_WRENCH)
    assert cv.relative("/a/hopper/foot", known) == ("/a", cv.TOPIC_FOOT)
    assert cv.relative("odom", known) == ("/", cv.TOPIC_ODOM)       # written without /
    assert cv.relative("/rosout", known) is None
    assert cv.relative("/a/xodom", known) is None                    # a token, not a suffix
    assert cv.relative("/1a/odom", known) is None                    # no valid namespace
    assert cv.private(cv.SRV_PAUSE, "sim") == "sim/pause"


def test_rclpy_resolves_as_conventions_does(monkeypatch):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    # name resolution only: a domain outside the DDS tests' 110..229, this host only
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=231, args=["x", "--ros-args", "-r", "__ns:=/a/b",
                                                 "-r", "/clock:=clock"])
    try:
        node = rclpy.create_node("sim", context=ctx, start_parameter_services=False)
        for rel in (*cv.TOPIC_TYPES, cv.TOPIC_CLOCK, cv.TOPIC_PUSH, cv.TOPIC_MARKERS):
            assert node.resolve_topic_name(rel) == cv.resolve(rel, "/a/b"), rel
        # the remap every node of the suite gets: rclpy's time source, subscribed to the
        # absolute /clock, follows the namespace's own clock
        assert node.resolve_topic_name(cv.GLOBAL_CLOCK) == "/a/b/clock"
        assert node.resolve_service_name(cv.SRV_PAUSE) == "/a/b/sim/pause"
        assert node.resolve_service_name(cv.private(cv.SRV_PAUSE, "sim")) == "/a/b/sim/pause"
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
