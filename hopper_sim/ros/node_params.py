"""The nodes' own parameters: typed, bounded and documented like the model's (ParamGroup).

Every node parameter that is not a model, actuator, integrator, control, limits or
safety parameter is declared here, with its unit, its bounds and what it does.
A node validates its values on start (a bad one is a one-line error, exit 2) and
on every ``ros2 param set`` (refused with the reason), through the same
:class:`~hopper_sim.model.params.ParamGroup` checks: type, finiteness, bounds,
no subnormal floats.  Lower bounds are physical: a period, a rate or a duration
of a fraction of a tick is refused, not divided by.  No rclpy here: the nodes
convert, this module decides.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from hopper_control.params import ControllerParams
from hopper_control.safety import SafetyParams, SetpointLimits
from hopper_sim.model.params import (
    ActuatorParams,
    IntegratorParams,
    ModelParams,
    ParameterError,
    ParamGroup,
    param,
)

#: far beyond any run: 100 days of sim time (builtin_interfaces/Time holds int32 seconds)
_T_MAX = 1.0e7


def _off_or_at_least(name: str, value: float, least: float, unit: str = "s") -> None:
    if value != 0.0 and value < least:
        raise ParameterError(f"{name} = {value} {unit}: must be 0 (off) or >= {least} {unit}")


def node_names(value: str) -> frozenset[str]:
    """The node names of a ``subscriber_nodes`` value (comma-separated, empty: none)."""
    return frozenset(n.strip() for n in value.split(",") if n.strip())


def _check_node_name(field: str, value: str, path: bool = False) -> None:
    """``value`` is a ROS node name (rclpy's rules); ``path``: it may carry a namespace
    (``/ns/sim``, ``ns/sim``)."""
    from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    ns, _, base = value.rpartition("/") if path else ("", "", value)
    try:
        validate_node_name(base)
        if ns:
            validate_namespace(ns if ns.startswith("/") else "/" + ns)
    except (InvalidNodeNameException, InvalidNamespaceException) as exc:
        raise ParameterError(f"{field} = {value!r}: not a ROS node name "
                             f"({str(exc).splitlines()[0]})") from None


def _check_node_names(field: str, value: str) -> None:
    for n in node_names(value):
        _check_node_name(field, n)


def _subscriber_nodes():
    return param("", "-", "comma-separated names of nodes in this namespace: "
                 "wait_for_subscribers counts only their subscriptions, and waits "
                 "until every other discovered subscriber that can match has matched too "
                 "(empty: any matched subscription counts, so that an observer -- hopper "
                 "viz, ros2 topic echo -- can stand in for the recorder; hopper launch sets "
                 "it)", kind=str)


@dataclass(frozen=True)
class SimNodeParams(ParamGroup):
    """The ``sim`` node (see ``hopper_sim.ros.sim_node``)."""

    PREFIX = ""
    mode: str = param("realtime", "-", "realtime: paced to the wall clock at the integrator "
                      "rate; lockstep: state k+1 is computed when the command answering state "
                      "k arrives", kind=str, choices=("realtime", "lockstep"))
    scenario: str = param("", "-", "scenario name or file: its initial state and its set: "
                          "overrides", kind=str)
    duration: float = param(0.0, "s", "stop after this sim time (0: the scenario's, or never)",
                            lo=0.0, hi=_T_MAX)
    lockstep_timeout: float = param(5.0, "s", "lockstep: no answer for this long -> error, "
                                    "exit 3", lo=0.01, hi=3600.0)
    discovery_timeout: float = param(30.0, "s", "no controller matched or no word from it "
                                     "(lockstep), or none from the recorder, this long before "
                                     "the first state -> error, exit 3 (discovery on a loaded "
                                     "machine takes seconds)", lo=0.01, hi=3600.0)
    wait_for_subscribers: int = param(-1, "-", "before the first state, wait for this many "
                                      "matched subscriptions (-1: 1 in lockstep, 0 in "
                                      "realtime)", lo=-1, hi=100, kind=int)
    subscriber_nodes: str = _subscriber_nodes()
    start_delay: float = param(0.5, "s", "then wait this long (discovery completes both "
                               "directions of each link)", lo=0.0, hi=60.0)
    recorder: str = param("", "-", "name of the recorder node of this namespace: the first "
                          "state waits for its ~/recorded (it has matched our writers), and "
                          "lockstep keeps pace with it (empty: none)", kind=str)
    controller: str = param("", "-", "lockstep: name of the controller node of this "
                            "namespace: the first state waits for its ~/ready (its readers "
                            "have matched our writers; empty: none)", kind=str)
    recorder_lead: float = param(0.5, "s", "lockstep: run at most this far (sim time) ahead "
                                 "of the newest state the recorder has written",
                                 lo=0.001, hi=_T_MAX)
    start_paused: bool = param(False, "-", "wait for ~/pause(false) before the first state",
                               kind=bool)
    hold_at: float = param(0.0, "s", "hold before the first state due at this time until it "
                           "is moved on or ~/pause(false) (0: no hold)", lo=0.0, hi=_T_MAX)
    push_duration: float = param(0.1, "s", "how long a /hopper/push force acts", lo=0.001,
                                 hi=1.0)
    push_force_max: float = param(1000.0, "N", "largest |force| of a /hopper/push (clamped "
                                  "beyond, and counted): ten body weights", lo=0.0, hi=1.0e4)
    rt_priority: int = param(0, "-", "> 0: SCHED_RR (real-time) priority of the node's threads",
                             lo=0, hi=99, kind=int)
    publish_markers: bool = param(False, "-", "publish visualization_msgs/MarkerArray on "
                                  "/hopper/markers", kind=bool)
    marker_rate: float = param(30.0, "Hz", "marker rate", lo=0.1, hi=1000.0)
    stats_file: str = param("", "-", "write tick and latency statistics (JSON) here at exit",
                            kind=str)

    def check(self) -> None:
        _check_node_names("subscriber_nodes", self.subscriber_nodes)
        if self.recorder:
            _check_node_name("recorder", self.recorder)


@dataclass(frozen=True)
class ControllerNodeParams(ParamGroup):
    """The ``controller`` node (see ``hopper_sim.ros.controller_node``)."""

    PREFIX = ""
    scenario: str = param("", "-", "scenario name or file: its set: overrides", kind=str)
    cmd_vel_stamped: bool = param(True, "-", "/cmd_vel is TwistStamped (false: Twist)",
                                  kind=bool)
    wait_for_subscribers: int = param(1, "-", "hold the first answer until /hopper/command has "
                                      "this many matched subscriptions", lo=0, hi=100,
                                      kind=int)
    subscriber_nodes: str = _subscriber_nodes()
    rt_priority: int = param(0, "-", "> 0: SCHED_RR (real-time) priority of the node's threads",
                             lo=0, hi=99, kind=int)
    lockstep: bool = param(False, "-", "the sim waits for us: no state watchdog", kind=bool)

    def check(self) -> None:
        _check_node_names("subscriber_nodes", self.subscriber_nodes)


@dataclass(frozen=True)
class TeleopNodeParams(ParamGroup):
    """The ``teleop`` node (see ``hopper_sim.ros.teleop_node``)."""

    PREFIX = ""
    scenario: str = param("", "-", "play this scenario's schedule (empty: keyboard)", kind=str)
    lead: float = param(0.5, "s", "stamped setpoints are published this far ahead of due",
                        lo=0.0, hi=10.0)
    sync: bool = param(False, "-", "lockstep: hold the sim before each action", kind=bool)
    start_sim: bool = param(False, "-", "unpause the sim once everything is connected",
                            kind=bool)
    wait_for_subscribers: int = param(1, "-", "matched subscriptions to wait for per "
                                      "publisher", lo=0, hi=100, kind=int)
    subscriber_nodes: str = _subscriber_nodes()
    settle: float = param(0.5, "s", "then wait this long before starting", lo=0.0, hi=60.0)
    duration: float = param(0.0, "s", "end after this sim time (0: the scenario's)", lo=0.0,
                            hi=_T_MAX)
    sim_node: str = param("sim", "-", "name of the sim node (its parameter service)", kind=str)
    controller_node: str = param("controller", "-", "name of the controller node", kind=str)
    rt_priority: int = param(0, "-", "> 0: SCHED_RR (real-time) priority of the node's threads "
                             "(hopper launch: lockstep only)", lo=0, hi=99, kind=int)

    def check(self) -> None:
        for name in ("sim_node", "controller_node"):
            _check_node_name(name, getattr(self, name), path=True)
        _check_node_names("subscriber_nodes", self.subscriber_nodes)


@dataclass(frozen=True)
class RecordNodeParams(ParamGroup):
    """The ``record`` node (see ``hopper_sim.ros.record_node``)."""

    PREFIX = ""
    bag: str = param("", "-", "output bag directory (must not exist)", kind=str)
    storage: str = param("mcap", "-", "rosbag2 storage", kind=str, choices=("mcap", "sqlite3"))
    flush_period: float = param(0.1, "s", "close the chunk / commit this often, so a kill "
                                "loses at most this much (0: only at close)", lo=0.0, hi=60.0)
    scenario: str = param("", "-", "the run's scenario: its name and parameter digest go "
                          "into the bag's custom data", kind=str)
    rt_priority: int = param(0, "-", "> 0: SCHED_RR (real-time) priority of the node's threads "
                             "(hopper launch: lockstep only)", lo=0, hi=99, kind=int)
    nice: int = param(0, "-", "nice value of the thread that writes the bag (its DDS threads "
                      "keep theirs) until the stop, its teardown back at its own where "
                      "permitted; only for a sim that keeps pace with it (hopper launch: "
                      "19 in lockstep without rt_priority)", lo=0, hi=19, kind=int)

    def check(self) -> None:
        if not self.bag:
            raise ParameterError("bag: required (-p bag:=OUT)")
        _off_or_at_least("flush_period", self.flush_period, 0.01)


@dataclass(frozen=True)
class VizNodeParams(ParamGroup):
    """The ``viz`` node (see ``hopper_sim.ros.viz_node``)."""

    PREFIX = ""
    port: int = param(8765, "-", "Foxglove WebSocket port (0: any free one, logged)", lo=0,
                      hi=65535, kind=int)
    host: str = param("127.0.0.1", "-", "address to bind (0.0.0.0: every interface)", kind=str)
    latch_period: float = param(1.0, "s", "the model and fixed frames are sent again this "
                                "often (the protocol has no latching)", lo=0.1, hi=60.0)


#: node name -> its parameter group
NODE_GROUPS: dict[str, type[ParamGroup]] = {
    "sim": SimNodeParams, "controller": ControllerNodeParams, "teleop": TeleopNodeParams,
    "record": RecordNodeParams, "viz": VizNodeParams}

#: node name -> the shared groups it declares besides its own (model.*, control.*, ...)
NODE_SHARED_GROUPS: dict[str, tuple[type[ParamGroup], ...]] = {
    "sim": (ModelParams, ActuatorParams, IntegratorParams, SafetyParams),
    "controller": (ControllerParams, ModelParams, ActuatorParams, SetpointLimits,
                   SafetyParams),
    "teleop": (), "record": (), "viz": ()}

#: node name -> its parameters that are read only at start: declared read-only, so that
#: a change while running is refused (it would be ignored, or swap the run's mode)
NODE_READ_ONLY: dict[str, tuple[str, ...]] = {
    "sim": ("mode", "scenario", "wait_for_subscribers", "subscriber_nodes", "start_delay",
            "start_paused", "recorder", "recorder_lead", "controller",
            "rt_priority", "publish_markers"),
    # the /cmd_vel type, the watchdog's mode, the threads' priority
    "controller": ("scenario", "cmd_vel_stamped", "lockstep", "wait_for_subscribers",
                   "subscriber_nodes", "rt_priority"),
    "teleop": tuple(f.name for f in fields(TeleopNodeParams)),
    "record": ("bag", "storage", "flush_period", "topics", "scenario", "rt_priority", "nice"),
    "viz": ("port", "host", "latch_period")}
