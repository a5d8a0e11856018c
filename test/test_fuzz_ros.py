"""Hostile input over real DDS (issue #15): >= 10,000 fuzzed inputs, no node goes down.

sim (realtime) + controller + record run as processes on an isolated ROS_DOMAIN_ID
(``ros_helpers``); a node in the test process sends the inputs of ``fuzz_inputs``
(seeded: the seed is printed, ``HOPPER_FUZZ_SEED=...`` replays a run) on every topic
the three nodes subscribe to, to every parameter they list and to their services,
paced so that the KEEP_LAST queues (depth 10-100) keep all of them.  Acceptance:

* every node process is still up after the burst (the inputs last sent to a node
  that died are in the failure message, with its log's traceback);
* within a second of the burst /odom runs at 1 kHz again: >= 950 states in the next
  second of arrivals, consecutive stamps 1 ms apart;
* no non-finite value in any message the nodes publish on /odom, /joint_states,
  /hopper/command (the fuzzer's own messages there are told apart by their bytes);
* every node's /diagnostics counts the inputs: ``rx <topic>`` = messages taken on that
  subscription (exact where only the fuzzer publishes, and at the recorder for the
  sim's streams: the sim's states + the fuzzer's), its ``fault: <kind>`` counters sum
  to at least the must-refuse inputs it was sent on subscriptions whose queue keeps
  every message, ``param refused`` to at least the parameter sets it had to refuse,
  and ``callback errors`` is reported;
* every parameter set that must be refused was refused (successful False);
* ~/pause(false) releases a hold_at hold;
* the recorder, stopped with SIGINT, leaves a bag that rosbags' Reader opens and every
  message of which deserializes with the ROS2_JAZZY typestore.
"""
from __future__ import annotations

import bisect
import dataclasses
import math
import os
import time
from collections import Counter, defaultdict

import pytest

rclpy = pytest.importorskip("rclpy")

import fuzz_inputs as fz
from ros_helpers import domain, log_tail, procs, ros_env, ros_node, spin_until  # noqa: F401

from hopper_sim.app import launcher
from hopper_sim.model import conventions as cv
from hopper_sim.model.params import IntegratorParams

pytestmark = pytest.mark.ros

N_INPUTS = 10_000     #: at least this many per run (issue #15)
GAP = 0.0025          #: s between inputs outside bursts: ~400/s, far below any queue's drain
NS = 1_000_000_000
DT_NS = 1_000_000     #: the sim's 1 kHz
#: the energy bound's upper limit (IntegratorParams), which the sim runs with here
MAX_ENERGY_HI = next(f for f in dataclasses.fields(IntegratorParams)
                     if f.name == "max_energy").metadata["hi"]
#: subscriptions whose queue keeps every fuzzed message at this pace: all but the
#: controller's state inputs (depth 10, shared with the sim's 1 kHz stream)
#: ``HOPPER_FUZZ_CLASSES=raw bytes,burst`` (names of fuzz_inputs.CLASSES): only those, to
#: replay one class of a failing run (then fewer than N_INPUTS may be sent)
CLASSES = tuple(c.strip() for c in os.environ.get("HOPPER_FUZZ_CLASSES", "").split(",")
                if c.strip()) or fz.CLASSES
assert set(CLASSES) <= set(fz.CLASSES), f"HOPPER_FUZZ_CLASSES: not in {fz.CLASSES}"
#: subscriptions every node has that are not hopper inputs
INFRA = {"/parameter_events"}


class Watch:
    """The nodes' side of the wire: /odom, /joint_states, /hopper/command and /diagnostics.

    Raw subscriptions, parsed with the nodes' codec (run/wire.py) (the fuzzer's own garbage arrives
    here too: whatever the fuzzer published is skipped by its bytes, and nothing here
    may raise on bad bytes).
    """

    def __init__(self, node, own: set):
        from diagnostic_msgs.msg import DiagnosticArray

        from hopper_sim.ros import qos
        from hopper_sim.run import wire
        self.own = own
        self.L = wire.CODECS
        self.odom_wall: list[float] = []
        self.odom_ns: list[int] = []
        self.newest = -1
        self.nonfinite: list[tuple[str, str]] = []
        self.foreign: Counter = Counter()    # node messages not of the fixed layout
        self.cmd: list[tuple[float, int]] = []  # the controller's answers (wall, stamp)
        self.diag: dict[str, tuple[float, str, dict]] = {}
        #: per node, its latest status whose counts are those of its last three or more
        #: statuses, over SETTLE s or more: every input it will ever take is counted in it
        #: (the inputs stopped)
        self.settled: dict[str, tuple[float, str, dict]] = {}
        self.changed: dict[str, dict] = {}   #: per node, what changed in its latest status
        #: per node: its counts, since when, in how many statuses
        self.since: dict[str, tuple[dict, float, int]] = {}
        self.diag_count: Counter = Counter()
        for topic in (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_COMMAND):
            node.create_subscription(fz.msg_class(fz.TOPICS[topic].type_name), topic,
                                     self._make(topic), qos.RECORD_QOS, raw=True)
        node.create_subscription(DiagnosticArray, cv.TOPIC_DIAGNOSTICS, self._diag,
                                 qos.DIAGNOSTICS_QOS, raw=True)

    def _make(self, topic: str):
        layout = self.L[topic]

        def cb(data: bytes) -> None:
            if data in self.own:
                return
            try:
                values = layout.parse(data)
            except Exception:
                values = None
            if values is None or layout.pack(values) != data:
                # not the node's fixed layout: check every float of it
                self.foreign[topic] += 1
                try:
                    msg = fz.typestore().deserialize_cdr(data, fz.TOPICS[topic].type_name)
                except Exception:
                    self.nonfinite.append((topic, f"unreadable: {data[:64].hex()}"))
                    return
                from hopper_sim.ros.record_node import all_finite
                if not all_finite(msg):
                    self.nonfinite.append((topic, repr(msg)[:300]))
                return
            if not all(map(math.isfinite, values)):
                self.nonfinite.append((topic, repr(values)))
            ns = values[0] * NS + values[1]
            if topic == cv.TOPIC_ODOM:
                self.odom_wall.append(time.monotonic())
                self.odom_ns.append(ns)
            elif topic == cv.TOPIC_JOINT_STATES:
                self.newest = max(self.newest, ns)
            else:
                self.cmd.append((time.monotonic(), ns))
        return cb

    def _diag(self, data: bytes) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        try:
            with fz._Quiet():   # the C deserializer prints on the fuzzer's garbage
                msg = deserialize_message(data, DiagnosticArray)
        except Exception:
            return   # the fuzzer's
        for st in msg.status:
            if st.name.startswith("hopper_sim: "):
                name = st.name.split(": ", 1)[1]
                kv = {kv.key: kv.value for kv in st.values}
                before = self.diag.get(name)
                now = time.monotonic()
                self.diag[name] = (now, st.message, kv)
                counts = _rx(kv)
                first = self.since.get(name)
                if first is None or first[0] != counts:
                    if before is not None:
                        a = _rx(before[2])
                        self.changed[name] = {k: (a.get(k), v) for k, v in counts.items()
                                              if a.get(k) != v}
                    self.since[name] = (counts, now, 1)
                else:
                    self.since[name] = (counts, first[1], first[2] + 1)
                    if first[2] + 1 >= 3 and now - first[1] >= SETTLE:
                        self.settled[name] = self.diag[name]
                self.diag_count[name] += 1

    def served(self) -> dict:
        """Per node, the requests its services served, by its latest status."""
        return {n: self.diag[n][2].get("requests served") for n in fz.NODES if n in self.diag}

    def odom_since(self, t: float) -> int:
        return len(self.odom_wall) - bisect.bisect_right(self.odom_wall, t)


#: s a node's counts must stay unchanged over its statuses to be final: a node publishes
#: a status at once on a change of level, so two in a row may be microseconds apart
SETTLE = 1.5
#: the counts judged below: on topics that only the fuzzer and the sim's state stream
#: feed (the controller goes on answering a paused sim's silence; /diagnostics never stop)
JUDGED = tuple(f"rx {cv.resolve(t)}" for t in fz.FUZZER_ONLY + fz.SIM_STREAMS)


def _rx(kv: dict) -> dict:
    """A status's counts of the JUDGED topics."""
    return {k: v for k, v in kv.items() if k in JUDGED}


def _inputs(items, n: int = 8) -> str:
    return "\n    ".join(x.describe() for x in list(items)[:n])


def test_fuzzed_hostile_input_no_node_goes_down(tmp_path, procs, ros_node):
    from rosbags.rosbag2 import Reader
    from std_srvs.srv import SetBool, Trigger

    t_test = time.monotonic()
    rng, seed = fz.make_rng()
    print(f"fuzz seed {seed} (HOPPER_FUZZ_SEED={seed} replays this run)", flush=True)
    dom = domain(60)
    logs = {n: tmp_path / f"{n}.log" for n in fz.NODES}
    kids = {fz.CONTROLLER: procs("controller", ["-p", "wait_for_subscribers:=0"], dom,
                                 logs[fz.CONTROLLER]),
            # The energy bound is the integrator's blow-up detector, not an input check:
            # the fuzzer's pushes, clamped to push_force_max (1000 N for up to 1 s), add
            # up to ~50 kJ each when they happen to line up, and a run of them passes the
            # default 1e5 J with a sound integration (seed 385076159: exit 4).  Raised to
            # its upper bound, so that what is tested is the inputs' handling.
            # Started once the controller and the recorder have matched its streams (a
            # CI run's recorder matched 2.2 s after a sim that did not wait, and missed
            # its first 2245 states: a stream's volatile start is lost, never reported).
            fz.SIM: procs("sim", ["-p", "mode:=realtime", "-p", "start_delay:=0.2",
                                  "-p", "wait_for_subscribers:=2",
                                  "-p", f"integrator.max_energy:={MAX_ENERGY_HI:g}"], dom,
                          logs[fz.SIM]),
            fz.RECORD: procs("record", ["-p", f"bag:={tmp_path / 'bag'}"], dom, logs[fz.RECORD])}
    node, ex = ros_node(dom, "fuzzer")

    def codes() -> dict:
        launcher.reap({k.name: k for k in kids.values()})
        return {n: k.code for n, k in kids.items()}

    driver = fz.Driver(node, ex, newest_stamp=lambda: w.newest,
                       sim_time=lambda: max(w.newest, 0) / 1e9, odom_since=lambda t:
                       w.odom_since(t), codes=codes,
                       served=lambda: w.served())
    w = Watch(node, driver.own)
    assert spin_until(ex, lambda: driver.ready() and len(w.odom_ns) > 500 and
                      set(fz.NODES) <= set(node.get_node_names()), 60), \
        f"nodes not up: {codes()}\n{log_tail(logs[fz.SIM])}"

    # every topic the running nodes subscribe to is fuzzed (the graph has resolved names)
    fuzzed = {cv.resolve(t): spec for t, spec in fz.TOPICS.items()}
    for name in fz.NODES:
        subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, "/")}
        missing = sorted(t for t in subs - INFRA
                         if t not in fuzzed or name not in fuzzed[t].subscribers)
        assert not missing, f"/{name} subscribes to {missing}, which fuzz_inputs.TOPICS lacks"

    print(f"nodes up after {time.monotonic() - t_test:.1f} s", flush=True)
    params = {n: driver.list_params(n) for n in fz.NODES}
    stream_p = [[x for x in fz.param_inputs(rng, n, ps) if x.cls in CLASSES]
                for n, ps in params.items()]
    n_param = sum(map(len, stream_p))
    topic_classes = [c for c in fz.TOPIC_CLASSES if c in CLASSES]
    topics = fz.topic_inputs(rng, max(N_INPUTS - n_param, N_INPUTS // 2) + 600,
                             topic_classes) if topic_classes else []
    inputs = fz.interleave(rng, topics, *stream_p)
    assert len(inputs) >= N_INPUTS or CLASSES != fz.CLASSES
    print(f"{len(inputs)} inputs: {dict(Counter(x.cls for x in inputs))}; parameters "
          f"{ {n: len(p) for n, p in params.items()} }", flush=True)

    t0 = time.monotonic()
    sent = driver.send(inputs, gap=GAP, on_progress=lambda i: i % 2000 or print(
        f"  {i} inputs sent, {time.monotonic() - t0:.1f} s", flush=True))
    # leave it running: no e-stop latched, not paused, no hold
    reset = node.create_client(Trigger, "/controller/reset_estop")
    pause = node.create_client(SetBool, "/sim/pause")
    for cli, req in ((reset, Trigger.Request()), (pause, SetBool.Request(data=False))):
        fut = cli.call_async(req)
        spin_until(ex, fut.done, 5)
    t_end = time.monotonic()
    print(f"sent {sent.total} inputs in {sent.t_end - sent.t_start:.1f} s: "
          f"{dict(sent.per_class)}; not sent (node down) {dict(sent.skipped)}; "
          f"rmw refused to publish {dict(sent.unsendable)}, e.g. "
          f"{list(sent.unsendable_example.values())[:2]}", flush=True)
    if sent.late:   # answered, after fz.ANSWER_WAIT: a figure of the machine's load
        print(f"{len(sent.late)} calls answered late, at most "
              f"{max(d for _, d in sent.late):.1f} s: " + _inputs(x for x, _ in sent.late),
              flush=True)

    # 1. every node process stays up through the burst
    final = codes()
    for name, code in final.items():
        if code is not None and name not in sent.deaths:
            sent.deaths[name] = (code, [x for _, x in sent.log[-25:]])
    assert not sent.deaths, "\n".join(
        f"{n} exited with {code}; the last inputs to it:\n    {_inputs(last[-12:], 12)}\n"
        f"  its log: {log_tail(logs[n])}" for n, (code, last) in sent.deaths.items())
    if CLASSES == fz.CLASSES:
        assert sent.total >= N_INPUTS, f"only {sent.total} inputs sent"

    # 2. /odom at 1 kHz again within a second: the second of arrivals after that one
    w_until = t_end + 2.0
    spin_until(ex, lambda: time.monotonic() > w_until, 3.0)
    lo, hi = bisect.bisect_left(w.odom_wall, t_end + 1.0), bisect.bisect_left(w.odom_wall, w_until)
    window = sorted(set(w.odom_ns[lo:hi]))
    steps = Counter(b - a for a, b in zip(window, window[1:]))
    gaps = list(_gaps(w, sent))
    if w.odom_wall and w.odom_wall[-1] < t_end:   # stopped for good: after which input?
        times = [t for t, _ in sent.log]
        i = max(bisect.bisect_right(times, w.odom_wall[-1]) - 1, 0)
        gaps.insert(0, (t_end - w.odom_wall[-1], sent.log[i][1]))
    assert len(window) >= 950 and set(steps) <= {DT_NS}, (
        f"/odom after the burst: {len(window)} states in 1 s, stamp steps (ns: count) "
        f"{dict(steps.most_common(5))}; {_after_burst(w, t_end)}; /odom stalls during the "
        f"burst, after the input sent last:\n    "
        + "\n    ".join(f"{g:.2f} s after {x.describe()}" for g, x in gaps[:8]))
    answered = sum(1 for t, _ in w.cmd if t > t_end + 1.0 and t < w_until)
    print(f"after the burst: /odom {len(window)} states/s, the controller's answers "
          f"{answered}/s", flush=True)

    # 3. no non-finite value on the wire from the nodes
    assert not w.nonfinite, f"{len(w.nonfinite)} node messages with non-finite values: " \
                            f"{w.nonfinite[:5]}"

    # 4. parameters: what must be refused was, and every set was answered
    if sent.param_unanswered:   # a request that never arrived, or an answer lost?
        print("requests served (the nodes' last statuses): " + ", ".join(
            f"/{n} {served} (executor errors {w.diag[n][2].get('fault: executor error', 0)})"
            for n, served in w.served().items())
            + "; calls sent: " + str(Counter(fz._node_of(x) for _, x in sent.log
                                              if x.kind != "pub")), flush=True)
    assert not sent.param_unanswered, "parameter sets not answered:\n    " + \
        _inputs(x for x, _ in sent.param_unanswered)
    assert not sent.param_accepted, f"{len(sent.param_accepted)} parameter sets accepted that " \
        "must be refused:\n    " + _inputs((x for x, _ in sent.param_accepted), 20)
    assert not sent.misbehaved, f"{len(sent.misbehaved)} misbehaviours, e.g.\n" + "\n".join(
        f"{x.describe()}: {what}" for x, what in sent.misbehaved[:5])
    assert not sent.call_failed, "service calls failed:\n    " + \
        "\n    ".join(f"{x.describe()}: {why}" for x, why in sent.call_failed[:8])

    # 5. /diagnostics count the inputs: pause the sim (its streams stop), then every
    # node's status once its counts have settled (unchanged for SETTLE s: a loaded
    # recorder may still be taking seconds of queued states when the sim pauses)
    fut = pause.call_async(SetBool.Request(data=True))
    spin_until(ex, fut.done, 5)
    t_q = time.monotonic() + 0.5
    settled = spin_until(ex, lambda: all(n in w.settled and w.settled[n][0] > t_q + 0.2
                                         for n in fz.NODES), 30)
    assert settled, f"counts still changing 30 s after the pause: {sorted(w.settled)} " \
        f"settled; the last changes: {w.changed}"
    w.diag.update(w.settled)
    problems = []
    seen: dict[str, list] = defaultdict(list)    # topic -> [(node, rx)]
    recorder_rx: dict[str, tuple[int, int]] = {}    # sim stream -> (rx, the sim's states)
    for name in fz.NODES:
        if name not in w.diag:
            problems.append(f"/{name}: no /diagnostics")
            continue
        _, _, kv = w.diag[name]
        for key in ("param refused", "callback errors"):
            if key not in kv:
                problems.append(f"/{name}: no '{key}' in its diagnostics ({sorted(kv)})")
        # Between processes Fast DDS drops some malformed payloads (a cut or flipped
        # encapsulation header) before any reader sees them: a node counts what is
        # delivered.  Every delivered input is taken (rx), and every delivered one that
        # must be refused is counted as a fault: of what a node took on a topic, at
        # most the well-formed inputs may go uncounted.
        uncounted = 0
        for topic, spec in fz.TOPICS.items():
            if name not in spec.subscribers:
                continue
            rx = kv.get(f"rx {cv.resolve(topic)}")   # the nodes run at the root
            if rx is None:
                problems.append(f"/{name}: no 'rx {cv.resolve(topic)}' in its diagnostics")
                continue
            rx, n_sent = int(rx), sent.per_topic[topic]
            if topic in fz.FUZZER_ONLY:
                if rx > n_sent:
                    problems.append(f"/{name}: rx {topic} = {rx} > {n_sent} sent")
                seen[topic].append((name, rx))
                fine = n_sent - sum(1 for x in sent.refuse[name]
                                    if x.kind == "pub" and x.target == topic)
                uncounted += max(0, rx - fine)
            elif name == fz.RECORD and topic in fz.SIM_STREAMS:
                # At most what was sent; at least what the bag holds (judged below, once
                # it is closed).  Not "every state": a recorder stalled past the sim's 1 s
                # of history under this load loses states in DDS, and this rmw cannot
                # count them (spin.HopperNode.subscribe); the bag tests ask for every state.
                states = int(w.diag[fz.SIM][2].get("states", -1))
                if not rx <= states + n_sent:
                    problems.append(f"/{name}: rx {topic} = {rx} > the sim's {states} states "
                                    f"and {n_sent} of the fuzzer's")
                recorder_rx[cv.resolve(topic)] = (rx, states)
        faults = sum(int(v) for k, v in kv.items()
                     if k.startswith("fault: ") and "param" not in k)
        if faults < uncounted:
            problems.append(f"/{name}: faults counted {faults} < {uncounted} delivered inputs "
                            "that must be refused")
        must_p = sum(1 for x in sent.refuse[name] if x.kind == "param")
        if int(kv.get("param refused", -1)) < must_p:
            problems.append(f"/{name}: param refused {kv.get('param refused')} < {must_p} "
                            f"parameter sets it had to refuse")
        print(f"/{name} diagnostics: " + ", ".join(f"{k}={v}" for k, v in sorted(kv.items())
                                                  if k.startswith(("rx ", "fault", "param",
                                                                   "callback"))), flush=True)
    for topic, counts in seen.items():   # independent processes, the same deliveries
        if len({rx for _, rx in counts}) > 1:
            problems.append(f"rx {topic} differs between the nodes: {counts}")
    assert not problems, "\n".join(problems)

    # 6. the bag: SIGINT, then every message deserializes with rosbags
    launcher.stop({"record": kids[fz.RECORD]}, ["record"], sigint_wait=15.0)
    assert kids[fz.RECORD].code == 0, log_tail(logs[fz.RECORD])
    bad, n = [], 0
    store = fz.typestore()
    in_bag: Counter = Counter()
    with Reader(tmp_path / "bag") as reader:
        for conn, t, data in reader.messages():
            n += 1
            in_bag[conn.topic] += 1
            try:
                store.deserialize_cdr(data, conn.msgtype)
            except Exception as exc:
                bad.append((conn.topic, t, data[:48].hex(), type(exc).__name__))
    assert n > 1000 and not bad, f"{len(bad)} of {n} bag messages do not deserialize: {bad[:5]}"
    # the recorder wrote only what it took (and counted)
    short = {t: (rx, in_bag[t]) for t, (rx, _) in recorder_rx.items() if in_bag[t] > rx}
    assert len(recorder_rx) == len(fz.SIM_STREAMS) and not short, \
        f"bag holds more than /record took (topic: (rx, in the bag)): {short}"
    print("sim streams in the bag (rx, written, the sim's states): " + ", ".join(
        f"{t} {rx}/{in_bag[t]}/{states}" for t, (rx, states) in recorder_rx.items()), flush=True)


def _after_burst(w: Watch, t_end: float) -> str:
    """What tells a sim that fell behind from an observer that lost messages or a busy
    machine: per wall second after the burst, the states that arrived and how far the
    newest stamp advanced (ms; 1000 at real time), the load average and the busiest
    processes."""
    import subprocess

    def newest(t: float) -> int:
        i = bisect.bisect_right(w.odom_wall, t)
        return max(w.odom_ns[:i], default=-1)

    arrived = [bisect.bisect_left(w.odom_wall, t_end + k + 1)
               - bisect.bisect_left(w.odom_wall, t_end + k) for k in range(2)]
    advance = [(newest(t_end + k + 1) - newest(t_end + k)) / 1e6 for k in range(2)]
    try:
        top = subprocess.run(["ps", "-eo", "pcpu,etime,args", "--sort=-pcpu"], text=True,
                             capture_output=True, timeout=5).stdout.splitlines()[1:6]
    except (OSError, subprocess.SubprocessError) as exc:
        top = [f"ps: {exc}"]
    return (f"per second after it: arrived {arrived}, newest stamp advanced {advance} ms; "
            f"load average {os.getloadavg()}; busiest (%CPU, elapsed, command): "
            + " | ".join(" ".join(line.split())[:100] for line in top))


def _gaps(w: Watch, sent: fz.Sent, stall: float = 0.1):
    """(stall length, the input sent last before it) of every /odom stall > 0.1 s."""
    times = [t for t, _ in sent.log]
    for a, b in zip(w.odom_wall, w.odom_wall[1:]):
        if b - a > stall and a >= sent.t_start:
            i = bisect.bisect_right(times, a) - 1
            if i >= 0:
                yield b - a, sent.log[i][1]
