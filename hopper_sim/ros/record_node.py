"""``record`` node: every hopper topic into a rosbag2 (rosbags writer; no rosbag2 needed).

Subscribes to each topic of ``conventions.TOPIC_TYPES`` (relative names, resolved
in the node's namespace; the bag stores the resolved names) with ``raw=True``: the
CDR bytes of the hopper nodes' own messages (known length) are written as
received; others are checked with the rosbags deserializer and trimmed of the
trailing padding rclpy adds to some (an empty array, a UInt8) but rosbag
readers refuse.  Log time = the
message's header stamp (for stamped types; stamp 0, "now", counts as absent),
else the receive sim time.  The 1:1 companions carry the stamp of their state:
the k-th /hopper/contact that of the k-th /joint_states, the k-th
/hopper/controller_phase that of the k-th /hopper/command, paired by count
whatever order the queues are taken in (a companion that comes first waits for
its primary; "the newest primary taken" put 899 contacts on one stamp with the
recorder lagging under two busy cores).  For the rest (/hopper/desired_height;
/diagnostics, whose stamps are each node's own clock, often wall time), the last
/joint_states stamp (or the node's /clock time, with use_sim_time, if that is
later).

Parameters: ``bag`` (output directory, must not exist), ``storage`` (mcap |
sqlite3), ``topics`` (subset, relative or resolved names; default
all), ``flush_period`` (s of wall time;
0: only at close), ``scenario`` (its name and parameter digest go into the bag's
custom data, with the hopper_sim version; bag.run_metadata).  Each topic's
offered QoS in metadata.yaml is the hopper nodes' (conventions.OFFERED_QOS).

Drawing the robot
-----------------
Every bag also gets /robot_description, /tf_static, /tf and /hopper/markers
(conventions.VIZ_TOPIC_TYPES), made here as robot_state_publisher would: the
URDF is the sim's /robot_description (transient local: the one the sim was
started with), written once with the fixed frames; the moving frames and the
markers come from the recorded /joint_states and /odom (and /hopper/contact for
the foot colour and the CG print) at VIZ_RATE_HZ (hopper_sim.run.frames), each
stamped with its state.  States before the URDF arrived have no frames (counted,
logged at close).  SIGINT/SIGTERM: what is already queued is still written, and what
arrives within 0.3 s, until nothing is queued (5 s at most: RecordNode.drain),
then the bag is closed (metadata.yaml written).

Crash safety
------------
rosbags' MCAP writer keeps the open chunk (up to 1 MiB, ~5 s of the hopper's
topics) in memory and writes through a buffered file; its sqlite3 writer
commits only at close.  So every ``flush_period`` (steady clock, default
0.1 s) the recorder closes the pending chunk and flushes the file (MCAP) or
commits (sqlite3, in WAL mode while recording: no fsync per commit, no hot
journal; rosbags' modes again at close): after SIGKILL the storage file holds
everything up to the last flush (measured: 0-0.12 s lost at 1 kHz).  There is
no ``metadata.yaml`` then and the MCAP file has no summary: ``hopper
bag-repair BAG`` rebuilds a proper bag (the first chunk carries the schema and
channel records, written at subscription time; a kill before the first flush
leaves nothing to repair).  Both flushes use rosbags internals
(``storage.chunk``/``close_chunk``/``bio``, ``storage.conn``); if those are
missing, the recorder warns once, reports WARN on /diagnostics and records
without periodic flushes.  A flush slower than ``flush_period`` is logged.

Non-finite values
-----------------
A bag never holds NaN or inf: a message with one in a float field is dropped,
counted per topic, logged once per burst and reported on /diagnostics
(``hopper_sim: record``, WARN while drops happen).  The screen is cheap per
message: every non-finite float32 or float64 has all eight float32 exponent
bits set in an aligned 32-bit word (CDR aligns both to 4 bytes of the
payload), so a message with no such word is clean; only the few with one
(a double's low half or a negative int can look like one) are
read field by field: by a hot topic's fixed layout when the message has it,
else by the rosbags deserializer.
"""
from __future__ import annotations

import functools
import math
import struct
from collections import deque
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from rosbags.rosbag2 import StoragePlugin, Writer

from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ParameterError
from hopper_sim.ros import declare, diagnostics, qos, spin
from hopper_sim.ros.codec import msg_class
from hopper_sim.ros.node_params import NODE_READ_ONLY, RecordNodeParams
from hopper_sim.run import bag as hbag
from hopper_sim.run import frames, rosbags_compat, wire
from hopper_sim.run.bag import mark_format
from hopper_sim.run.wire import TYPESTORE

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: stamped by each node's own clock (wall time without use_sim_time, this recorder's
#: included): logged at the receive sim time, so the bag's time axis stays the sim's
RECEIVE_TIME = {cv.TOPIC_DIAGNOSTICS}
DIAG_PERIOD = 1.0    #: s (wall) between /diagnostics statuses; WARN this long after a drop
LOG_QUIET = 1.0      #: s: drops closer together than this are one burst, logged once
TOPICS_SPEC = declare.EXTRA["record"]["topics"]
_STAMP = struct.Struct("<iI").unpack_from
SMALL_MESSAGE = 16   #: bytes: at most this long, a message's reading is remembered ...
SMALL_SEEN = 256     #: ... for this many distinct messages per topic
_EXPONENT = 0x7F800000  # float32 exponent bits; also in a float64's high word


@functools.lru_cache(maxsize=256)
def _word_masks(size: int) -> tuple[int, int, int]:
    """Per 32-bit word of a ``size``-byte message: exponent bits, its lowest bit, bit 31."""
    words = (size + 3) // 4

    def rep(w: int) -> int:
        return int.from_bytes(struct.pack("<I", w) * words, "little")
    return rep(_EXPONENT), rep(_EXPONENT & -_EXPONENT), rep(0x80000000)


def may_hold_nonfinite(data: bytes) -> bool:
    """False if no float in the CDR ``data`` can be NaN/inf: no aligned word has all
    exponent bits set.  All words at once, as one integer: z = the exponent bits
    each word lacks; a word lacking none is z's zero field, and subtracting 1 from
    every field borrows into bit 31 of the lowest such word and of no other."""
    if len(data) < 2 or not data[1] & 1:  # big-endian CDR: let the deserializer judge
        return True
    exp, low, top = _word_masks(len(data))
    z = (int.from_bytes(data, "little") & exp) ^ exp
    return bool((z - low) & top)


def all_finite(obj) -> bool:
    """Every float of a rosbags message (nested messages, sequences, arrays) is finite."""
    if isinstance(obj, (float, np.floating)):
        return math.isfinite(obj)
    if isinstance(obj, np.ndarray):
        return obj.dtype.kind not in "fc" or bool(np.isfinite(obj).all())
    if isinstance(obj, (list, tuple)):
        return all(map(all_finite, obj))
    fields = getattr(obj, "__dataclass_fields__", None)
    return not fields or all(all_finite(getattr(obj, f)) for f in fields)


#: the topics of a step (the sim's state, the controller's answer): matched on our side
#: before the first ~/recorded, which a sim given our name waits for (either mode)
PACED = tuple(w.topic for w in wire.STATE) + (cv.TOPIC_COMMAND, cv.TOPIC_CONTROLLER_PHASE)
#: companions (or primaries) held for pairing at most this many: beyond, the other side
#: is not coming (a topic left out, a foreign publisher) and the old rule applies
MAX_UNPAIRED = 10_000
_COMPANION_OF = {prim: comp for comp, prim in cv.COMPANION.items()}


class RecordNode(spin.HopperNode):
    batch_period = 0.01  # take what is queued every 10 ms: one wake-up per batch, not per message

    def progress(self) -> int:
        return self.events + self.flushes    # the flush timer's work counts too

    def __init__(self):
        super().__init__("record")
        self.np = declare.declare_group(self, RecordNodeParams,
                                        read_only=NODE_READ_ONLY["record"])
        v = declare.declare(self, {"topics": TOPICS_SPEC}, read_only=NODE_READ_ONLY["record"])
        flush_period = self.np.flush_period
        if not isinstance(v["topics"], (list, tuple)) or \
                not all(isinstance(x, str) for x in v["topics"]):
            raise ParameterError(f"topics: expected a list of topic names, got {v['topics']!r}")
        topics, unknown = [], []
        for t in (t for t in v["topics"] if t):
            if t not in cv.TOPIC_TYPES:   # a resolved name of this namespace: its table name
                got = cv.relative(t, cv.TOPIC_TYPES)
                if got is None or self.resolve_topic_name(got[1]) != t:
                    unknown.append(t)
                    continue
                t = got[1]
            topics.append(t)
        topics = topics or list(cv.TOPIC_TYPES)
        if unknown:
            raise ParameterError(f"unknown topics {sorted(unknown)}; known: "
                                 f"{sorted(cv.TOPIC_TYPES)} (relative names resolve in this "
                                 f"node's namespace, {self.get_namespace()})")
        v["bag"], v["storage"] = self.np.bag, self.np.storage
        self.path = Path(str(v["bag"]))
        if self.path.exists():
            raise ParameterError(f"{self.path} exists; the bag must be a new directory")
        custom = self._custom_data(self.np.scenario)
        self.writer = Writer(self.path, version=Writer.VERSION_LATEST,
                             storage_plugin=STORAGES[v["storage"]])
        self.writer.open()
        self.write = rosbags_compat.fast_write(self.writer)   # = writer.write, faster
        mark_format(self.writer)
        for key, value in custom.items():
            self.writer.set_custom_data(key, value)
        #: messages written, per topic as the bag names it
        self.counts = dict.fromkeys(map(self.resolve_topic_name, topics), 0)
        self.handled = 0        # messages taken: written, dropped or unreadable
        self.unreadable = 0
        self.flushes = 0
        self.flush_max = 0.0     # s, the longest flush so far
        self.last_fault = -math.inf
        self.faults = diagnostics.Faults(self, LOG_QUIET)
        self.latest = {cv.TOPIC_JOINT_STATES: 0, cv.TOPIC_COMMAND: 0}
        #: the 1:1 companions (cv.COMPANION) recorded with their primary: the k-th
        #: companion is logged at the k-th primary's stamp, whatever order the two
        #: queues are taken in (a companion may arrive a batch after its primary, or
        #: before it).  primary -> stamps not yet paired; companion -> (conn, data)
        #: waiting for their primary
        self.unpaired: dict[str, deque] = {}
        self.waiting: dict[str, deque] = {}
        for comp, prim in cv.COMPANION.items():
            if comp in topics and prim in topics:
                self.unpaired[prim], self.waiting[comp] = deque(), deque()
        self.clock = self.get_clock()
        self.sim_time = self.get_parameter("use_sim_time").value
        self.viz = _Drawing(self)
        for topic in topics:
            type_name = cv.TOPIC_TYPES[topic]
            cls = msg_class(type_name)
            conn = self._add_connection(topic, type_name)
            stamped = next(iter(cls.get_fields_and_field_types())) == "header" and \
                topic not in RECEIVE_TIME
            self.subscribe(cls, topic, self._callback(topic, conn, stamped, wire.CODECS.get(topic)),
                           qos.RECORD_QOS)
        spin.set_rt_priority(self, self.np.rt_priority)   # once its DDS threads exist
        # our readiness, then the newest state written: a sim whose ``recorder`` we are
        # holds its first state for it, and in lockstep keeps pace with us; only then may
        # this thread yield the cores (``nice``): the run waits for a recorder that falls
        # behind instead of outrunning it
        self.recorded_pub = self.create_publisher(msg_class(wire.CLOCK.msgtype),
                                                  cv.PRIVATE_RECORDED, qos.LATCHED_QOS)
        #: the first report says we are ready: our side of the match with the writers of
        #: the sim's states and the controller's answers (a step's messages), and with
        #: every other writer discovered by then (teleop's setpoints)
        self.matched = spin.ReadersMatched(self, [
            (self.readers[self.resolve_topic_name(t)], cv.TOPIC_TYPES[t], t in PACED)
            for t in topics])
        self.reported_ns: int | None = None
        self.niced = spin.set_thread_nice(self, self.np.nice)
        self.flush_period = flush_period
        self._before_close = None   # the flusher's undo before the writer closes
        self._flush = self._flusher() if flush_period > 0 else None
        self.flush_mode = "off" if flush_period == 0 else \
            ("unsupported" if self._flush is None else v["storage"])
        if self._flush is not None:
            self.create_timer(flush_period, self.flush,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diag = diagnostics.Diagnostics(self, DIAG_PERIOD, self._diag_values, self._status)
        self.get_logger().info(f"recording {len(topics)} topics to {self.path}")

    def _add_connection(self, topic: str, type_name: str):
        # the bag stores the resolved name, as ros2 bag record does (/a/odom)
        return self.writer.add_connection(
            self.resolve_topic_name(topic), type_name, typestore=TYPESTORE,
            offered_qos_profiles=rosbags_compat.qos_profiles(cv.OFFERED_QOS.get(topic)))

    @staticmethod
    def _custom_data(scenario: str) -> dict[str, str]:
        """The run's identity (bag.run_metadata) of the ``scenario`` parameter."""
        if not scenario:
            return hbag.run_metadata(None)
        from hopper_sim.run.scenario import ScenarioError, load
        try:
            return hbag.run_metadata(load(scenario))
        except (ScenarioError, OSError) as exc:
            raise ParameterError(f"scenario {scenario!r}: {exc}") from exc

    # --- flushing ---------------------------------------------------------------
    def _flusher(self):
        """The storage's flush (rosbags internals, hopper_sim.run.rosbags_compat), or None."""
        flusher = rosbags_compat.flusher(self.writer)
        if flusher is None:
            self.get_logger().warning(
                f"{type(self.writer.storage).__name__} has none of the rosbags internals this "
                "recorder flushes with: the bag is written only at close (a kill loses it "
                "unless rosbags flushed)")
            return None
        self._before_close = flusher.before_close
        return flusher.flush

    def flush(self) -> None:
        """Put what is written so far on disk (a SIGKILL now loses nothing before it)."""
        if self._flush is not None and self.writer.storage is not None:
            start = spin.monotonic()
            if self._flush():
                self.flushes += 1
                took = spin.monotonic() - start
                self.flush_max = max(self.flush_max, took)
                if took > self.flush_period:   # what a kill may lose has grown by as much
                    self.faults("slow flush", f"{took * 1e3:.0f} ms")

    # --- messages -----------------------------------------------------------------
    def _canonical(self, data: bytes, msgtype: str):
        """(bytes rosbags reads, the message) or None: trimmed of rclpy's end padding."""
        for cut in (0, 4, 8):
            if cut and data[-cut:] != bytes(cut):
                return None
            try:
                msg = TYPESTORE.deserialize_cdr(data[:len(data) - cut], msgtype)
                return data[:len(data) - cut], msg
            except Exception:
                continue
        return None

    @staticmethod
    def _finite(data: bytes, msgtype: str, codec) -> bool | None:
        """Exact check of a suspect message: True finite, False not, None unreadable."""
        if codec is not None:
            values = codec.parse(data)
            if values is not None:
                if not all(map(math.isfinite, values)):
                    return False
                if codec.pack(values) == data:  # every other byte is the template's
                    return True
        try:
            return all_finite(TYPESTORE.deserialize_cdr(data, msgtype))
        except Exception:
            return None

    def _drop(self, topic: str, unreadable: bool) -> None:
        self.handled += 1
        self.unreadable += unreadable
        self.last_fault = spin.monotonic()
        self.faults(f"{'unreadable' if unreadable else 'non-finite'} {topic}",
                    "dropped, not written to the bag")
        self.diag.update()

    def _write(self, conn, name: str, ns: int, data: bytes, observe) -> None:
        try:
            self.write(conn, ns, data)
        except Exception as exc:  # never a crash that leaves a bag without metadata
            self.faults(f"write failed {name}", f"{type(exc).__name__}: {exc}")
            self.handled += 1
            return
        self.counts[name] += 1
        self.handled += 1
        if observe is not None:
            observe(data, ns)

    def _pair_primary(self, topic: str, ns: int) -> None:
        """A primary (/joint_states, /hopper/command) taken at ns: its companion waiting
        for it is written now, or ns waits for the companion."""
        comp = _COMPANION_OF[topic]
        held = self.waiting[comp]
        if held:
            self._write_held(held.popleft(), ns)
        else:
            self.unpaired[topic].append(ns)
            if len(self.unpaired[topic]) > MAX_UNPAIRED:   # its companion is not coming
                self.unpaired[topic].popleft()

    def _write_held(self, held: tuple, ns: int) -> None:
        conn, name, data, observe = held
        self._write(conn, name, ns, data, observe)

    def flush_waiting(self) -> None:
        """Companions whose primary never came: logged at the newest primary's stamp."""
        for comp, held in self.waiting.items():
            while held:
                self._write_held(held.popleft(), self.latest[cv.COMPANION[comp]])

    def _callback(self, topic: str, conn, stamped: bool, codec):
        latest = self.latest
        track = topic in latest
        companion = cv.COMPANION.get(topic, cv.TOPIC_JOINT_STATES)
        paired_primary = topic in self.unpaired
        paired_companion = topic in self.waiting
        size = codec.size if codec is not None else -1
        name = conn.topic   # faults and counts name the topic as the bag does (/a/odom)
        fits = (lambda d: len(d) == size and codec.matches(d)) if codec is not None else \
            (lambda _d: False)
        msgtype = conn.msgtype
        observe = self.viz.observer(topic)
        #: small messages read in full before (a contact, a phase: a few distinct values
        #: at 1 kHz): bytes -> (canonical bytes, ok), so rosbags reads each value once
        seen: dict[bytes, tuple] = {}

        def cb(data: bytes) -> None:
            # Ours (the template's layout: every structural byte as the template's) or
            # read in full by rosbags: a same-length message of another layout would be
            # written unparsed and then fail every reader.
            if not fits(data):
                known = seen.get(data)
                if known is not None:
                    data, ok = known
                else:
                    raw = data
                    got = self._canonical(data, msgtype)
                    if got is not None:
                        data, msg = got
                        ok = not may_hold_nonfinite(data) or all_finite(msg)
                    else:
                        ok = None
                    if len(raw) <= SMALL_MESSAGE and len(seen) < SMALL_SEEN:
                        seen[raw] = (data, ok)
            else:
                ok = not may_hold_nonfinite(data) or self._finite(data, msgtype, codec)
            if not ok:
                self._drop(name, unreadable=ok is None)
                return
            ns = 0
            if stamped and data[1] == 1:  # little-endian CDR: the header stamp leads
                sec, nsec = _STAMP(data, 4)
                ns = sec * cv.NS + nsec
                if sec < 0 or nsec >= cv.NS:
                    # a valid message with a stamp no log time can be (MCAP: uint64 ns):
                    # written, logged at the receive time, counted
                    self.faults(f"stamp out of range {name}", f"sec {sec}, nanosec {nsec}")
                    ns = 0
                elif track and ns > latest[topic]:
                    latest[topic] = ns
            if ns == 0 and paired_companion:
                unpaired = self.unpaired[companion]
                if not unpaired:         # its primary not taken yet: it waits for it
                    held = self.waiting[topic]
                    held.append((conn, name, data, observe))
                    if len(held) > MAX_UNPAIRED:
                        self._write_held(held.popleft(), latest[companion])
                    return
                ns = unpaired.popleft()   # its primary's stamp (0 is one too: t = 0)
            elif ns == 0:
                ns = latest[companion]
                if self.sim_time and companion == cv.TOPIC_JOINT_STATES:
                    ns = max(ns, self.clock.now().nanoseconds)
            self._write(conn, name, ns, data, observe)
            if paired_primary and stamped:
                self._pair_primary(topic, ns)
        return cb

    def after_batch(self) -> None:
        """~/recorded: once we have matched the writers of the lockstep's messages (a
        reader drops what comes before it has matched its writer), then after each
        batch that wrote a newer state, and every batch_period while a long batch
        lasts (spin.take_batch)."""
        ns = self.latest[cv.TOPIC_JOINT_STATES]
        if self.reported_ns is None:
            if not self.matched():
                return
            self.get_logger().info("matched the sim's, the controller's and every other "
                                   "discovered writer: ready (~/recorded)")
        elif ns <= self.reported_ns:
            return
        self.reported_ns = ns
        self.recorded_pub.publish(wire.clock_payload(ns))

    # --- status ---------------------------------------------------------------------
    def dropped(self) -> dict[str, int]:
        """Non-finite messages dropped, per topic (only topics with drops)."""
        prefix = "non-finite "
        return {k[len(prefix):]: n for k, n in self.faults.counts.items() if k.startswith(prefix)}

    def _diag_values(self) -> dict:
        dropped = self.dropped()
        out = {"written": sum(self.counts.values()), "dropped_nonfinite": sum(dropped.values()),
               "unreadable": self.unreadable, "flushes": self.flushes, "flush": self.flush_mode,
               "flush_max_ms": round(self.flush_max * 1e3, 1),
               "slow_flushes": self.faults.counts.get("slow flush", 0), "bag": str(self.path)}
        out.update({f"dropped_nonfinite {t}": n for t, n in dropped.items()})
        out.update(self.boundary_values())
        return out

    def _status(self) -> tuple[int, str]:
        if spin.monotonic() - self.last_fault < DIAG_PERIOD:
            # no counts in the message: a change is published at once, and counts change
            return diagnostics.Diagnostics.WARN, "dropping non-finite or unreadable messages"
        if self.flush_mode == "unsupported":
            return diagnostics.Diagnostics.WARN, "no periodic flush: a kill loses the unflushed bag"
        return diagnostics.Diagnostics.OK, "recording"

    # --- stopping -------------------------------------------------------------------
    def drain(self, executor, settle: float = 0.3, limit: float = 5.0) -> None:
        """After the stop signal: take everything queued and what arrives within
        ``settle`` s (a message in flight at the signal), then stop at the first moment
        nothing is queued.  A recorder that has fallen behind takes its whole backlog:
        all of it was published before the signal.  It stops after ``limit`` s in
        any case (logged): a publisher faster than the recorder would never let the
        queue empty, and the launcher's SIGKILL comes at 13 s.

        An earlier drain stopped 2 s after the signal or 0.3 s after the last message:
        a recorder 351 messages behind on a loaded CI machine (ten recorders at 1 kHz
        on two cores) stopped 351 short of the signal.  "Nothing queued" is two polls
        in a row without progress, so a timer's callback (no progress) between two
        messages is not taken for an empty queue.
        """
        if executor is None:
            return
        start = spin.monotonic()
        first, idle, ended = self.handled, 0, ""
        while not ended:
            before = self.progress()
            executor.spin_once(timeout_sec=0)
            idle = 0 if self.progress() != before else idle + 1
            elapsed = spin.monotonic() - start
            if elapsed >= limit:
                ended = "time limit, still taking"
            elif idle >= 2:
                if elapsed >= settle:
                    ended = "nothing queued"
                else:                     # wait for what may still be in flight
                    before = self.progress()
                    executor.spin_once(timeout_sec=min(0.05, settle - elapsed))
                    idle = 0 if self.progress() != before else idle
        log = self.get_logger().warning if ended.startswith("time") else self.get_logger().info
        log(f"drained {self.handled - first} messages in {spin.monotonic() - start:.2f} s "
            f"after the stop ({ended})")

    def close(self) -> None:
        self.flush_waiting()
        if self._before_close is not None:
            self._before_close()
        self.writer.close()
        if self.viz.missed:
            self.get_logger().warning(f"{self.viz.missed} states before /robot_description "
                                      "arrived: no /tf or markers for them")
        total = sum(self.counts.values())
        dropped = self.dropped()
        self.get_logger().info(
            f"closed {self.path}: {total} messages ({self.unreadable} unreadable and "
            f"{sum(dropped.values())} non-finite dropped, {self.flushes} flushes) "
            + ", ".join(f"{t} {n}" + (f" ({dropped[t]} dropped)" if t in dropped else "")
                        for t, n in self.counts.items()))


class _Drawing:
    """/robot_description, /tf_static, /tf and markers of the recorded states (module doc)."""

    def __init__(self, node: RecordNode) -> None:
        from std_msgs.msg import String
        self.node = node
        self.conns = {t: node._add_connection(t, k) for t, k in cv.VIZ_TOPIC_TYPES.items()}
        self.frames: frames.Frames | None = None
        self.description: str | None = None
        self.joiner = frames.StateJoiner()
        self.missed = 0
        node.subscribe(String, cv.TOPIC_ROBOT_DESCRIPTION, self._on_description, qos.LATCHED_QOS)

    def observer(self, topic: str):
        if topic not in frames.StateJoiner.PARTS:
            return None
        return lambda data, ns: self._observe(topic, data, ns)

    def _on_description(self, data: bytes) -> None:
        text = wire.parse_robot_description(data)
        try:
            if text is None:
                raise urdf_error("not a std_msgs/String")
            if text == self.description:
                return
            fr = frames.Frames.from_urdf(text)
        except ParameterError as exc:
            self.node.faults("robot_description refused", str(exc))
            return
        ns = self.node.latest[cv.TOPIC_JOINT_STATES]
        self.frames, self.description = fr, text
        sec, nsec = divmod(ns, cv.NS)
        self._write(cv.TOPIC_ROBOT_DESCRIPTION, ns, wire.robot_description_payload(text))
        self._write(cv.TOPIC_TF_STATIC, ns, frames.pack(wire.TF_STATIC, fr.tf_static(sec, nsec)))

    def _observe(self, topic: str, data: bytes, ns: int) -> None:
        state = self.joiner.offer(topic, data, ns)
        if state is None:
            return
        if self.frames is None:
            self.missed += 1
            return
        ns, js, odom, contact, cg = state
        sec, nsec = divmod(ns, cv.NS)
        self._write(cv.TOPIC_TF, ns, frames.pack(wire.TF, self.frames.tf(sec, nsec, js, odom)))
        self._write(cv.TOPIC_MARKERS, ns, frames.pack(
            wire.MARKERS, self.frames.markers(sec, nsec, js, odom, contact, cg)))

    def _write(self, topic: str, ns: int, data: bytes) -> None:
        try:
            self.node.write(self.conns[topic], ns, data)
        except Exception as exc:  # never a crash that leaves a bag without metadata
            self.node.faults(f"write failed {topic}", f"{type(exc).__name__}: {exc}")


def urdf_error(detail: str) -> ParameterError:
    from hopper_sim.model.urdf import GeometryError
    return GeometryError(f"robot_description: {detail}")


def main(argv: list[str] | None = None) -> int:
    return spin.run(RecordNode, argv, __doc__, "record")


if __name__ == "__main__":
    import sys
    sys.exit(main())
