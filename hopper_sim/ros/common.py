"""Glue shared by the hopper nodes: QoS, time stamps, message classes, parameters, spinning.

Messages
--------
Every hot message (1 kHz) is published and received as CDR bytes packed and
parsed by hopper_sim.run.wire (about 1 us instead of 5-40 us for rclpy's
conversions; deserializing an Odometry alone costs ~37 us); :func:`msg_class`
gives the class rclpy needs for the publisher or subscription.

Executors and spinning
----------------------
``HOPPER_EXECUTOR`` = ``events`` (default: rclpy.experimental.EventsExecutor),
``single`` (SingleThreadedExecutor) or ``multi`` (MultiThreadedExecutor);
``hopper bench --ros`` measures them (lockstep on 2 cores: ~1.5x, ~0.6x and
~0.03x real time).  :func:`run` spins with ``spin_once(timeout)`` in a Python
loop -- ``EventsExecutor.spin()`` busy-waits at ~90 % CPU when idle, and the
loop lets SIGINT/SIGTERM handlers run within 0.1 s -- in one of three ways:
event-driven (controller, teleop), paced (the realtime sim: it sleeps in the
executor until its next tick is due, no timer thread in between) or batched
(the recorder: it sleeps 10 ms, then takes everything queued, so DDS does not
wake it once per message).
"""
from __future__ import annotations

import importlib
import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ParameterError, ParamGroup
from hopper_sim.physics.columns import COL

# --------------------------------------------------------------------------- QoS
_REL = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DUR = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos(spec: Mapping[str, Any]) -> QoSProfile:
    """An rclpy profile from a ``conventions.QOS_*`` mapping."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(spec["depth"]),
                      reliability=_REL[spec["reliability"]], durability=_DUR[spec["durability"]])


SENSOR_QOS = qos(cv.QOS_SENSOR)
COMMAND_QOS = qos(cv.QOS_COMMAND)
SETPOINT_QOS = qos(cv.QOS_SETPOINT)
CONTROL_IN_QOS = qos(cv.QOS_CONTROL_IN)
COMMAND_IN_QOS = qos(cv.QOS_COMMAND_IN)
CLOCK_QOS = qos(cv.QOS_CLOCK)
RECORD_QOS = qos(cv.QOS_RECORD)
MARKER_QOS = qos(cv.QOS_MARKERS)
DIAGNOSTICS_QOS = qos(cv.QOS_DIAGNOSTICS)
ESTOP_QOS = qos(cv.QOS_ESTOP)

# -------------------------------------------------------------------------- time
NS = 1_000_000_000


def t_to_ns(t: float) -> int:
    """Sim time [s] -> stamp in integer ns (rounded, as hopper_sim.run.bag.stamps_ns)."""
    return int(round(t * 1e9))


def ns_to_t(ns: int) -> float:
    return ns / 1e9


def stamp_ns(stamp) -> int:
    return stamp.sec * NS + stamp.nanosec


# ------------------------------------------------------------------------ messages
def msg_class(type_name: str):
    """The rclpy message class of a type name (``sensor_msgs/msg/JointState``).

    The hot topics go over the wire as bytes (hopper_sim.run.wire); rclpy needs the
    class only to create their publishers and raw subscriptions.
    """
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def split_ns(ns: int) -> tuple[int, int]:
    return divmod(ns, NS)


# -------------------------------------------------------------------- parameters
def group_docs(*groups: type[ParamGroup]) -> dict[str, str]:
    return {name: f"{doc} [{unit}]" for g in groups for name, _, unit, doc in g.describe()}


def declare(node: Node, defaults: Mapping[str, Any], docs: Mapping[str, str] | None = None,
            read_only: Iterable[str] = ()) -> dict[str, Any]:
    """Declare parameters (dynamically typed: ``K1: 1`` is fine for a float); their values."""
    docs = docs or {}
    ro = set(read_only)
    out = {}
    for name, default in defaults.items():
        desc = ParameterDescriptor(description=docs.get(name, ""), dynamic_typing=True,
                                   read_only=name in ro)
        out[name] = node.declare_parameter(name, default, desc).value
    return out


def result(ok: bool = True, reason: str = "") -> SetParametersResult:
    return SetParametersResult(successful=ok, reason=reason)


def group_defaults(*instances: ParamGroup) -> dict[str, Any]:
    return {f"{g.prefix()}.{k}": v for g in instances for k, v in g.as_dict().items()}


def scenario_overrides(name_or_path: str) -> dict[str, Any]:
    """The raw ``set:`` overrides of a scenario file ({} for a plain params file).

    Nodes given ``scenario`` apply these on top of their ROS parameters, so a
    node started with ``--params-file P -p scenario:=S`` has the parameters
    ``hopper run S`` uses when S names P as its ``params``.
    """
    import yaml

    from hopper_sim.run.scenario import load, resolve
    load(name_or_path)  # validate: errors name the file and line
    doc = yaml.safe_load(resolve(name_or_path).read_text()) or {}
    sc = doc.get("scenario") if isinstance(doc, dict) else None
    return dict((sc or {}).get("set") or {})


# ------------------------------------------------------------------------- stats
class Hist:
    """Histogram of durations (10 us bins up to 1 s) for p50/p99 without storing samples."""

    BIN = 1e-5

    def __init__(self) -> None:
        self.counts = [0] * 100_001
        self.n = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        i = int(seconds / self.BIN)
        self.counts[i if 0 <= i < 100_000 else (100_000 if i > 0 else 0)] += 1
        self.n += 1
        if seconds > self.max:
            self.max = seconds

    def percentile(self, p: float) -> float:
        if not self.n:
            return float("nan")
        need, acc = p / 100.0 * self.n, 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= need:
                return (i + 0.5) * self.BIN
        return self.max

    def summary_ms(self) -> dict[str, float]:
        return {"n": self.n, "p50_ms": self.percentile(50) * 1e3,
                "p99_ms": self.percentile(99) * 1e3, "max_ms": self.max * 1e3}


def write_json(path: str, data: Mapping[str, Any]) -> None:
    if path:
        tmp = Path(path + ".tmp")
        tmp.write_text(json.dumps(data, indent=1, default=float))
        os.replace(tmp, path)


# ---------------------------------------------------------------------- spinning
class HopperNode(Node):
    """A node that ends its own spin loop: ``finish(code)``; ``close()`` runs after."""

    #: None: event-driven; else seconds between batches (nodes that may lag a little)
    batch_period: float | None = None
    #: paced mode: take queued events before on_deadline() (a watchdog's deadline; not
    #: the sim's tick, for which an empty spin_once(0) costs ~0.1 ms)
    drain_before_deadline: bool = False

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.exit_code: int | None = None

    def progress(self) -> int:
        """A count that grows with every message handled (batch mode)."""
        return 0

    def deadline(self) -> float | None:
        """Paced mode: the monotonic time at which to call on_deadline() (None: none)."""
        return None

    def on_deadline(self) -> None:
        """Paced mode: the deadline has come."""

    def finish(self, code: int = 0, message: str = "") -> None:
        if self.exit_code is None:
            if message:
                (self.get_logger().error if code else self.get_logger().info)(message)
            self.exit_code = code

    def close(self) -> None:
        """Called once after spinning stops (signals included)."""

    def drain(self, executor) -> None:
        """Called before close(), executor still usable: e.g. take what is queued."""


def set_rt_priority(node: Node, priority: int) -> None:
    """SCHED_FIFO for every thread of the process: the executor's and DDS's.

    Call it once the node's publishers and subscriptions exist (their DDS threads
    are started by then).  The DDS threads matter: a message reaches the executor
    through Fast DDS's receive threads, and with those left SCHED_OTHER the
    recorder and teleop delayed them -- the realtime round trip's p99 was 5-8 ms
    with the executor thread alone under FIFO and 1.2-2.4 ms with all threads, on
    the same noisy afternoon (``hopper bench --ros``).  None of these threads spins
    (they block on semaphores and sockets), and the kernel's RT throttling leaves
    the other processes 5 % of each second in any case.

    Needs root, CAP_SYS_NICE or an rtprio limit; otherwise a warning and no change.
    """
    if priority <= 0:
        return
    param = os.sched_param(int(priority))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
    except (OSError, AttributeError) as exc:
        node.get_logger().warning(f"rt_priority {priority}: {exc}; running unprioritised")
        return
    for tid in os.listdir("/proc/self/task"):
        try:   # one priority for all: DDS threads above the executor made p50 worse
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
        except OSError:        # a thread that has just ended
            pass


def make_executor(kind: str | None = None):
    kind = kind or os.environ.get("HOPPER_EXECUTOR", "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == "multi":
        from rclpy.executors import MultiThreadedExecutor
        return MultiThreadedExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def run(node_factory: Callable[[], HopperNode], argv: list[str] | None, doc: str) -> int:
    """``main()`` of every node: init, spin until finished or signalled, clean up."""
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    extra = remove_ros_args(args)[1:]
    if extra and extra[0] in ("-h", "--help"):
        print(doc)
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: HopperNode | None = None
    executor = None
    code = 1
    try:
        node = node_factory()
    except (ParameterError, ValueError, OSError) as exc:
        print(f"{Path(args[0]).name}: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except BaseException:
        rclpy.try_shutdown()
        raise

    def on_signal(signum, _frame):
        node.finish(0, f"{signal.Signals(signum).name}: shutting down")

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    try:
        executor = make_executor()
        executor.add_node(node)
        while node.exit_code is None and rclpy.ok():
            deadline = node.deadline()
            if deadline is not None:
                # paced mode: sleep in the executor until the node's next deadline (events
                # that arrive meanwhile are handled at once), then call it
                wait = deadline - time.monotonic()
                executor.spin_once(timeout_sec=min(max(wait, 0.0), 0.1))  # late: one event
                # Due: a watchdog first takes what has already arrived (a few events),
                # so that a node that was itself descheduled does not take its own lag
                # for silence; the deadline may move meanwhile.
                for _ in range(3 if node.drain_before_deadline else 0):
                    if deadline is None or time.monotonic() < deadline:
                        break
                    executor.spin_once(timeout_sec=0)
                    deadline = node.deadline()
                if deadline is not None and time.monotonic() >= deadline:
                    node.on_deadline()
                continue
            if node.batch_period is None:
                executor.spin_once(timeout_sec=0.1)
                continue
            # batch mode: wake every batch_period and take everything queued.  While
            # the node sleeps here, DDS queues messages without waking this thread.
            start = time.monotonic()
            while node.exit_code is None:
                before = node.progress()
                executor.spin_once(timeout_sec=0)
                if node.progress() == before:
                    break
            time.sleep(max(0.0, node.batch_period - (time.monotonic() - start)))
    except Exception as exc:
        traceback.print_exc()
        node.finish(1, f"error: {exc}")
    finally:
        try:
            node.drain(executor)
            node.close()
        except Exception:
            traceback.print_exc()
            node.exit_code = node.exit_code or 1
        code = node.exit_code or 0
        if executor is not None:
            executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return code


def monotonic() -> float:
    return time.monotonic()


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


# ------------------------------------------------------------------- diagnostics
def apply_safety(node, safety) -> None:
    """``safety.*`` changed while running: the fault logs and /diagnostics follow."""
    node.faults.quiet = node.gaps.quiet = safety.log_quiet
    node.diag.set_period(safety.diag_period)


class Diagnostics:
    """This node's status on /diagnostics (diagnostic_msgs/DiagnosticArray).

    One DiagnosticStatus named ``hopper_sim: NODE`` (hardware_id ``hopper``),
    sent every ``period`` seconds of wall time, and at once by :meth:`update`
    when ``status()`` -> (level, message) has changed; ``values()`` gives its
    key/value pairs.  Levels as DiagnosticStatus: OK 0, WARN 1, ERROR 2, STALE 3.
    The header stamp is ``now_ns()`` (sim and controller pass the sim time of their
    last state), else the node's clock (the recorder).
    """

    OK, WARN, ERROR, STALE = 0, 1, 2, 3

    def __init__(self, node: Node, name: str, period: float,
                 values: Callable[[], Mapping[str, Any]],
                 status: Callable[[], tuple[int, str]],
                 now_ns: Callable[[], int] | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.clock import Clock, ClockType
        self.Array, self.Status, self.KeyValue = DiagnosticArray, DiagnosticStatus, KeyValue
        self.node, self.name, self.values, self.status = node, f"hopper_sim: {name}", values, status
        self.now_ns = now_ns
        self.pub = node.create_publisher(DiagnosticArray, cv.TOPIC_DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.level, self.message = self.OK, "ok"
        self.sent = 0
        self._clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.period = period
        self.timer = node.create_timer(period, self.publish, clock=self._clock)

    def set_period(self, period: float) -> None:
        """A new period (``safety.diag_period`` set while running)."""
        if period != self.period:
            self.node.destroy_timer(self.timer)
            self.period = period
            self.timer = self.node.create_timer(period, self.publish, clock=self._clock)

    def update(self) -> None:
        """Publish now if the status has changed."""
        if self.status() != (self.level, self.message):
            self.publish()

    def publish(self) -> None:
        self.level, self.message = self.status()
        st = self.Status(level=bytes([self.level]), name=self.name, message=self.message,
                         hardware_id="hopper")
        st.values = [self.KeyValue(key=str(k), value=str(v)) for k, v in self.values().items()]
        msg = self.Array(status=[st])
        if self.now_ns is None:
            msg.header.stamp = self.node.get_clock().now().to_msg()
        else:
            msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(self.now_ns())
        self.pub.publish(msg)
        self.sent += 1

    def flush(self, timeout: float = 1.0) -> None:
        """Before exiting: every reliable reader has the last status."""
        from rclpy.duration import Duration
        self.pub.wait_for_all_acked(Duration(seconds=timeout))


class Faults:
    """Bad input of one node: every fault counted by kind, logged once per burst."""

    @property
    def quiet(self) -> float:
        return self.log.quiet

    @quiet.setter
    def quiet(self, seconds: float) -> None:
        self.log.quiet = seconds

    def __init__(self, node: Node, quiet: float) -> None:
        from hopper_control.safety import FaultLog
        self.node = node
        self.log = FaultLog(quiet=quiet)

    def __call__(self, key: str, detail: str = "") -> None:
        line = self.log.record(key, time.monotonic())
        if line is not None:
            self.node.get_logger().warning(line + (f": {detail}" if detail else "")
                                           + " (further faults of this burst are only counted)")

    @property
    def counts(self) -> dict[str, int]:
        return self.log.counts

    @property
    def total(self) -> int:
        return self.log.total


# ----------------------------------------------------------------------- markers
class Markers:
    """visualization_msgs/MarkerArray of body, leg, foot and the last CG print, ~30 Hz.

    Frame ``odom``; the paper's y is z.  The CG print is the ground segment the
    body CG travelled over during the last stance (touchdown to lift-off).
    """

    def __init__(self, node: Node, sim) -> None:
        from visualization_msgs.msg import Marker, MarkerArray
        self.Marker, self.MarkerArray = Marker, MarkerArray
        self.sim = sim
        self.pub = node.create_publisher(MarkerArray, cv.TOPIC_MARKERS, MARKER_QOS)
        rate = node.get_parameter("marker_rate").value
        self.every = max(1, round(sim.params.integrator.rate_hz / max(rate, 1e-3)))
        self.print_x = [0.0, 0.0]
        self.contact = False

    def _marker(self, mid: int, kind: int, stamp, rgb, scale) -> Any:
        m = self.Marker()
        m.header.frame_id, m.header.stamp = cv.FRAME_ODOM, stamp
        m.ns, m.id, m.type, m.action = "hopper", mid, kind, 0
        m.scale.x, m.scale.y, m.scale.z = scale
        m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
        m.pose.orientation.w = 1.0
        return m

    def update(self, row, k: int) -> None:
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import Point
        contact = row[COL.contact] != 0.0
        if contact != self.contact:
            self.print_x[0 if contact else 1] = row[COL.x2]
            self.contact = contact
        if k % self.every:
            return
        sec, nsec = split_ns(t_to_ns(row[COL.t]))
        stamp = Time(sec=sec, nanosec=nsec)
        M, model = self.Marker, self.sim.params.model
        x2, z2, th2 = row[COL.x2], row[COL.y2], row[COL.theta2]
        body = self._marker(0, M.CUBE, stamp, (0.2, 0.4, 0.8), (0.15, 0.3, 2 * model.r2 + 0.1))
        body.pose.position.x, body.pose.position.z = x2, z2
        body.pose.orientation.y, body.pose.orientation.w = math.sin(th2 / 2), math.cos(th2 / 2)
        hip = Point(x=x2 - model.r2 * math.sin(th2), z=z2 - model.r2 * math.cos(th2))
        foot = Point(x=row[COL.x0], z=row[COL.y0])
        leg = self._marker(1, M.LINE_STRIP, stamp, (0.9, 0.5, 0.1), (0.04, 0.0, 0.0))
        leg.points = [hip, foot]
        ball = self._marker(2, M.SPHERE, stamp, (0.9, 0.1, 0.1) if contact else (0.3, 0.3, 0.3),
                            (0.06, 0.06, 0.06))
        ball.pose.position = Point(x=row[COL.x0], z=row[COL.y0])
        cg = self._marker(3, M.LINE_LIST, stamp, (0.1, 0.8, 0.2), (0.02, 0.0, 0.0))
        cg.points = [Point(x=self.print_x[0]), Point(x=self.print_x[1])]
        self.pub.publish(self.MarkerArray(markers=[body, leg, ball, cg]))
