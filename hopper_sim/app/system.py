"""The node suite, defined once: which nodes run, with which parameters and params file.

``hopper launch`` (hopper_sim.app.launcher) starts these as processes and
``ros2 launch hopper_sim hopper.launch.py`` builds its Node actions from them;
both take the same arguments (:class:`LaunchArgs`; the launch file declares
:data:`LAUNCH_ARGUMENTS`).  Plain data: no rclpy, no ``launch`` import.

With a scenario, the sim starts paused; teleop plays the scenario's schedule and
unpauses the sim once every link is matched, so a bag holds the run from t = 0.
In lockstep, teleop also holds the sim at each action (``sync``): the run
reproduces ``hopper run`` tick for tick.  Every publisher waits for its
controller-side subscriber and, when recording, the recorder's.

With no scenario (``scenario:=''``) the run is open-ended: the sim starts at once
(realtime unless ``mode`` says otherwise), from rest, hopping in place under the
params file's setpoints, until stopped; no script teleop runs -- steer it with
``ros2 topic pub cmd_vel ...`` or the keyboard teleop (:func:`keyboard_teleop`:
``ros2 run hopper_sim teleop`` in its own terminal, or ``hopper launch
--interactive``).

Names: every node runs in ``namespace`` (empty: the root) and resolves its
relative topic names there (hopper_sim.model.conventions); each gets the remap
``/clock:=clock``, so a use_sim_time node follows its own namespace's sim.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from hopper_sim.model import conventions as cv
from hopper_sim.model.params import default_config_dir
from hopper_sim.run.scenario import DEFAULT_PARAMS, params_path

MODES = ("lockstep", "realtime")
STORAGES = ("mcap", "sqlite3")
#: the node whose end ends the run: teleop finishes when sim time reaches the duration
ENDS_RUN = "teleop"
#: the suite's Fast DDS profile in config/ (a heartbeat every 100 ms: the file says why),
#: the variable through which Jazzy's Fast DDS 2.x reads it, and what else says the user
#: chose one: 3.x's variable and the working directory's default file
DDS_PROFILE = "fastdds.xml"
DDS_PROFILE_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
DDS_PROFILE_CHOSEN = (DDS_PROFILE_VAR, "FASTDDS_DEFAULT_PROFILES_FILE")
DDS_CWD_PROFILE = "DEFAULT_FASTRTPS_PROFILES.xml"
#: lockstep with a bag: the nice of the recorder's writing thread (RecordNodeParams.nice)
RECORDER_NICE = 19


def _arg(default: Any, doc: str) -> Any:
    """A LaunchArgs field that is also a ros2 launch argument, with its description."""
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class LaunchArgs:
    """What one run of the suite is: ``hopper launch`` options, ros2 launch arguments."""

    scenario: str = _arg("fig10", "scenario name (config/scenarios) or file (empty: no "
                         "script, the sim hops in place until stopped, steered by topics "
                         "or the keyboard teleop)")
    mode: str = _arg("", "lockstep (deterministic) or realtime (1 kHz wall clock); empty: "
                     "lockstep with a scenario, realtime without")
    bag: str = _arg("", "rosbag2 output directory (empty: no recording)")
    storage: str = _arg("mcap", "the bag's storage: mcap or sqlite3")
    params_file: str = _arg("", "ROS 2 params file for sim and controller (empty: the "
                            "scenario's own)")
    duration: float = _arg(0.0, "sim time to run [s] (0: the scenario's)")
    rt_priority: int = _arg(0, "SCHED_RR (real-time) priority of sim and controller, in "
                            "lockstep of every node (0: off)")
    publish_markers: bool = _arg(False, "visualization_msgs/MarkerArray on /hopper/markers")
    stats_file: str = _arg("", "the sim's tick statistics (JSON) at exit (empty: none)")
    namespace: str = _arg("", "ROS namespace of every node, e.g. hopper1 (empty: the root); "
                          "topics resolve in it: /hopper1/odom")
    #: nodes given use_sim_time (``hopper launch``: $HOPPER_SIM_TIME_NODES).  None needs
    #: it: the controller's time is the stamp of the state it answers, teleop follows
    #: /clock itself, the recorder stamps from headers; with it, rclpy's TimeSource adds
    #: a Python /clock callback per tick.
    sim_time_nodes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode and self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES} (or empty), got {self.mode!r}")
        cv.normalize_namespace(self.namespace)   # a bad one: ValueError naming it
        if self.storage not in STORAGES:
            raise ValueError(f"storage must be one of {STORAGES}, got {self.storage!r}")
        if not 0.0 <= self.duration < math.inf:
            raise ValueError(f"duration must be a finite number >= 0 s, got {self.duration!r}")

    @classmethod
    def from_strings(cls, values: Mapping[str, str]) -> LaunchArgs:
        """From launch-argument strings (ros2 launch): each converted to its field's type."""
        kinds = {f.name: f.type for f in fields(cls)}
        out: dict[str, Any] = {}
        for name, text in values.items():
            kind = kinds.get(name)
            if kind is None or name not in LAUNCH_ARGUMENTS:
                raise ValueError(f"unknown launch argument {name!r}; known: "
                                 f"{sorted(LAUNCH_ARGUMENTS)}")
            try:
                out[name] = _convert(kind, text)
            except ValueError as exc:
                raise ValueError(f"launch argument {name}: {exc}") from None
        return cls(**out)

    @property
    def run_mode(self) -> str:
        """The mode the nodes run in (``mode``, else by whether there is a scenario)."""
        return self.mode or ("lockstep" if self.scenario else "realtime")

    @property
    def ns(self) -> str:
        """The namespace as ROS writes it (``/`` for the root)."""
        return cv.normalize_namespace(self.namespace)


def _convert(kind: str, text: str) -> Any:
    if kind == "bool":
        low = text.strip().lower()
        if low not in ("true", "false"):
            raise ValueError(f"expected true or false, got {text!r}")
        return low == "true"
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    return text


#: ros2 launch arguments: name -> (default as launch writes it, description)
LAUNCH_ARGUMENTS: dict[str, tuple[str, str]] = {
    f.name: (str(f.default).lower() if f.type == "bool" else str(f.default), f.metadata["doc"])
    for f in fields(LaunchArgs) if "doc" in f.metadata}


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: a console script of setup.py and a ``hopper`` subcommand."""

    name: str                     #: node name, console script and ``hopper`` subcommand
    params: dict[str, Any]        #: ROS parameters (applied over the params file)
    params_file: str | None = None  #: the ROS 2 params file it reads first, if any
    #: niceness: the recorder (deep queues) and teleop may lag; sim <-> controller may not
    nice: int = 0
    namespace: str = "/"          #: the node's namespace (``/``: the root)
    #: remap rules (from, to): ``/clock`` to its namespace's clock (conventions)
    remappings: tuple[tuple[str, str], ...] = ((cv.GLOBAL_CLOCK, cv.TOPIC_CLOCK),)

    @property
    def executable(self) -> str:
        return self.name


def default_params_file() -> str:
    """The params file of a run without a scenario: config/hopper.yaml."""
    return str((default_config_dir() / DEFAULT_PARAMS).resolve())


def dds_profile_file() -> str:
    """The suite's Fast DDS profile: config/fastdds.xml (launcher.ros_env)."""
    return str((default_config_dir() / DDS_PROFILE).resolve())


def nodes(a: LaunchArgs) -> list[NodeSpec]:
    """The suite for one run, in start order (the recorder first: it misses nothing).

    With a scenario, teleop in script mode ends the run; without, no teleop (the
    keyboard one is :func:`keyboard_teleop`) and the sim starts unpaused.
    """
    mode = a.run_mode
    lockstep = mode == "lockstep"
    scripted = bool(a.scenario)
    params_file = a.params_file or (str(params_path(a.scenario)) if scripted
                                    else default_params_file())
    # the subscribers each publisher waits for: the controller (+ the recorder), counted
    # among the suite's nodes only (an observer already there must not stand in for one)
    subscribers = 2 if a.bag else 1
    suite = suite_nodes(a, scripted)

    def sim_time(name: str) -> dict[str, bool]:
        return {"use_sim_time": name in a.sim_time_nodes}

    def spec(name: str, params: dict[str, Any], params_file: str | None = None,
             nice: int = 0) -> NodeSpec:
        return NodeSpec(name, params, params_file, nice, a.ns)
    # lockstep: the recorder and teleop at the chain's priority too, or the chain would
    # keep them from a core (the recorder falling behind its queues); realtime: below it,
    # so that they do not delay the chain's delivery
    rt_others = a.rt_priority if lockstep else 0
    # with a bag the sim's first state waits for the recorder's word that it is ready (its
    # side of the match made); in lockstep the sim then keeps pace with it (at most recorder_lead
    # ahead of the newest state it wrote), so the recorder cannot fall behind the run, and
    # its writing thread may yield the cores to the chain (nice 19; not beside a chain at
    # SCHED_RR, which would then leave it nothing: 1.95-2.28x against 2.99-3.48x real time)
    pace = lockstep and bool(a.bag)
    out = []
    if a.bag:
        out.append(spec("record", {"bag": a.bag, "storage": a.storage,
                                   "scenario": a.scenario, "rt_priority": rt_others,
                                   "nice": RECORDER_NICE if pace and not rt_others else 0,
                                   **sim_time("record")}))
    out += [
        spec("controller", {"scenario": a.scenario, "lockstep": lockstep,
                            "wait_for_subscribers": subscribers, "subscriber_nodes": suite,
                            "rt_priority": a.rt_priority, **sim_time("controller")},
             params_file),
        # the sim is the clock: no use_sim_time.  Open-ended: it starts by itself
        spec("sim", {"scenario": a.scenario, "mode": mode, "duration": a.duration,
                     "start_paused": scripted, "wait_for_subscribers": subscribers,
                     "subscriber_nodes": suite, "rt_priority": a.rt_priority,
                     "recorder": "record" if a.bag else "",
                     "controller": "controller" if lockstep else "",
                     "publish_markers": a.publish_markers, "stats_file": a.stats_file},
             params_file),
    ]
    if scripted:
        out.append(spec("teleop", {"scenario": a.scenario, "sync": lockstep, "start_sim": True,
                                   "duration": a.duration, "wait_for_subscribers": subscribers,
                                   "subscriber_nodes": suite, "rt_priority": rt_others,
                                   **sim_time("teleop")}, nice=10))
    return out


def suite_nodes(a: LaunchArgs, scripted: bool) -> str:
    """The names of one run's nodes (``subscriber_nodes``: whose subscriptions count)."""
    return ",".join((["record"] if a.bag else []) + ["controller", "sim"]
                    + (["teleop"] if scripted else []))


def keyboard_teleop(a: LaunchArgs) -> NodeSpec:
    """The keyboard teleop for an open-ended run, in its namespace (its own terminal)."""
    return NodeSpec("teleop", {"scenario": "", "wait_for_subscribers": 2 if a.bag else 1,
                               "subscriber_nodes": suite_nodes(a, False),
                               "use_sim_time": "teleop" in a.sim_time_nodes},
                    namespace=a.ns)
