"""The node suite, defined once: which nodes run, with which parameters and params file.

``hopper launch`` (hopper_sim.app.launcher) starts these as processes and
``ros2 launch hopper_sim hopper.launch.py`` builds its Node actions from them;
both take the same arguments (:class:`LaunchArgs`; the launch file declares
:data:`LAUNCH_ARGUMENTS`).  Plain data: no rclpy, no ``launch`` import.

The sim starts paused; teleop plays the scenario's schedule and unpauses the
sim once every link is matched, so a bag holds the run from t = 0.  In
lockstep, teleop also holds the sim at each action (``sync``): the run
reproduces ``hopper run`` tick for tick.  Every publisher waits for its
controller-side subscriber and, when recording, the recorder's.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from hopper_sim.run.scenario import params_path

MODES = ("lockstep", "realtime")
STORAGES = ("mcap", "sqlite3")
#: the node whose end ends the run: teleop finishes when sim time reaches the duration
ENDS_RUN = "teleop"


def _arg(default: Any, doc: str) -> Any:
    """A LaunchArgs field that is also a ros2 launch argument, with its description."""
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class LaunchArgs:
    """What one run of the suite is: ``hopper launch`` options, ros2 launch arguments."""

    scenario: str = _arg("fig10", "scenario name (config/scenarios) or file")
    mode: str = _arg("lockstep", "lockstep (deterministic) or realtime (1 kHz wall clock)")
    bag: str = _arg("", "rosbag2 output directory (empty: no recording)")
    storage: str = _arg("mcap", "the bag's storage: mcap or sqlite3")
    params_file: str = _arg("", "ROS 2 params file for sim and controller (empty: the "
                            "scenario's own)")
    duration: float = _arg(0.0, "sim time to run [s] (0: the scenario's)")
    rt_priority: int = _arg(0, "SCHED_FIFO priority of sim and controller (0: off)")
    publish_markers: bool = _arg(False, "visualization_msgs/MarkerArray on /hopper/markers")
    stats_file: str = _arg("", "the sim's tick statistics (JSON) at exit (empty: none)")
    #: nodes given use_sim_time (``hopper launch``: $HOPPER_SIM_TIME_NODES).  None needs
    #: it: the controller's time is the stamp of the state it answers, teleop follows
    #: /clock itself, the recorder stamps from headers; with it, rclpy's TimeSource adds
    #: a Python /clock callback per tick.
    sim_time_nodes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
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

    @property
    def executable(self) -> str:
        return self.name


def nodes(a: LaunchArgs) -> list[NodeSpec]:
    """The suite for one run, in start order (the recorder first: it misses nothing)."""
    lockstep = a.mode == "lockstep"
    params_file = a.params_file or str(params_path(a.scenario))
    # the subscribers each publisher waits for: the controller (+ the recorder)
    subscribers = 2 if a.bag else 1

    def sim_time(name: str) -> dict[str, bool]:
        return {"use_sim_time": name in a.sim_time_nodes}
    out = []
    if a.bag:
        out.append(NodeSpec("record", {"bag": a.bag, "storage": a.storage,
                                       "scenario": a.scenario, **sim_time("record")}))
    out += [
        NodeSpec("controller", {"scenario": a.scenario, "lockstep": lockstep,
                                "wait_for_subscribers": subscribers,
                                "rt_priority": a.rt_priority, **sim_time("controller")},
                 params_file),
        # the sim is the clock: no use_sim_time
        NodeSpec("sim", {"scenario": a.scenario, "mode": a.mode, "duration": a.duration,
                         "start_paused": True, "wait_for_subscribers": subscribers,
                         "rt_priority": a.rt_priority, "publish_markers": a.publish_markers,
                         "stats_file": a.stats_file}, params_file),
        NodeSpec("teleop", {"scenario": a.scenario, "sync": lockstep, "start_sim": True,
                            "duration": a.duration, "wait_for_subscribers": subscribers,
                            **sim_time("teleop")}, nice=10),
    ]
    return out

