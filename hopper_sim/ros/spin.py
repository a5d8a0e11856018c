"""The nodes' spin loop: init, spin until finished or signalled, clean up.

Executors and spinning
----------------------
``HOPPER_EXECUTOR`` = ``events`` (default: rclpy.experimental.EventsExecutor),
``single`` (SingleThreadedExecutor) or ``multi`` (MultiThreadedExecutor);
``hopper bench --ros`` measures them (events is the fastest, multi by far the
slowest).  :func:`run` spins with ``spin_once(timeout)`` in a Python
loop -- ``EventsExecutor.spin()`` busy-waits, a core's worth, when idle, and the
loop lets SIGINT/SIGTERM handlers run within 0.1 s -- in one of three ways:
event-driven (controller, teleop), paced (the realtime sim: it sleeps in the
executor until its next tick is due, no timer thread in between) or batched
(the recorder: it sleeps 10 ms, then takes everything queued, so DDS does not
wake it once per message).
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.node import Node

from hopper_sim.model.params import ParameterError
from hopper_sim.ros import declare
from hopper_sim.ros.diagnostics import Faults


class HopperNode(Node):
    """A node that ends its own spin loop: ``finish(code)``; ``close()`` runs after."""

    #: None: event-driven; else seconds between batches (nodes that may lag a little)
    batch_period: float | None = None
    #: paced mode, the deadline come: most queued events taken before on_deadline(), so
    #: that a watchdog whose node was itself descheduled does not take its own lag for
    #: silence (0 for the sim's tick, of which even an empty spin_once(0) takes a good part)
    due_drain: int = 0
    #: paced mode, already late: most queued events taken before on_deadline().  One
    #: event per late call (as before) left a sim catching up in bursts of 20 states
    #: taking 1 of the ~20 commands that arrived meanwhile: its queue grew, and a
    #: parameter request waited minutes behind it.
    late_drain: int = 64
    #: what set_thread_nice returned for a node that yields the cores while it runs:
    #: run() gives the thread its nice back before the teardown (restore_thread_nice)
    niced: tuple[int, int] | None = None

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.exit_code: int | None = None
        self.rx: Counter[str] = Counter()     #: messages taken per subscribed topic
        self.readers: dict[str, object] = {}  #: the subscriptions of subscribe(), by topic
        self.callback_errors = 0
        self.param_refused = 0                #: refused in answers of the set services
        self.served = 0                       #: requests the node's services took
        #: messages taken and requests served: batch mode's progress (every event the
        #: node's own callbacks handle counts, whatever the callback made of it)
        self.events = 0
        self.faults = Faults(self, 1.0)
        self.add_on_set_parameters_callback(self.refuse_frozen)
        # before rclpy's type check: an integer for a double parameter is that number
        self.add_pre_set_parameters_callback(declare.coerce_sets(self))

    #: rclpy's own parameters that cannot change while the node runs
    FROZEN = {"use_sim_time": "fixed at start (-p use_sim_time:=true): a node's time source "
                              "cannot change while it runs"}

    def refuse_frozen(self, params):
        """The refusal of a set that touches a FROZEN parameter (a success otherwise).

        Nodes with their own set callback call it first: rclpy runs the callbacks one
        by one, and one that applied its part must not be overruled by a later one.
        """
        from rcl_interfaces.msg import SetParametersResult
        for p in params:
            if p.name in self.FROZEN:
                reason = f"{p.name}: {self.FROZEN[p.name]}"
                self.faults("parameter refused", reason)
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # --- the guarded boundary: every input is untrusted -------------------------------
    def subscribe(self, msg_type, topic: str, callback: Callable[[bytes], None], qos_profile):
        """A raw subscription (the bytes, never rclpy's deserializer), counted and guarded.

        rclpy raises out of the executor on bytes it cannot deserialize; a raw
        subscription hands them to ``callback``, whose parsing refuses them.  Any
        exception the callback raises is counted and logged once per burst.
        """
        key = f"rx {self.resolve_topic_name(topic)}"   # as a bag would name it: /a/odom
        self.rx.setdefault(key, 0)     # reported from the start: 0 is a figure too

        def guarded(data: bytes) -> None:
            self.rx[key] += 1
            self.events += 1
            try:
                callback(data)
            except Exception as exc:  # the boundary: count, log, go on
                self.callback_error(topic, exc)

        # No MESSAGE_LOST event callback: in this rmw_fastrtps (Jazzy, Fast DDS 2.14)
        # taking that event deadlocks against the DDS thread reporting a loss (the
        # executor holds the event's mutex and wants the reader's; the receive thread
        # the reverse: ros2/rmw_fastrtps#890).  A recorder hung that way under load.
        sub = self.create_subscription(msg_type, topic, guarded, qos_profile, raw=True)
        self.readers[self.resolve_topic_name(topic)] = sub
        return sub

    def serve(self, srv_type, name: str, callback):
        """A service; its callback is guarded with all the others (guard_services)."""
        return self.create_service(srv_type, name, callback)

    def guard_services(self) -> None:
        """Every service of the node, rclpy's parameter services included, answers.

        A callback that raises (rclpy's own on a parameter type code outside the enum,
        ours on anything) is counted and logged once per burst, and the caller gets a
        failed response with the reason instead of no answer at all.
        """
        for srv in self.services:
            if not getattr(srv.callback, "guarded", False):
                srv.callback = self._guarded(srv.srv_name, srv.callback)

    def _guarded(self, name: str, callback):
        sets = name.endswith(("/set_parameters", "/set_parameters_atomically"))

        def guarded(request, response):
            self.served += 1
            self.events += 1
            faults_before = self.faults.total
            try:
                response = callback(request, response)
            except Exception as exc:  # the boundary
                self.callback_error(name, exc)
                response = failed(request, response, f"{type(exc).__name__}: {exc}")
            if sets:   # every refusal on the wire counts, rclpy's own (read-only, type) too
                results = getattr(response, "results", None) or [response.result]
                refused = [r for r in results if not r.successful]
                self.param_refused += len(refused)
                # rclpy's own refusals (type, range, read-only: before any node callback)
                # are faults like the node's: logged once per burst, counted
                for r in refused[self.faults.total - faults_before:]:
                    self.faults("parameter refused", r.reason)
            return response
        guarded.guarded = True
        return guarded

    def callback_error(self, where: str, exc: BaseException, kind: str = "callback error") -> None:
        self.callback_errors += 1
        self.faults(kind, f"{where}: {type(exc).__name__}: {exc}")

    def boundary_values(self) -> dict:
        """/diagnostics key/values every node reports: its inputs and faults, counted."""
        out: dict = dict(sorted(self.rx.items()))
        # the reader's side of each match: a writer that has matched a reader sends to it,
        # and until the reader has matched that writer too what it sends is dropped
        # (a recorder so late loses the first messages, which the writer's count hides)
        for topic, sub in sorted(self.readers.items()):
            try:
                out[f"publishers {topic}"] = sub.get_publisher_count()
            except Exception:   # destroyed while the node shuts down: nothing to report
                pass
        out["callback errors"] = self.callback_errors
        out["requests served"] = self.served
        out["param refused"] = self.param_refused
        out.update({f"fault: {k}": n for k, n in sorted(self.faults.counts.items())})
        return out

    def progress(self) -> int:
        """Batch mode: a count that grows with every event handled (``events``; nodes
        add their timers' work).  A batch ends at an event that did not count: one
        that ended at each service request answered one per batch period (97/s with
        10 ms; a loaded recorder fell seconds behind the fuzzer's parameter sets)."""
        return self.events

    def after_batch(self) -> None:
        """Batch mode: everything queued has been taken."""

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


def failed(request, response, reason: str):
    """``response`` saying that ``request`` failed, in the shape its type has."""
    from rcl_interfaces.msg import SetParametersResult
    if hasattr(response, "results"):        # SetParameters: one result per parameter
        response.results = [SetParametersResult(successful=False, reason=reason)
                            for _ in getattr(request, "parameters", [])]
    elif hasattr(response, "result") and hasattr(response.result, "successful"):
        response.result = SetParametersResult(successful=False, reason=reason)
    if hasattr(response, "success"):
        response.success = False
    if hasattr(response, "message"):
        response.message = reason
    return response


def take_queued(node: HopperNode, spin_once: Callable[[float], None], limit: int,
                deadline: float | None) -> float | None:
    """Paced mode, ``deadline`` due: take up to ``limit`` queued events, stopping at one
    that did not count (the queue is empty, or a timer ran) or once an input has moved
    the node's deadline on (a state fed a watchdog).  Returns the deadline to act on:
    the one waited for unless an event moved it (a held sim's deadline is "look again
    in 2 ms" at every call: re-read without cause it would never come due)."""
    for _ in range(limit):
        if deadline is None or time.monotonic() < deadline:
            break
        before = node.progress()
        spin_once(0)
        if node.progress() == before:
            break
        deadline = node.deadline()
    return deadline


def take_batch(node: HopperNode, spin_once: Callable[[float], None],
               clock: Callable[[], float] = time.monotonic) -> None:
    """Batch mode: take events until one does not count (the queue is empty), then
    ``after_batch()``; in a batch that lasts longer than ``batch_period``, after every
    ``batch_period`` of it too.  A recorder working through a backlog with little of a
    core (nice 19 beside two busy cores: ~1.5 % of one) so says how far it has got while
    it works, and a lockstep sim keeping pace with it waits for a slow recorder instead
    of taking it for a silent one (its ``lockstep_timeout``): one report at the end of
    such a batch came after the 5 s of that timeout."""
    said = clock()
    while node.exit_code is None:
        before = node.progress()
        spin_once(0)
        if node.progress() == before:
            break
        if clock() - said >= node.batch_period:
            node.after_batch()
            said = clock()
    node.after_batch()


def subscribed(node: Node, pub, n: int, names: frozenset[str]) -> bool:
    """Whether ``pub`` has the ``n`` subscribers a node waits for before its first message.

    ``names`` empty: ``n`` matched subscriptions, whoever holds them.  Otherwise ``n``
    subscriptions of the nodes so named in ``node``'s namespace (the graph), and every
    discovered subscription that can match ``pub``'s QoS matched: the graph names a
    reader before DDS has matched it, and an observer that matched first (hopper viz,
    ros2 topic echo, a second recorder) must not stand in for a suite node that has not
    -- a recorder so replaced would miss the run's first messages."""
    matched = pub.get_subscription_count()
    if not names:
        return matched >= n
    infos = node.get_subscriptions_info_by_topic(pub.topic_name)
    ns = node.get_namespace()
    ours = sum(1 for i in infos if i.node_namespace == ns and i.node_name in names)
    can_match = sum(1 for i in infos if _can_match(pub.qos_profile, i.qos_profile))
    return ours >= n and matched >= can_match


def matched_writers(node: Node, sub, type_name: str) -> bool:
    """The reader's side of ``sub``: it has matched every discovered writer of its topic
    and type whose QoS can match (the graph names a writer before the reader has
    matched it, and until then the reader drops what that writer sends)."""
    infos = node.get_publishers_info_by_topic(sub.topic_name)
    can_match = sum(1 for i in infos
                    if i.topic_type == type_name and _can_match(i.qos_profile, sub.qos_profile))
    return sub.get_publisher_count() >= can_match


class ReadersMatched:
    """A node's side of the match with the writers of its topics, for a node that says
    when it is ready (the recorder's first ~/recorded, the controller's ~/ready): each
    of ``readers`` -- (subscription, type name, needed) -- has matched every discovered
    writer it can match (matched_writers), and a ``needed`` one has at least one.
    Calls look at the graph at most every ``period`` s (~0.1 ms a topic) until it holds,
    and are True from then on."""

    def __init__(self, node: Node, readers: list, period: float = 0.05) -> None:
        self.node, self.readers, self.period = node, readers, period
        self.held, self.next_look = False, 0.0

    def __call__(self) -> bool:
        if self.held:
            return True
        now = monotonic()
        if now < self.next_look:
            return False
        self.next_look = now + self.period
        self.held = all((not needed or sub.get_publisher_count() >= 1) and
                        matched_writers(self.node, sub, type_name)
                        for sub, type_name, needed in self.readers)
        return self.held


def _can_match(writer_qos, reader_qos) -> bool:
    """A writer and a reader of these QoS profiles can match (rclpy's check: not ERROR)."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    return qos_check_compatible(writer_qos, reader_qos)[0] != QoSCompatibility.ERROR


def await_acks(node: Node, publishers, seconds: float) -> None:
    """Before exiting: wait (``seconds`` for all) until every reliable reader has
    every sample of these publishers, repairs included; say which did not."""
    from rclpy.duration import Duration
    end = monotonic() + seconds
    for pub in publishers:
        if not pub.wait_for_all_acked(Duration(seconds=max(0.0, end - monotonic()))):
            node.get_logger().warning(f"{pub.topic_name}: not every sample acknowledged at "
                                      "exit (a reader gone or stalled: a recorder may lack "
                                      "the last ones)")


def set_thread_nice(node: Node, nice: int) -> tuple[int, int] | None:
    """The calling thread (the executor's) at ``nice``, the DDS threads left as they are:
    they keep queueing what arrives while this one yields its core to the others.
    Returns (thread id, its nice before) for :func:`restore_thread_nice`, or None."""
    if nice <= 0:
        return None
    import threading
    tid = threading.get_native_id()
    try:
        before = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, int(nice))
    except OSError as exc:
        node.get_logger().warning(f"nice {nice}: {exc}; running at the default")
        return None
    node.get_logger().info(f"executor thread at nice {nice} (DDS threads unchanged)")
    return tid, before


def restore_thread_nice(node: Node, niced: tuple[int, int] | None) -> None:
    """The thread :func:`set_thread_nice` niced back at its nice before, where permitted.

    For a node's end (run() calls it before drain): once the run is over its teardown
    (drain, close, the interpreter's exit) has nothing to yield to, and at nice 19 on
    busy cores it can outlast the launcher's SIGINT wait, so that a complete bag ends
    in a SIGTERM (README, "Lockstep keeps pace with its recorder").  Lowering a nice
    needs CAP_SYS_NICE or RLIMIT_NICE; without them the thread stays niced (logged)."""
    if niced is None:
        return
    tid, before = niced
    try:
        os.setpriority(os.PRIO_PROCESS, tid, before)
    except OSError as exc:
        node.get_logger().info(f"teardown at the thread's nice: back to {before} is not "
                               f"permitted ({exc})")
        return
    node.get_logger().info(f"teardown at nice {before}")


def set_rt_priority(node: Node, priority: int) -> None:
    """SCHED_RR at ``priority`` for every thread of the process: the executor's and DDS's.

    Call it once the node's publishers and subscriptions exist (their DDS threads
    are started by then).  The DDS threads matter: a message reaches the executor
    through Fast DDS's receive threads, and with those left SCHED_OTHER the
    recorder and teleop delayed them -- the realtime round trip's p99 was several
    times longer with the executor thread alone prioritised than with all threads
    (``hopper bench --ros``).  One priority for all: DDS threads above the executor
    made p50 worse.

    Round-robin, not FIFO: at one priority a FIFO thread that does not block keeps
    its core from every other thread of that priority, a lock holder it waits for
    included (Fast DDS's shared-memory transport synchronises through
    boost.interprocess, whose locks can spin; ros/ros_comm#1429 is that livelock in
    ROS 1).  RR's time slice (``/proc/sys/kernel/sched_rr_timeslice_ms``, 100 ms)
    bounds such a wait; threads that block, as these do every tick, never use up a
    slice, so RR costs nothing otherwise.
    Where the kernel's RT throttling is on (its default: ``sched_rt_runtime_us`` 950000
    of ``sched_rt_period_us`` 1000000) it leaves the other processes 5 % of each second
    in any case; where it is off (runtime = period, as on the machine this was measured
    on) only the threads' blocking does.

    Needs root, CAP_SYS_NICE or an rtprio limit; otherwise a warning and no change.
    """
    if priority <= 0:
        return
    param = os.sched_param(int(priority))
    try:
        os.sched_setscheduler(0, os.SCHED_RR, param)
    except (OSError, AttributeError) as exc:
        node.get_logger().warning(f"rt_priority {priority}: {exc}; running unprioritised")
        return
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_RR, param)
        except OSError:        # a thread that has just ended
            pass
    node.get_logger().info(f"threads at SCHED_RR {priority}")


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


def run(node_factory: Callable[[], HopperNode], argv: list[str] | None, doc: str,
        name: str) -> int:
    """``main()`` of every node (``name``: sim, controller, teleop, record): check the
    command line (hopper_sim.ros.usage), init, spin until finished or signalled, clean up."""
    from rclpy.signals import SignalHandlerOptions

    from hopper_sim.ros import usage

    args = list(sys.argv if argv is None else argv)
    prog = usage.prog_name(args[0]) if Path(args[0]).name.startswith("hopper-") else name
    extra = usage.user_args(args)
    if extra and extra[0] in usage.HELP_FLAGS:
        print(usage.help_text(prog, doc, name), end="")
        return 0
    error = usage.argument_error(prog, extra, name)
    if error is not None:
        print(error, file=sys.stderr)
        return 2
    from rclpy.impl.implementation_singleton import rclpy_implementation
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.UnknownROSArgsError as exc:   # inside --ros-args
        print(f"{prog}: unknown ROS argument(s) {exc} (see {prog} --help)", file=sys.stderr)
        return 2
    node: HopperNode | None = None
    executor = None
    code = 1
    try:
        node = node_factory()
        # rclpy keeps -p and params-file values in Node._parameter_overrides
        overridden = list(getattr(node, "_parameter_overrides", None) or ())
        error = usage.unknown_overrides(
            name, [n for n in overridden if not node.has_parameter(n)],
            declare.node_specs(name), declare.known_names())
        if error is not None:
            raise ParameterError(error)
    except (ParameterError, ValueError, OSError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        return 2
    except BaseException:
        rclpy.try_shutdown()
        raise

    def on_signal(signum, _frame):
        node.finish(0, f"{signal.Signals(signum).name}: shutting down")

    node.guard_services()     # before the executor takes the callbacks
    profile = _profiler(name)
    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    try:
        executor = make_executor()
        executor.add_node(node)
        def spin_once(timeout: float) -> None:
            # The boundary of the loop itself: rclpy's own callbacks (the parameter
            # services, a deserializer) raise out of spin_once; count it and go on.
            try:
                executor.spin_once(timeout_sec=timeout)
            except Exception as exc:
                if not rclpy.ok():
                    raise
                # its own kind: rclpy failing before any of our callbacks ran (a request
                # it could not take or convert gets no answer) must not hide in a burst
                # of our callbacks' errors
                node.callback_error("executor", exc, "executor error")

        while node.exit_code is None and rclpy.ok():
            deadline = node.deadline()
            if deadline is not None:
                # paced mode: sleep in the executor until the node's next deadline (events
                # that arrive meanwhile are handled at once), then call it
                wait = deadline - time.monotonic()
                if wait > 0:
                    spin_once(min(wait, 0.1))
                deadline = take_queued(node, spin_once,
                                       node.due_drain if wait > 0 else node.late_drain, deadline)
                if deadline is not None and time.monotonic() >= deadline:
                    node.on_deadline()
                continue
            if node.batch_period is None:
                spin_once(0.1)
                continue
            # batch mode: wake every batch_period and take everything queued.  While
            # the node sleeps here, DDS queues messages without waking this thread.
            start = time.monotonic()
            take_batch(node, spin_once)
            time.sleep(max(0.0, node.batch_period - (time.monotonic() - start)))
    except Exception as exc:  # the node's own loop failed: end it, non-zero
        traceback.print_exc()
        node.finish(1, f"error: {exc}")
    finally:
        if profile is not None:
            profile.disable()
            profile.dump_stats(str(Path(os.environ["HOPPER_PROFILE"]) / f"{name}.prof"))
        try:
            restore_thread_nice(node, node.niced)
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


def _profiler(name: str):
    """``HOPPER_PROFILE=DIR``: cProfile the node's spin loop into DIR/<name>.prof (a
    developer's tool: where the per-step time goes; ``hopper bench --ros`` reports it)."""
    where = os.environ.get("HOPPER_PROFILE")
    if not where:
        return None
    import cProfile
    Path(where).mkdir(parents=True, exist_ok=True)
    profile = cProfile.Profile()
    profile.enable()
    return profile


def monotonic() -> float:
    return time.monotonic()


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
