"""Hostile inputs for the hopper nodes (issue #15) and a driver that sends them.

Every input is an :class:`Input`: its class (``CLASSES``), what it goes to (a topic, a
node's parameter, a service), its payload and the nodes that must *count* it as a
fault (refuse or clamp it, and say so on /diagnostics).  The generators are seeded
(``make_rng``: ``HOPPER_FUZZ_SEED`` overrides a fresh seed, which the caller prints)
and are also offered as hypothesis strategies (:func:`strategy`), so the same
generators drive the DDS fuzz test and property tests of the generators themselves.

Which node must count an input as a fault (``Input.refuse``), by the readings of the
node docs and of issue #15:
* bytes that rclpy cannot deserialize: every subscriber of the topic but the recorder
  (a node must not die of them, and must say it took a bad one); the recorder: bytes
  that rosbags cannot deserialize (trimmed of rclpy's zero end padding, as it does) --
  it must not write what the bag's readers cannot read;
* a non-finite value in a field the subscriber reads (the recorder reads every field):
  every subscriber -- "bad input gets a clear error or a logged, clamped value";
* a finite but absurd magnitude (|x| >= 1e6 N m torque, 1e4 N push, 1e300 setpoints)
  at the node that acts on it (sim: effort and push; controller: setpoints): clamped
  or refused, counted either way -- the sim's energy guard must not be the clamp;
* a parameter set with a type code outside rcl_interfaces' enum, a NOT_SET value (that
  undeclares the parameter), any set of a read-only parameter, or, for a numeric
  parameter, a value that is not a finite number of sane magnitude (NaN, inf, 1e308,
  5e-324, a string, a bool, an array), for a bool parameter a non-bool, for a string
  parameter a non-string: refused (SetParametersResult.successful False) and counted.
Boundary stamps (negative, zero, far future, nanosec >= 1e9), -0.0 and denormals in
messages are sent but not classed as must-refuse: the node may use, clamp or drop
them, as long as it neither dies nor writes a bag that cannot be read back.
"""
from __future__ import annotations

import math
import os
import random
import struct
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hopper_sim.model import conventions as cv

# ---------------------------------------------------------------------------- classes
RAW = "raw bytes"
TRUNCATED = "truncated cdr"
BITFLIP = "bit-flipped cdr"
LAYOUT = "other layout at template length"
BOUNDARY = "boundary floats"
STAMP = "boundary stamps"
EFFORT = "huge finite effort"
PARAM = "parameter values"
PARAM_TYPE = "parameter type codes"
SERVICE = "services and e-stop"
BURST = "burst"
CLASSES = (RAW, TRUNCATED, BITFLIP, LAYOUT, BOUNDARY, STAMP, EFFORT, PARAM, PARAM_TYPE,
           SERVICE, BURST)
#: the classes made from topics alone (parameters need the running nodes' lists)
TOPIC_CLASSES = (RAW, TRUNCATED, BITFLIP, LAYOUT, BOUNDARY, STAMP, EFFORT, SERVICE, BURST)

NONFINITE = (math.nan, math.inf, -math.inf)
#: finite boundary floats: signed zero, the smallest denormal, the largest magnitudes
EDGE = (-0.0, 5e-324, -5e-324, 1e308, -1e308, 2.2250738585072014e-308)
HUGE_TORQUE = 1e6   #: N m, finite but beyond any hip actuator (issue #15, class 7)
HUGE_PUSH = 1e4     #: N on the body CG, likewise
CDR_LE = b"\x00\x01\x00\x00"   #: encapsulation header: CDR, little endian
INT32_MIN, INT32_MAX, UINT32_MAX = -2 ** 31, 2 ** 31 - 1, 2 ** 32 - 1
SEC_FAR = INT32_MAX  #: far future: 2038, the last second an int32 stamp holds


def make_rng(default: int | None = None) -> tuple[random.Random, int]:
    """(rng, seed): ``HOPPER_FUZZ_SEED`` if set, else ``default``, else a fresh seed."""
    env = os.environ.get("HOPPER_FUZZ_SEED", "").strip()
    seed = int(env) if env else (default if default is not None
                                 else random.SystemRandom().randrange(2 ** 32))
    return random.Random(seed), seed


# ----------------------------------------------------------------------------- inputs
@dataclass
class Input:
    """One hostile input.

    kind: ``pub`` (``target`` a topic; ``payload`` bytes, or a message whose header is
    stamped at send time with the newest sim state when ``live``), ``param``
    (``target`` a node; ``payload`` an rcl_interfaces/Parameter), ``call`` (``target``
    a service name; ``payload`` the request), ``hold`` (``target`` the sim: hold_at just
    ahead of the sim time, then ~/pause(false) must release it).
    """

    cls: str
    kind: str
    target: str
    payload: Any
    refuse: frozenset = frozenset()
    note: str = ""
    live: bool = False
    burst: int = 0            #: inputs with the same non-zero id go out back to back

    def describe(self) -> str:
        p = self.payload
        if isinstance(p, (bytes, bytearray)):
            text = p.hex() if len(p) <= 48 else p[:48].hex() + f"... ({len(p)} bytes)"
            return f"[{self.cls}] pub {self.target}: {self.note}: {text}"
        if self.kind == "param":
            return f"[{self.cls}] param /{self.target} {p.name} = {_param_repr(p.value)}" + \
                (f" ({self.note})" if self.note else "")
        stamp = " (stamped with the newest state)" if self.live else ""
        return f"[{self.cls}] {self.kind} {self.target}: {self.note}{stamp}"


def _param_repr(v) -> str:
    from rcl_interfaces.msg import ParameterType as T
    names = {T.PARAMETER_BOOL: "bool_value", T.PARAMETER_INTEGER: "integer_value",
             T.PARAMETER_DOUBLE: "double_value", T.PARAMETER_STRING: "string_value",
             T.PARAMETER_BYTE_ARRAY: "byte_array_value", T.PARAMETER_BOOL_ARRAY: "bool_array_value",
             T.PARAMETER_INTEGER_ARRAY: "integer_array_value",
             T.PARAMETER_DOUBLE_ARRAY: "double_array_value",
             T.PARAMETER_STRING_ARRAY: "string_array_value"}
    if v.type in names:
        val = getattr(v, names[v.type])
        if not isinstance(val, (bool, int, float, str)):
            val = list(val)
        text = repr(val)
        return f"type {v.type} {text[:60]}{'...' if len(text) > 60 else ''}"
    return f"type code {v.type} (double_value {v.double_value})"


# ----------------------------------------------------------------------------- topics
@dataclass(frozen=True)
class TopicSpec:
    type_name: str
    subscribers: tuple[str, ...]      #: nodes (of sim, controller, record) that subscribe
    floats: tuple[str, ...] = ()      #: float fields the non-recorder subscribers read
    stamped: bool = False
    frame: str = ""
    depth: int = 100                  #: the shallowest subscription's queue
    latched: bool = False             #: subscribed transient local (a volatile writer won't match)


SIM, CONTROLLER, RECORD = "sim", "controller", "record"
NODES = (SIM, CONTROLLER, RECORD)
_J = cv.JOINT_NAMES
#: every topic a node of sim + controller + record subscribes to (test_fuzz_ros checks the
#: running nodes' subscriptions against it), and /clock (teleop's, and rclpy's with
#: use_sim_time)
TOPICS: dict[str, TopicSpec] = {
    cv.TOPIC_COMMAND: TopicSpec("sensor_msgs/msg/JointState", (SIM, RECORD),
                                ("effort[0]", "position[1]"), True),
    cv.TOPIC_PUSH: TopicSpec("geometry_msgs/msg/WrenchStamped", (SIM,),
                             ("wrench.force.x", "wrench.force.z"), True, cv.FRAME_ODOM),
    cv.TOPIC_JOINT_STATES: TopicSpec("sensor_msgs/msg/JointState", (CONTROLLER, RECORD),
                                     tuple(f"{f}[{i}]" for f in ("position", "velocity")
                                           for i in range(3)), True, depth=10),
    cv.TOPIC_ODOM: TopicSpec("nav_msgs/msg/Odometry", (CONTROLLER, RECORD),
                             ("pose.pose.position.x", "pose.pose.position.z",
                              "pose.pose.orientation.y", "pose.pose.orientation.w",
                              "twist.twist.linear.x", "twist.twist.linear.z",
                              "twist.twist.angular.y"), True, cv.FRAME_ODOM, depth=10),
    cv.TOPIC_CONTACT: TopicSpec("std_msgs/msg/UInt8", (CONTROLLER, RECORD), depth=10),
    cv.TOPIC_CMD_VEL: TopicSpec("geometry_msgs/msg/TwistStamped", (CONTROLLER, RECORD),
                                ("twist.linear.x",), True, cv.FRAME_BASE),
    cv.TOPIC_DESIRED_HEIGHT: TopicSpec("std_msgs/msg/Float64", (CONTROLLER, RECORD), ("data",)),
    cv.TOPIC_DESIRED_POSITION: TopicSpec("geometry_msgs/msg/PointStamped", (CONTROLLER, RECORD),
                                         ("point.x",), True, cv.FRAME_ODOM),
    cv.TOPIC_ESTOP: TopicSpec("std_msgs/msg/Bool", (CONTROLLER, RECORD), depth=10),
    cv.TOPIC_FOOT: TopicSpec("geometry_msgs/msg/PointStamped", (RECORD,),
                             ("point.x", "point.z"), True, cv.FRAME_ODOM, depth=2000),
    cv.TOPIC_FOOT_WRENCH: TopicSpec("geometry_msgs/msg/WrenchStamped", (RECORD,),
                                    ("wrench.force.x", "wrench.force.z"), True, cv.FRAME_ODOM,
                                    depth=2000),
    cv.TOPIC_CONTROLLER_PHASE: TopicSpec("std_msgs/msg/UInt8", (RECORD,), depth=2000),
    cv.TOPIC_DIAGNOSTICS: TopicSpec("diagnostic_msgs/msg/DiagnosticArray", (RECORD,),
                                    depth=2000),
    cv.TOPIC_CLOCK: TopicSpec("rosgraph_msgs/msg/Clock", ()),
    # the recorder takes the URDF it draws the bag's frames with from here
    cv.TOPIC_ROBOT_DESCRIPTION: TopicSpec("std_msgs/msg/String", (RECORD,), depth=1,
                                          latched=True),
}
#: topics no node publishes: only the fuzzer's messages arrive there (counts must match)
FUZZER_ONLY = (cv.TOPIC_PUSH, cv.TOPIC_CMD_VEL, cv.TOPIC_DESIRED_HEIGHT,
               cv.TOPIC_DESIRED_POSITION, cv.TOPIC_ESTOP)
#: topics the sim publishes once per state (the recorder's counts: states + ours)
SIM_STREAMS = (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT, cv.TOPIC_FOOT,
               cv.TOPIC_FOOT_WRENCH)
#: the nodes' services the fuzzer calls (interleaved with everything else)
SERVICES = {"/sim/pause": "std_srvs/srv/SetBool", "/sim/reset": "std_srvs/srv/Trigger",
            "/controller/reset": "std_srvs/srv/Trigger",
            "/controller/reset_estop": "std_srvs/srv/Trigger"}


def msg_class(type_name: str):
    import importlib
    pkg, sub, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def _locate(msg, path: str):
    *head, last = path.split(".")
    obj = msg
    for part in head:
        obj = getattr(obj, part)
    if last.endswith("]"):
        name, idx = last[:-1].split("[")
        return obj, name, int(idx)
    return obj, last, None


def set_field(msg, path: str, value) -> None:
    obj, name, idx = _locate(msg, path)
    if idx is None:
        setattr(obj, name, value)
    else:
        arr = list(getattr(obj, name))
        arr[idx] = value
        setattr(obj, name, arr)


def typical(topic: str):
    """A well-formed message of ``topic`` as the hopper nodes send it (finite, stamp 0)."""
    spec = TOPICS[topic]
    m = msg_class(spec.type_name)()
    if topic == cv.TOPIC_COMMAND:
        m.name, m.position, m.effort = [cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR], [0.0, 0.05], [0.0, 0.0]
    elif topic == cv.TOPIC_JOINT_STATES:
        m.name, m.position, m.velocity, m.effort = list(_J), [0.0, 0.5, 0.05], [0.0] * 3, [0.0] * 3
    elif topic == cv.TOPIC_ODOM:
        m.child_frame_id = cv.FRAME_BASE
        m.pose.pose.position.z, m.pose.pose.orientation.w = 0.6, 1.0
    elif topic == cv.TOPIC_DESIRED_HEIGHT:
        m.data = 0.5
    elif topic == cv.TOPIC_DIAGNOSTICS:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        m.status = [DiagnosticStatus(name="fuzz: probe", message="fuzz", hardware_id="fuzz",
                                     values=[KeyValue(key="k", value="v")])]
    if spec.frame and hasattr(m, "header"):
        m.header.frame_id = spec.frame
    return m


def serialize(msg) -> bytes:
    """CDR of an rclpy message, alignment padding zeroed (rclpy leaves whatever its buffer
    held there: a seed must replay the same bytes), via rosbags' serializer."""
    from rclpy.serialization import serialize_message
    type_name = msg.__class__.__module__.split(".")[0] + "/msg/" + msg.__class__.__name__
    store = typestore()
    raw = bytes(serialize_message(msg))
    for cut in range(17):  # rclpy pads some (an empty array) at the end: rosbags does not
        try:
            back = store.deserialize_cdr(raw[:len(raw) - cut], type_name)
        except Exception:
            continue
        return bytes(store.serialize_cdr(back, type_name))
    raise ValueError(f"{type_name}: rosbags cannot read rclpy's serialization")


_BASE: dict[str, bytes] = {}


def base_bytes(topic: str) -> bytes:
    """The valid CDR every mutation starts from: the node's fixed template where it has one."""
    if topic not in _BASE:
        from hopper_sim.run import wire
        codec = wire.CODECS.get(topic)
        _BASE[topic] = codec.template if codec is not None else serialize(typical(topic))
    return _BASE[topic]


class _Quiet:
    """fd 2 silenced: rclpy's C deserializer prints on every bad probe."""

    def __enter__(self):
        import sys
        sys.stderr.flush()
        self.saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)

    def __exit__(self, *exc):
        os.dup2(self.saved, 2)
        os.close(self.saved)


_STORE: list = []


def typestore():
    """rosbags' typestore of the bag check (Stores.ROS2_JAZZY)."""
    if not _STORE:
        from rosbags.typesys import Stores, get_typestore
        _STORE.append(get_typestore(Stores.ROS2_JAZZY))
    return _STORE[0]


def readable(topic: str, data: bytes) -> tuple[bool, bool]:
    """(rclpy deserializes it, rosbags' jazzy typestore deserializes it)."""
    from rclpy.serialization import deserialize_message
    spec = TOPICS[topic]
    with _Quiet():
        try:
            deserialize_message(data, msg_class(spec.type_name))
            ok_rclpy = True
        except Exception:
            ok_rclpy = False
    ok_rosbags = False
    for cut in (0, 4, 8):   # the recorder trims rclpy's zero end padding, no more
        if cut and (len(data) < cut or data[-cut:] != bytes(cut)):
            break
        try:
            typestore().deserialize_cdr(data[:len(data) - cut], spec.type_name)
            ok_rosbags = True
            break
        except Exception:
            continue
    return ok_rclpy, ok_rosbags


def _garbage(cls: str, topic: str, data: bytes, note: str, burst: int = 0) -> Input:
    ok_rclpy, ok_rosbags = readable(topic, data)
    # the nodes read with rclpy; the recorder writes what rosbags reads back
    refuse = frozenset(n for n in TOPICS[topic].subscribers
                       if not (ok_rosbags if n == RECORD else ok_rclpy))
    return Input(cls, "pub", topic, bytes(data), refuse, note, burst=burst)


def raw_input(rng: random.Random, topic: str, burst: int = 0) -> Input:
    n = rng.choice([0, 1, 3, 4, 5, 8, rng.randrange(0, 2 * len(base_bytes(topic)) + 16)])
    data = bytes(rng.getrandbits(8) for _ in range(n))
    if n >= 4 and rng.random() < 0.5:
        data = CDR_LE + data[4:]      # a valid header: the body is what is garbage
    return _garbage(BURST if burst else RAW, topic, data, f"{n} random bytes", burst)


def truncated_input(rng: random.Random, topic: str, burst: int = 0) -> Input:
    base = base_bytes(topic)
    n = rng.randrange(0, len(base))
    return _garbage(BURST if burst else TRUNCATED, topic, base[:n],
                    f"valid CDR cut to {n} of {len(base)} bytes", burst)


def bitflip_input(rng: random.Random, topic: str, burst: int = 0) -> Input:
    data = bytearray(base_bytes(topic))
    bits = sorted(rng.sample(range(8 * len(data)), min(rng.choice([1, 1, 2, 4, 8]),
                                                        8 * len(data))))
    for b in bits:
        data[b // 8] ^= 1 << (b % 8)
    return _garbage(BURST if burst else BITFLIP, topic, bytes(data),
                    f"valid CDR with bits {bits} flipped", burst)


def layout_input(rng: random.Random, topic: str) -> Input:
    """Bytes of the fixed template's length whose layout differs (class 6)."""
    base = base_bytes(topic)
    r = rng.random()
    if r < 0.4 or len(base) < 8:    # garbage body behind a valid header
        data = CDR_LE + bytes(rng.getrandbits(8) for _ in range(len(base) - 4))
        note = "random body, template length"
    elif r < 0.7:  # the template with a string length or a sequence length changed
        data = bytearray(base)
        words = [i for i in range(4, len(base) - 3, 4)
                 if 0 < struct.unpack_from("<I", base, i)[0] < 64]
        i = rng.choice(words) if words else 4
        struct.pack_into("<I", data, i, rng.choice([0, 1, 2, 7, 255, 2 ** 31, UINT32_MAX]))
        data = bytes(data)
        note = f"template with the length word at {i} changed"
    else:          # another valid message of the type, padded / cut to the length
        other = serialize(_other_layout(rng, topic))
        data = (other + bytes(len(base)))[:len(base)]
        note = "another layout of the type, padded/cut to the template length"
    return _garbage(LAYOUT, topic, data, note)


def _other_layout(rng: random.Random, topic: str):
    m = typical(topic)
    if hasattr(m, "name") and hasattr(m, "effort"):
        m.name = [rng.choice(["knee", "hip", "", "x" * 9]) for _ in range(rng.randrange(4))]
        m.position = [0.5] * rng.randrange(4)
        m.effort = [1.0] * rng.randrange(4)
    elif hasattr(m, "header"):
        m.header.frame_id = rng.choice(["", "map", "x" * rng.randrange(1, 40)])
    return m


def boundary_input(rng: random.Random, topic: str) -> Input | None:
    """A well-formed message with a non-finite or edge float in a field its readers read."""
    spec = TOPICS[topic]
    if not spec.floats:
        return None
    m = typical(topic)
    path = rng.choice(spec.floats)
    value = rng.choice(NONFINITE + EDGE)
    set_field(m, path, value)
    bad = not math.isfinite(value)
    huge = abs(value) >= 1e300 and topic in (cv.TOPIC_COMMAND, cv.TOPIC_PUSH, cv.TOPIC_CMD_VEL,
                                             cv.TOPIC_DESIRED_HEIGHT, cv.TOPIC_DESIRED_POSITION)
    if topic == cv.TOPIC_COMMAND and path == "position[1]":
        huge = False   # chi beyond the stroke: the sim clamps it (counted), so it is counted
        bad = bad or abs(value) >= 1e300
    refuse = frozenset(spec.subscribers) if bad else \
        frozenset(n for n in spec.subscribers if n != RECORD) if huge else frozenset()
    return Input(BOUNDARY, "pub", topic, m, refuse, f"{path} = {value!r}",
                 live=spec.stamped and rng.random() < 0.8)


def stamp_input(rng: random.Random, topic: str) -> Input | None:
    """A well-formed, finite message with a negative, zero, far-future or out-of-range stamp."""
    spec = TOPICS[topic]
    if not spec.stamped and topic != cv.TOPIC_CLOCK:
        return None
    m = typical(topic)
    sec, nsec = rng.choice([(-1, 0), (INT32_MIN, 0), (-1, 999_999_999), (0, 0), (0, 1),
                            (SEC_FAR, 999_999_999), (SEC_FAR, UINT32_MAX), (0, UINT32_MAX),
                            (rng.randrange(INT32_MIN, 0), rng.randrange(10 ** 9)),
                            (rng.randrange(10 ** 6, SEC_FAR), rng.randrange(10 ** 9))])
    st = m.clock if topic == cv.TOPIC_CLOCK else m.header.stamp
    st.sec, st.nanosec = sec, nsec
    return Input(STAMP, "pub", topic, m, frozenset(), f"stamp sec={sec} nanosec={nsec}")


def effort_input(rng: random.Random) -> Input:
    """Finite but unbounded effort: hip torque on /hopper/command, force on /hopper/push."""
    if rng.random() < 0.6:
        m = typical(cv.TOPIC_COMMAND)
        tau = rng.choice([1, -1]) * rng.choice([HUGE_TORQUE, 1e9, 1e200, 1e308])
        m.effort = [tau, 0.0]
        return Input(EFFORT, "pub", cv.TOPIC_COMMAND, m, frozenset({SIM}), f"tau = {tau:g} N m",
                     live=True)
    m = typical(cv.TOPIC_PUSH)
    f = rng.choice([1, -1]) * rng.choice([HUGE_PUSH, 1e6, 1e200, 1e308])
    setattr(m.wrench.force, rng.choice("xz"), f)
    return Input(EFFORT, "pub", cv.TOPIC_PUSH, m, frozenset({SIM}), f"push {f:g} N")


def service_inputs(rng: random.Random) -> list[Input]:
    """One interleaved step of the nodes' services and the e-stop; the e-stop latch and
    the pause are always released by the end of the step."""
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool, Trigger
    r = rng.random()
    if r < 0.3:
        return [Input(SERVICE, "call", "/sim/pause", SetBool.Request(data=True), note="pause"),
                Input(SERVICE, "call", "/sim/pause", SetBool.Request(data=False), note="resume")]
    if r < 0.45:
        return [Input(SERVICE, "call", rng.choice(["/sim/reset", "/controller/reset"]),
                      Trigger.Request(), note="reset")]
    if r < 0.75:
        return [Input(SERVICE, "pub", cv.TOPIC_ESTOP, Bool(data=True), note="e-stop True"),
                Input(SERVICE, "pub", cv.TOPIC_ESTOP, Bool(data=False), note="e-stop False"),
                Input(SERVICE, "call", "/controller/reset_estop", Trigger.Request(),
                      note="reset_estop")]
    if r < 0.97:
        return [Input(SERVICE, "call", "/controller/reset_estop", Trigger.Request(),
                      note="reset_estop (none active)"),
                Input(SERVICE, "call", "/sim/pause", SetBool.Request(data=False),
                      note="resume (not paused)")]
    return [Input(SERVICE, "hold", SIM, 0.05, note="hold_at = sim time + 0.05 s, "
                  "then ~/pause(false) must release the hold")]


def topic_inputs(rng: random.Random, n: int, classes: Sequence[str] = TOPIC_CLASSES,
                 topics: Sequence[str] | None = None) -> list[Input]:
    """``n`` (about: bursts and service steps add several) inputs of the topic classes."""
    topics = list(topics or TOPICS)
    out: list[Input] = []
    burst_id = 0
    weights = {RAW: 3, TRUNCATED: 3, BITFLIP: 3, LAYOUT: 2, BOUNDARY: 3, STAMP: 1, EFFORT: 1,
               SERVICE: 0.3, BURST: 0.1}
    pool = [c for c in classes if c in weights]
    w = [weights[c] for c in pool]
    while len(out) < n:
        cls = rng.choices(pool, w)[0]
        topic = rng.choice(topics)
        if cls == RAW:
            out.append(raw_input(rng, topic))
        elif cls == TRUNCATED:
            out.append(truncated_input(rng, topic))
        elif cls == BITFLIP:
            out.append(bitflip_input(rng, topic))
        elif cls == LAYOUT:
            out.append(layout_input(rng, topic))
        elif cls == BOUNDARY:
            x = boundary_input(rng, topic)
            if x is not None:
                out.append(x)
        elif cls == STAMP:
            x = stamp_input(rng, topic)
            if x is not None:
                out.append(x)
        elif cls == EFFORT:
            out.append(effort_input(rng))
        elif cls == SERVICE:
            out.extend(service_inputs(rng))
        elif cls == BURST:
            burst_id += 1
            spec = TOPICS[topic]
            # back to back, but no more than half the shallowest queue: QoS keeps them all
            size = max(2, min(40, spec.depth // 2))
            make = rng.choice([raw_input, truncated_input, bitflip_input])
            out.extend(make(rng, topic, burst=burst_id) for _ in range(size))
    return out


# ------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ParamInfo:
    name: str
    type: int          #: rcl_interfaces ParameterType of its current value
    value: Any         #: the current rcl_interfaces/ParameterValue (restored after a slip)
    read_only: bool


def _pv(type_: int, **kw):
    from rcl_interfaces.msg import ParameterValue
    return ParameterValue(type=type_, **kw)


def param_values(rng: random.Random, info: ParamInfo) -> list[tuple[str, Any, bool]]:
    """(class, ParameterValue, must be refused) for one parameter: every type, the edges."""
    from rcl_interfaces.msg import ParameterType as T
    numeric = info.type in (T.PARAMETER_DOUBLE, T.PARAMETER_INTEGER)
    out: list[tuple[str, Any, bool]] = []
    for v in (*NONFINITE, 1e308, -1e308, 5e-324, -5e-324):
        out.append((PARAM, _pv(T.PARAMETER_DOUBLE, double_value=v), True))
    for v in (2 ** 63 - 1, -2 ** 63):
        # an int parameter beyond int32 is no count of anything; a double given one: unclassed
        out.append((PARAM, _pv(T.PARAMETER_INTEGER, integer_value=v),
                    info.type != T.PARAMETER_DOUBLE))
    for v in (True, False):
        out.append((PARAM, _pv(T.PARAMETER_BOOL, bool_value=v), info.type != T.PARAMETER_BOOL))
    # a string parameter may be a file name the node writes at exit: nothing it may create
    strings = ("", "/proc/nonexistent/\u00fc", "/proc/nonexistent/" + "x" * 300) \
        if info.type == T.PARAMETER_STRING else ("", "nan", "1.0", "\u00fc" * 3)
    for v in strings:
        out.append((PARAM, _pv(T.PARAMETER_STRING, string_value=v),
                    info.type != T.PARAMETER_STRING))
    out += [(PARAM, _pv(T.PARAMETER_BYTE_ARRAY, byte_array_value=[b"\x00", b"\xff"]), True),
            (PARAM, _pv(T.PARAMETER_BOOL_ARRAY, bool_array_value=[True]), True),
            (PARAM, _pv(T.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, -(2 ** 63)]), True),
            (PARAM, _pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[math.nan, 1.0]), True),
            (PARAM, _pv(T.PARAMETER_STRING_ARRAY, string_array_value=["a", ""]),
             info.type != T.PARAMETER_STRING_ARRAY)]
    # NOT_SET undeclares a dynamically typed parameter the node relies on
    out.append((PARAM_TYPE, _pv(T.PARAMETER_NOT_SET), True))
    for code in (10, 11, 42, 200, 255):   # outside the enum (0..9)
        out.append((PARAM_TYPE, _pv(code, double_value=1.0, integer_value=1), True))
    if not numeric:
        # a non-numeric parameter: only the type mismatches above are certainly bad
        out = [(c, v, r or c == PARAM_TYPE) for c, v, r in out]
    if info.read_only:
        out = [(c, v, True) for c, v, _ in out]
    rng.shuffle(out)
    return out


def param_inputs(rng: random.Random, node: str, params: Sequence[ParamInfo]) -> list[Input]:
    from rcl_interfaces.msg import Parameter
    out = []
    for info in params:
        for cls, value, refuse in param_values(rng, info):
            out.append(Input(cls, "param", node, Parameter(name=info.name, value=value),
                             frozenset({node}) if refuse else frozenset(),
                             "read-only" if info.read_only else ""))
    return out


def interleave(rng: random.Random, *streams: Sequence[Input]) -> list[Input]:
    """Merge streams at random, keeping each stream's order and bursts together."""
    chunks: list[list[list[Input]]] = []
    for s in streams:
        cs: list[list[Input]] = []
        for x in s:
            if cs and x.burst and cs[-1][-1].burst == x.burst:
                cs[-1].append(x)
            elif cs and cs[-1][-1].kind == "call" and x.cls == SERVICE and x.kind != "hold" \
                    and cs[-1][-1].cls == SERVICE and len(cs[-1]) < 3:
                cs[-1].append(x)    # a service step (pause, resume) stays in one piece
            else:
                cs.append([x])
        chunks.append(cs)
    out: list[Input] = []
    idx = [0] * len(chunks)
    while True:
        live = [i for i, cs in enumerate(chunks) if idx[i] < len(cs)]
        if not live:
            return out
        i = rng.choices(live, [len(chunks[k]) - idx[k] for k in live])[0]
        out.extend(chunks[i][idx[i]])
        idx[i] += 1


# ------------------------------------------------------------------ hypothesis strategies
def strategy(cls: str, topic: str | None = None):
    """A hypothesis strategy of one Input of a topic class (the generators, driven by a
    hypothesis-chosen Random: shrinking then shrinks the choices)."""
    from hypothesis import strategies as st
    topics = [topic] if topic else list(TOPICS)

    def build(args):
        r, t = args
        one = {RAW: raw_input, TRUNCATED: truncated_input, BITFLIP: bitflip_input,
               LAYOUT: layout_input, BOUNDARY: boundary_input, STAMP: stamp_input}
        if cls == EFFORT:
            return effort_input(r)
        return one[cls](r, t)
    return st.tuples(st.randoms(use_true_random=False), st.sampled_from(topics)).map(build)


# ---------------------------------------------------------------------------- driver
#: s an answer may take before its call stops counting towards the driver's outstanding
#: calls (it is still awaited until the end of the run: late is not unanswered)
ANSWER_WAIT = 2.0
QUIET = 10.0        #: s without an answer after the last input: the rest never comes
FINAL_WAIT = 120.0  #: s at most for the last answers


@dataclass
class Sent:
    """What the driver sent: counts per class, per (node, topic), must-refuse per node."""

    per_class: Counter = field(default_factory=Counter)
    per_topic: Counter = field(default_factory=Counter)            #: topic -> messages
    refuse: dict = field(default_factory=lambda: defaultdict(list))  #: node -> [Input]
    param_accepted: list = field(default_factory=list)  #: (Input, reason) accepted, must not be
    param_refused: Counter = field(default_factory=Counter)          #: node -> refused sets
    param_unanswered: list = field(default_factory=list)
    late: list = field(default_factory=list)   #: (Input, s) answered after ANSWER_WAIT
    call_failed: list = field(default_factory=list)
    misbehaved: list = field(default_factory=list)  #: (Input, what) the driver saw go wrong
    log: list = field(default_factory=list)         #: (monotonic, Input) in sending order
    own: set = field(default_factory=set)           #: bytes published on watched topics
    deaths: dict = field(default_factory=dict)      #: node -> (code, [last inputs to it])
    unsendable: Counter = field(default_factory=Counter)   #: class -> inputs rmw refused
    skipped: Counter = field(default_factory=Counter)      #: class -> inputs to a dead node
    unsendable_example: dict = field(default_factory=dict)
    t_start: float = 0.0
    t_end: float = 0.0

    @property
    def total(self) -> int:
        return sum(self.per_class.values())


def _node_of(x: Input) -> str:
    """The node a param, call or hold input goes to."""
    return x.target if x.kind == "param" else x.target.split("/")[1] if x.kind == "call" else SIM


class Driver:
    """Sends a list of Inputs from an rclpy node, paced, and returns what it sent.

    ``newest_stamp()`` -> the newest sim state stamp [ns] seen (live stamps);
    ``sim_time()`` -> the sim's time [s]; ``odom_since(t)`` -> sim /odom messages
    received after monotonic time t; ``codes()`` -> {node: returncode or None}.
    ``watched``: topics whose published bytes are remembered in ``Sent.own``
    (so a watcher can tell the nodes' messages from the fuzzer's).
    """

    def __init__(self, node, ex, newest_stamp: Callable[[], int], sim_time: Callable[[], float],
                 odom_since: Callable[[float], int], codes: Callable[[], dict],
                 watched: Sequence[str] = (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_COMMAND),
                 max_outstanding: int = 4, served: Callable[[], Any] = lambda: None):
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import QoSProfile
        self.node, self.ex = node, ex
        self.newest_stamp, self.sim_time, self.odom_since, self.codes = \
            newest_stamp, sim_time, odom_since, codes
        self.served = served
        self.watched = set(watched)
        self.max_outstanding = max_outstanding
        from rclpy.qos import DurabilityPolicy
        qos = QoSProfile(depth=1000)  # reliable, volatile: matches every volatile subscription
        latched = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pubs = {t: node.create_publisher(msg_class(s.type_name), t,
                                              latched if s.latched else qos)
                     for t, s in TOPICS.items()}
        # The clients keep 1000 answers: the default (10) drops the oldest answers of a
        # burst this busy process has not taken yet -- a loaded recorder answers a
        # backlog of parameter sets at once -- and they never arrive (no lost event).
        self.set_cli = {n: node.create_client(SetParameters, f"/{n}/set_parameters",
                                              qos_profile=qos) for n in NODES}
        self.srv_cli = {name: node.create_client(msg_class(t), name, qos_profile=qos)
                        for name, t in SERVICES.items()}
        self.pending: list[tuple[Any, Input, float]] = []   # (future, input, sent at)
        self.slow: list[tuple[Any, Input, float]] = []      # pending past ANSWER_WAIT
        self.restore: dict[str, dict[str, Any]] = {}        # node -> {name: ParameterValue}
        self.own: set[bytes] = set()     # every payload published on a watched topic
        self.sent = Sent(own=self.own)

    # --- readiness -----------------------------------------------------------------------
    def ready(self) -> bool:
        subs_ok = all(self.pubs[t].get_subscription_count() >= len(s.subscribers)
                      for t, s in TOPICS.items())
        return subs_ok and all(c.service_is_ready() for c in
                               (*self.set_cli.values(), *self.srv_cli.values()))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            self._collect()
            left = end - time.monotonic()
            if left <= 0:
                return
            self.ex.spin_once(timeout_sec=min(left, 0.01))

    # --- parameters ------------------------------------------------------------------
    def list_params(self, node_name: str, timeout: float = 10.0) -> list[ParamInfo]:
        """Every parameter of a running node: ListParameters, GetParameters, Describe."""
        from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
        out = []
        cl = {k: self.node.create_client(t, f"/{node_name}/{k}") for k, t in
              (("list_parameters", ListParameters), ("get_parameters", GetParameters),
               ("describe_parameters", DescribeParameters))}
        try:
            for c in cl.values():
                if not c.wait_for_service(timeout_sec=timeout):
                    raise RuntimeError(f"/{node_name}: no parameter services")
            names = self._call(cl["list_parameters"], ListParameters.Request(), timeout) \
                .result.names
            values = self._call(cl["get_parameters"], GetParameters.Request(names=names),
                                timeout).values
            descs = self._call(cl["describe_parameters"],
                               DescribeParameters.Request(names=names), timeout).descriptors
            for name, v, d in zip(names, values, descs):
                out.append(ParamInfo(name, v.type, v, bool(d.read_only)))
        finally:
            for c in cl.values():
                self.node.destroy_client(c)
        self.restore[node_name] = {p.name: p.value for p in out if not p.read_only}
        return out

    def _call(self, client, req, timeout: float):
        fut = client.call_async(req)
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
        if not fut.done():
            raise RuntimeError(f"{client.srv_name}: no answer in {timeout} s")
        return fut.result()

    def _collect(self, final: bool = False) -> None:
        """Take the answers that came.  One not there after ANSWER_WAIT s stops holding a
        slot of max_outstanding but is still awaited (late, with its delay); ``final``:
        whatever has no answer by now never got one."""
        still = []
        for fut, x, at in self.pending:
            if fut.done():
                self._answered(fut, x)
            elif time.monotonic() - at > ANSWER_WAIT:
                self.slow.append((fut, x, at))
            else:
                still.append((fut, x, at))
        self.pending = still
        slow = []
        for fut, x, at in self.slow:
            if fut.done():
                self.sent.late.append((x, time.monotonic() - at))   # at most this late
                self._answered(fut, x)
            elif final:
                (self.sent.param_unanswered if x.kind == "param" else
                 self.sent.call_failed).append((x, f"no answer in {time.monotonic() - at:.1f} s"))
                fut.cancel()
            else:
                slow.append((fut, x, at))
        self.slow = slow

    def _answered(self, fut, x: Input) -> None:
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters
        res = fut.result()
        if x.kind != "param":
            if res is None or not getattr(res, "success", True):
                self.sent.call_failed.append((x, getattr(res, "message", "no result")))
            return
        r = res.results[0] if res is not None and res.results else None
        if r is None:
            self.sent.param_unanswered.append((x, "empty result"))
        elif not r.successful:
            self.sent.param_refused[x.target] += 1
        elif x.refuse:
            self.sent.param_accepted.append((x, r.reason))
            old = self.restore.get(x.target, {}).get(x.payload.name)
            if old is not None:   # put it back: one slip must not mask the rest
                self.set_cli[x.target].call_async(SetParameters.Request(
                    parameters=[Parameter(name=x.payload.name, value=old)]))

    # --- sending ---------------------------------------------------------------------
    def send(self, inputs: Sequence[Input], gap: float = 0.003,
             on_progress: Callable[[int], None] | None = None) -> Sent:
        """Send ``inputs`` in order, ``gap`` s apart (bursts back to back)."""
        from rcl_interfaces.srv import SetParameters
        self.sent = s = Sent(own=self.own)
        s.t_start = time.monotonic()
        last_to: dict[str, list[Input]] = defaultdict(list)
        for i, x in enumerate(inputs):
            if i % 50 == 0:
                self._deaths(s, last_to)
                if on_progress is not None:
                    on_progress(i)
            waited = time.monotonic()
            while len(self.pending) >= self.max_outstanding:
                self.ex.spin_once(timeout_sec=0.005)
                self._collect()
                if time.monotonic() - waited > 0.5:
                    waited = time.monotonic()
                    self._deaths(s, last_to)
                    self.pending = [p for p in self.pending if _node_of(p[1]) not in s.deaths]
            if x.kind != "pub" and _node_of(x) in s.deaths:
                s.skipped[x.cls] += 1     # its node is down: no one answers any more
                continue
            try:
                self._send_one(x, s, SetParameters)
            except Exception as exc:  # rmw refuses e.g. more bytes than a bounded type holds
                s.unsendable[x.cls] += 1
                s.unsendable_example.setdefault(x.cls, f"{x.describe()}: {exc}")
                continue
            s.per_class[x.cls] += 1
            s.log.append((time.monotonic(), x))
            for n in (TOPICS[x.target].subscribers if x.kind == "pub" else (_node_of(x),)):
                last_to[n].append(x)
            for n in x.refuse:
                s.refuse[n].append(x)
            nxt = inputs[i + 1] if i + 1 < len(inputs) else None
            if x.burst:
                if nxt is not None and nxt.burst == x.burst:
                    continue
                # after a burst, time for the subscribers to take it before the next one
                self.spin(gap * sum(1 for y in inputs[max(0, i - 60):i + 1]
                                    if y.burst == x.burst))
                continue
            self.spin(gap)
        # The last answers: on an overloaded machine a node may answer a backlog many
        # seconds late, so wait while answers still come or the nodes still serve
        # requests (``served()``: their counts, which change while a backlog is worked
        # off); QUIET s with neither, and what is still unanswered never will be (or
        # at most FINAL_WAIT s in all).
        start = last = time.monotonic()
        waiting = len(self.pending) + len(self.slow)
        seen = self.served()
        while waiting and time.monotonic() - last < QUIET and time.monotonic() - start < FINAL_WAIT:
            self.spin(0.05)
            now_waiting = len(self.pending) + len(self.slow)
            progress = self.served()
            if now_waiting < waiting or progress != seen:
                waiting, seen, last = now_waiting, progress, time.monotonic()
        self._collect(final=True)
        self.restore_all(s)
        s.t_end = time.monotonic()
        return s

    def restore_all(self, s: Sent) -> None:
        """Every writable parameter back to the value it had before the fuzzing."""
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters
        for node_name, values in self.restore.items():
            if node_name in s.deaths:
                continue
            params = [Parameter(name=k, value=v) for k, v in values.items()]
            try:   # a loaded recorder may still be seconds behind: QUIET s to answer
                self._call(self.set_cli[node_name], SetParameters.Request(parameters=params),
                           QUIET)
            except RuntimeError as exc:
                s.call_failed.append((Input(PARAM, "param", node_name, params[0]), str(exc)))

    def _deaths(self, s: Sent, last_to) -> None:
        for n, code in self.codes().items():
            if code is not None and n not in s.deaths:
                s.deaths[n] = (code, list(last_to[n][-25:]))

    def _send_one(self, x: Input, s: Sent, SetParameters) -> None:
        if x.kind == "pub":
            data = x.payload
            if not isinstance(data, (bytes, bytearray)):
                if x.live:
                    ns = max(self.newest_stamp(), 0)
                    x.payload.header.stamp.sec, x.payload.header.stamp.nanosec = \
                        divmod(ns, 1_000_000_000)
                data = serialize(x.payload)
            x.sent = bytes(data)
            s.own.add(x.sent)     # the test's probe tells the fuzzer's bytes by these
            self.pubs[x.target].publish(x.sent)
            s.per_topic[x.target] += 1
        elif x.kind == "param":
            fut = self.set_cli[x.target].call_async(SetParameters.Request(parameters=[x.payload]))
            self.pending.append((fut, x, time.monotonic()))
        elif x.kind == "call":
            fut = self.srv_cli[x.target].call_async(x.payload)
            self.pending.append((fut, x, time.monotonic()))
        elif x.kind == "hold":
            self._hold(x, s)

    def _hold(self, x: Input, s: Sent) -> None:
        """hold_at just ahead, wait for the hold, ~/pause(false): /odom must flow again."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import SetBool

        def set_hold(v: float):
            return self._call(self.set_cli[SIM], SetParameters.Request(parameters=[Parameter(
                name="hold_at", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=v))]), 5.0)
        try:
            set_hold(self.sim_time() + float(x.payload))
            self.spin(float(x.payload) + 0.1)
            t_held = time.monotonic()
            if self.odom_since(t_held) > 0:
                s.misbehaved.append((x, "hold_at did not hold"))
            self._call(self.srv_cli["/sim/pause"], SetBool.Request(data=False), 5.0)
            t_go = time.monotonic()
            self.spin(0.2)
            if self.odom_since(t_go) < 100:
                s.misbehaved.append((x, f"~/pause(false) did not release the hold_at hold: "
                                        f"{self.odom_since(t_go)} /odom in 0.2 s after it"))
            set_hold(0.0)   # release it the documented way, so the rest of the run runs
        except RuntimeError as exc:
            s.misbehaved.append((x, str(exc)))
