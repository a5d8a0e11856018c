"""The wire codec: how the core's rows become ROS messages, and messages values again.

One :class:`Codec` per topic says which message fields carry numbers (by name,
e.g. ``hip`` = ``position[0]`` of /joint_states, found by the joint's name in
other publishers' messages) and what the rest of the message is (frame ids,
joint names, array lengths, zeros).  Its layout is derived once from rosbags'
typestore (pure Python, no rclpy): the template message is serialized and
walked (:func:`walk`) to find each field's byte offset and the *structural*
bytes (CDR header, string and sequence lengths, string contents) that fix the
layout.  The same layout serves

* the nodes: :meth:`Codec.pack` (one message, ``struct``, ~1 us) and
  :meth:`Codec.parse`, which never raises: a message with the template's
  structural bytes is unpacked in place, any other (other joint order, frame
  ids, big-endian, rclpy's trailing padding beyond 8 bytes) is deserialized by
  rosbags and read by field and joint names, else None;
* the bag writer: :meth:`Codec.fill` (many messages from column arrays through a
  numpy structured view of the tiled template);
* the analysis reader: :func:`extract` (named fields of many recorded messages,
  one numpy gather per field; odd layouts through the typestore by names).

The bytes are exactly rosbags' ``serialize_cdr`` (checked on construction with
random values; a codec that disagrees warns and uses the typestore).

Row -> message mapping (stamps = sim time ``t``, rounded to ns; topic names
and types: conventions.py; row columns: physics.sim.RECORD_COLUMNS / COL):

* /joint_states  JointState  name=JOINT_NAMES, position=[theta1-theta2, w, chi],
  velocity=[dtheta1-dtheta2, dw, dchi], effort=[-tau, F_K, 0] (the hip effort in the
  joint's own sign, HIP_EFFORT_SIGN * tau: conventions.py)
* /odom  Odometry ("odom" -> "base_link"): position (x2, 0, y2), pitch theta2 as
  the quaternion (0, sin(theta2/2), 0, cos(theta2/2)), twist in base_link:
  linear (c*dx2 - s*dy2, 0, s*dx2 + c*dy2), angular.y = dtheta2
* /hopper/contact UInt8; /hopper/foot PointStamped (x0, 0, y0);
  /hopper/foot/wrench WrenchStamped force (Fx, 0, Fy); /clock the stamp
* controller: /hopper/command JointState name=[hip, leg_actuator],
  position=[0, cmd_chi], velocity=[], effort=[-cmd_tau, 0]; /hopper/controller_phase UInt8
* setpoints: speed -> /cmd_vel TwistStamped linear.x; height ->
  /hopper/desired_height Float64; position -> /hopper/desired_position PointStamped point.x
* drawing (not from rows: hopper_sim.run.frames gives the values): /tf and
  /tf_static TFMessage (TF_MOVING, TF_FIXED: stamp and planar pose x, z, qy, qw per
  transform), /hopper/markers MarkerArray (MARKER_PARTS), /robot_description String

The controller senses exactly what the messages carry: :func:`sensed_from_messages`
on received values, and :func:`sensed_from_row` (the headless runner's hot path:
the same floating-point operations in the same order, without the messages) give
bit-identical results, so lockstep runs over DDS reproduce headless runs.
"""
from __future__ import annotations

import copy
import math
import re
import struct
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from math import atan2 as _atan2  # hot loop: local names
from math import cos as _cos
from math import sin as _sin
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.physics.columns import COL, RECORD_COLUMNS
from hopper_sim.run import rosbags_compat as rc

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
NS = cv.NS
stamp_ns = cv.t_to_ns   # the one rounding rule of stamps (bag.stamps_ns: its array form)

_PRIM = {"bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
         "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "int64": "i8",
         "uint64": "u8", "float32": "f4", "float64": "f8"}
_STRUCT = {"u1": "B", "i1": "b", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "i8": "q",
           "u8": "Q", "f4": "f", "f8": "d"}


class _K:
    """The RECORD_COLUMNS indices as plain ints (an IntEnum lookup costs more on 1 kHz paths)."""


for _c in COL:
    setattr(_K, _c.name, int(_c))


# ---------------------------------------------------------------- layout walking
class LayoutError(ValueError):
    """The bytes do not parse as the message type."""


@dataclass(frozen=True)
class Layout:
    """Where each primitive of one message type lies, valid for messages like the template."""

    msgtype: str
    size: int
    little: bool
    prims: dict[str, tuple[int, np.dtype]]   #: path -> (byte offset in the message, dtype)
    sig_offsets: np.ndarray                  #: offsets of the structural bytes
    sig_bytes: np.ndarray                    #: their template values (uint8)


def _align(pos: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header
    return 4 + (((pos - 4) + n - 1) // n) * n


class _Walker:
    def __init__(self, typestore: Any, raw: bytes | memoryview, little: bool) -> None:
        self.ts = typestore
        self.raw = raw
        self.end = "<" if little else ">"
        self.u32 = struct.Struct(self.end + "I").unpack_from
        self.prims: dict[str, tuple[int, np.dtype]] = {}
        self.sig: list[int] = [0, 1, 2, 3]

    def length(self, pos: int) -> int:
        if pos + 4 > len(self.raw):
            raise LayoutError("message ends inside a length prefix")
        self.sig.extend(range(pos, pos + 4))
        return self.u32(self.raw, pos)[0]

    def message(self, msgtype: str, pos: int, prefix: str) -> int:
        for name, kind, detail in rc.fields_of(self.ts, msgtype):
            pos = self.field(kind, detail, pos, prefix + name)
        return pos

    def field(self, kind: int, detail: Any, pos: int, path: str) -> int:
        if kind == rc.NAME:
            return self.message(detail, pos, path + ".")
        if kind == rc.BASE:
            typ = detail[0]
            if typ == "string":
                pos = _align(pos, 4)
                n = self.length(pos)
                if pos + 4 + n > len(self.raw):
                    raise LayoutError(f"{path}: string runs past the message end")
                self.sig.extend(range(pos + 4, pos + 4 + n))
                return pos + 4 + n
            if typ not in _PRIM:
                raise LayoutError(f"{path}: unsupported type {typ}")
            dt = np.dtype(self.end + _PRIM[typ])
            pos = _align(pos, dt.itemsize)
            if pos + dt.itemsize > len(self.raw):
                raise LayoutError(f"{path}: field runs past the message end")
            self.prims[path] = (pos, dt)
            return pos + dt.itemsize
        if kind == rc.ARRAY:
            (sub_k, sub_d), count = detail
            for i in range(count):
                pos = self.field(sub_k, sub_d, pos, f"{path}[{i}]")
            return pos
        if kind == rc.SEQUENCE:
            (sub_k, sub_d), _bound = detail
            pos = _align(pos, 4)
            count = self.length(pos)
            pos += 4
            if count > len(self.raw):
                raise LayoutError(f"{path}: sequence length {count} exceeds the message")
            for i in range(count):
                pos = self.field(sub_k, sub_d, pos, f"{path}[{i}]")
            return pos
        raise LayoutError(f"{path}: unknown node type {kind}")


def walk(typestore: Any, msgtype: str, raw: bytes | memoryview) -> Layout:
    """The layout of ``raw`` (one CDR message of ``msgtype``, with its 4-byte header)."""
    if len(raw) < 4:
        raise LayoutError("message shorter than the CDR header")
    kind = raw[1]
    if kind not in (0, 1) or raw[0] != 0:
        raise LayoutError(f"unsupported CDR encapsulation {bytes(raw[:2]).hex()}")
    w = _Walker(typestore, raw, little=bool(kind == 1))
    w.message(msgtype, 4, "")
    sig = np.array(w.sig, dtype=np.int64)
    return Layout(msgtype, len(raw), kind == 1, w.prims, sig,
                  np.frombuffer(bytes(raw), np.uint8)[sig].copy())


_INDEX = re.compile(r"(\w+)(?:\[(\d+)\])?")


def resolve(obj: Any, path: str) -> Any:
    """The value at a walker path (``a.b[2].c``) of a deserialized message."""
    for part in path.split("."):
        m = _INDEX.fullmatch(part)
        if m is None:
            raise KeyError(path)
        obj = getattr(obj, m.group(1))
        if m.group(2) is not None:
            obj = obj[int(m.group(2))]
    return obj


def _assign(msg: Any, path: str, value: Any) -> None:
    """Set a walker path of a typestore message (numeric arrays: element or whole)."""
    head, _, last = path.rpartition(".")
    obj = resolve(msg, head) if head else msg
    m = _INDEX.fullmatch(last)
    if m is None:
        raise KeyError(path)
    name, idx = m.group(1), m.group(2)
    if idx is not None:
        getattr(obj, name)[int(idx)] = value
        return
    old = getattr(obj, name)
    setattr(obj, name, np.array(value, dtype=old.dtype) if isinstance(old, np.ndarray) else value)


def _default(msgtype: str) -> Any:
    """A typestore message of ``msgtype`` with every field zero, empty or default-built."""
    values = {}
    for name, kind, detail in rc.fields_of(TYPESTORE, msgtype):
        values[name] = _default_field(kind, detail)
    return TYPESTORE.types[msgtype](**values)


def _default_field(kind: int, detail: Any) -> Any:
    if kind == rc.NAME:
        return _default(detail)
    if kind == rc.BASE:
        typ = detail[0]
        return "" if typ == "string" else (False if typ == "bool" else
                                           0.0 if typ.startswith("float") else 0)
    (sub_k, sub_d), count = detail
    numeric = sub_k == rc.BASE and sub_d[0] in _PRIM
    n = count if kind == rc.ARRAY else 0
    if numeric:
        return np.zeros(n, dtype=_PRIM[sub_d[0]] if sub_d[0] != "bool" else bool)
    return [_default_field(sub_k, sub_d) for _ in range(n)]


# ------------------------------------------------------------------------ codecs
@dataclass(frozen=True)
class Field:
    """One number of a message: our name, its path in our messages, and (JointState) the
    joint whose entry it is, by which it is found in other publishers' messages."""

    name: str
    path: str
    joint: str | None = None


def _stamp(prefix: str = "header.stamp") -> tuple[Field, Field]:
    return Field("sec", f"{prefix}.sec"), Field("nanosec", f"{prefix}.nanosec")


class _Scalar:
    """Math on one row (floats): the nodes' and the runner's."""

    sin, cos = staticmethod(math.sin), staticmethod(math.cos)
    u8 = int


class _Vector:
    """Math on column arrays: the bag writer's."""

    sin, cos = np.sin, np.cos

    @staticmethod
    def u8(a: Any) -> np.ndarray:
        return np.asarray(a).astype(np.uint8)


#: row (anything indexed by COL) and math namespace -> the message's values after the stamp
RowMap = Callable[[Any, Any], tuple]


class Codec:
    """One topic's message: fixed layout from the typestore, numbers by name (module doc)."""

    def __init__(self, topic: str, msgtype: str, fields: Sequence[Field],
                 constants: Mapping[str, Any] | None = None, from_row: RowMap | None = None
                 ) -> None:
        self.topic, self.msgtype = topic, msgtype
        self.fields = tuple(fields)
        self.names = tuple(f.name for f in self.fields)
        self.stamped = self.names[:2] == ("sec", "nanosec")
        #: the names after the stamp: what ``from_row`` gives
        self.values = self.names[2:] if self.stamped else self.names
        self.from_row = from_row
        self._constants = dict(constants or {})
        self.template = bytes(TYPESTORE.serialize_cdr(self.message(), msgtype,
                                                      little_endian=True))
        self.size = len(self.template)
        layout = walk(TYPESTORE, msgtype, self.template)
        try:
            prims = [layout.prims[f.path] for f in self.fields]
        except KeyError as exc:
            raise LayoutError(f"{topic}: {msgtype} has no field {exc} in the template") from exc
        offsets = [off for off, _ in prims]
        if offsets != sorted(offsets):
            raise LayoutError(f"{topic}: fields not in serialization order")
        kinds = [dt.str[1:] for _, dt in prims]
        self.codes = "".join(_STRUCT[k] for k in kinds)
        self.out_dtypes = {f.name: ("i8" if k[0] in "iu" and k != "u1" else k)
                           for f, k in zip(self.fields, kinds)}
        #: every field at its offset in a message-sized record (the writer's view)
        self.dtype = np.dtype({"names": list(self.names), "formats": ["<" + k for k in kinds],
                               "offsets": offsets, "itemsize": self.size})
        sizes = [struct.calcsize(c) for c in self.codes]
        self._unpack = struct.Struct("<" + "".join(
            "x" * (off - (offsets[i - 1] + sizes[i - 1] if i else 0)) + code
            for i, (off, code) in enumerate(zip(offsets, self.codes)))).unpack_from
        self._pack = _packer(self.template, offsets, self.codes, sizes)
        # the structural bytes, read as one struct of byte strings and compared at once
        segs: list[tuple[int, int]] = []
        for off in layout.sig_offsets.tolist():
            if segs and segs[-1][1] == off:
                segs[-1] = (segs[-1][0], off + 1)
            else:
                segs.append((off, off + 1))
        fmt, pos = "<", 0
        for a, b in segs:
            fmt += "x" * (a - pos) + f"{b - a}s"
            pos = b
        self._sig = struct.Struct(fmt).unpack_from
        self._sig_values = self._sig(self.template)
        self.fast = True
        if not _agrees(self):
            warnings.warn(f"hopper_sim.run.wire: fast codec disabled for {topic} (bytes differ "
                          "from serialize_cdr); using the typestore", RuntimeWarning,
                          stacklevel=2)
            self.fast = False

    def index(self, name: str) -> int:
        """Position of field ``name`` in :meth:`parse`'s tuple and :meth:`pack`'s values."""
        return self.names.index(name)

    def message(self, values: Sequence | None = None) -> Any:
        """A typestore message: the template, with ``values`` (field order) if given."""
        msg = _default(self.msgtype)
        for path, value in self._constants.items():
            _assign(msg, path, copy.deepcopy(value))   # nested messages: never shared
        for f, v in zip(self.fields, values or ()):
            _assign(msg, f.path, v)
        return msg

    # -- one message --------------------------------------------------------------
    def pack(self, values: Sequence) -> bytes:
        """CDR bytes (rosbags' serialize_cdr, little-endian) of the message with ``values``."""
        if not self.fast:
            return self.serialize(values)
        return self._pack(values)

    def serialize(self, values: Sequence) -> bytes:
        """:meth:`pack` through the typestore (the reference the fast path is checked with)."""
        return bytes(TYPESTORE.serialize_cdr(self.message(values), self.msgtype,
                                             little_endian=True))

    def matches(self, data: bytes) -> bool:
        """Whether ``data`` has the template's layout (then :meth:`parse` reads it in place)."""
        return self.size <= len(data) <= self.size + 8 and self._sig(data) == self._sig_values

    def parse(self, data: bytes) -> tuple | None:
        """The field values of CDR ``data`` (field order), or None if it cannot be read.

        Never raises.  rclpy's trailing padding (up to 8 bytes) is accepted.
        """
        n = len(data)
        if self.size <= n <= self.size + 8 and self.fast and \
                self._sig(data) == self._sig_values:
            return self._unpack(data)
        try:
            msg = _deserialize(data, self.msgtype)
            if msg is None:
                return None
            return self.values_of(msg)
        except Exception:
            return None

    def values_of(self, msg: Any) -> tuple | None:
        """The field values of a deserialized message, by names; None if one is missing."""
        out = []
        for code, path in zip(self.codes, self.paths_for(msg).values()):
            if path is None:
                return None
            v = resolve(msg, path)
            out.append(float(v) if code in "fd" else int(v))
        return tuple(out)

    def paths_for(self, msg: Any) -> dict[str, str | None]:
        """Path of each field in ``msg`` (joints by name); None where ``msg`` lacks it."""
        out: dict[str, str | None] = {}
        index = None
        for f in self.fields:
            if f.joint is None:
                out[f.name] = f.path
                continue
            if index is None:
                index = {n: i for i, n in enumerate(msg.name)}
            array = f.path.partition("[")[0]
            i = index.get(f.joint)
            out[f.name] = f"{array}[{i}]" if i is not None and i < len(
                getattr(msg, array)) else None
        return out

    # -- many messages -----------------------------------------------------------
    def fill(self, cols: Mapping[str, np.ndarray], n: int) -> list[bytes]:
        """CDR bytes of n messages from one array per field (by name)."""
        if not self.fast:
            return [self.serialize([cols[k][i] for k in self.names]) for i in range(n)]
        buf = np.tile(np.frombuffer(self.template, np.uint8), (n, 1))
        rows = buf.view(self.dtype).reshape(n)
        for name in self.names:
            rows[name] = cols[name]
        return buf.view(f"V{self.size}").reshape(n).tolist()

    def values_from_row(self, row: Sequence[float]) -> tuple:
        """The message's values after the stamp for one row (a list: ``row.tolist()``)."""
        assert self.from_row is not None, f"{self.topic} is not made from core rows"
        return self.from_row(row, _Scalar)

    def columns(self, rows: Any) -> dict[str, np.ndarray]:
        """Field arrays (stamp excluded) of per-tick column arrays (``rows[COL.x]``)."""
        assert self.from_row is not None, f"{self.topic} is not made from core rows"
        return dict(zip(self.values, self.from_row(rows, _Vector)))


def _deserialize(data: bytes, msgtype: str) -> Any:
    """rosbags' message of ``data``, allowing rclpy's end padding; None if unreadable."""
    for cut in (0, 4, 8):
        if len(data) - cut < 4:
            break
        try:
            return TYPESTORE.deserialize_cdr(data[:len(data) - cut] if cut else data, msgtype)
        except Exception:
            continue
    return None


def _random_values(codec: Codec, rng: np.random.Generator) -> list:
    out: list = []
    for name, code in zip(codec.names, codec.codes):
        if name == "sec" or code == "i":      # int32: stamps' sec (also of nested items)
            out.append(int(rng.integers(0, 2**31)))
        elif name == "nanosec" or code == "I":
            out.append(int(rng.integers(0, NS)))
        elif code == "B":
            out.append(int(rng.integers(0, 256)))
        else:
            x = rng.standard_normal() * 10.0 ** rng.integers(-5, 6)
            out.append(float(np.float32(x)) if code == "f" else float(x))  # exact in float32
    return out


def _packer(template: bytes, offsets: Sequence[int], codes: str,
            sizes: Sequence[int]) -> Callable[[Sequence], bytes]:
    """``values -> bytes``: the template with the fields' values at their offsets.

    One struct call for the whole message, the template's bytes between the fields
    passed in as byte strings: no copy of the template to fill and no big-integer OR
    of it with the fields (docs/performance.md has the A/B).  The call's arguments are
    spelled out in a generated function, as namedtuple does: interleaving them at run
    time would cost what the one struct call saves.
    """
    fmt, args, consts, pos = "<", [], {}, 0

    def constant(chunk: bytes) -> None:
        nonlocal fmt
        name = f"c{len(consts)}"
        consts[name] = chunk
        fmt += f"{len(chunk)}s"
        args.append(name)
    for i, (off, code, size) in enumerate(zip(offsets, codes, sizes)):
        if off > pos:
            constant(template[pos:off])
        fmt += code
        args.append(f"v[{i}]")
        pos = off + size
    if pos < len(template):
        constant(template[pos:])
    scope = {"pack": struct.Struct(fmt).pack, **consts}
    exec(f"def packed(v):\n    return pack({', '.join(args)})", scope)
    return scope["packed"]


def _agrees(codec: Codec) -> bool:
    """The fast bytes equal serialize_cdr's, and parse them back, for a few random messages."""
    rng = np.random.default_rng(12345)
    samples = [_random_values(codec, rng) for _ in range(3)]
    cols = {name: np.array([s[i] for s in samples], dtype=codec.dtype[name])
            for i, name in enumerate(codec.names)}
    filled = codec.fill(cols, len(samples))
    for s, f in zip(samples, filled):
        ref = codec.serialize(s)
        if codec.pack(s) != ref or f != ref or codec._unpack(ref) != tuple(s):
            return False
    return True


# ----------------------------------------------------------------- row mappings
def _js_from_row(r: Any, m: Any) -> tuple:
    return (r[_K.theta1] - r[_K.theta2], r[_K.w], r[_K.chi], r[_K.dtheta1] - r[_K.dtheta2],
            r[_K.dw], r[_K.dchi], _HIP_SIGN * r[_K.tau] + 0.0, r[_K.F_K])


def _odom_from_row(r: Any, m: Any) -> tuple:
    th2 = r[_K.theta2]
    c, s = m.cos(th2), m.sin(th2)
    vx, vz = r[_K.dx2], r[_K.dy2]      # world -> base_link (the Odometry twist frame)
    return (r[_K.x2], r[_K.y2], m.sin(0.5 * th2), m.cos(0.5 * th2),
            c * vx - s * vz, s * vx + c * vz, r[_K.dtheta2])


def _js_fields(picks: Sequence[tuple[str, str, str]]) -> tuple[Field, ...]:
    """JointState fields (name, array, joint), paths in our joint order."""
    return tuple(Field(name, f"{array}[{cv.JOINT_NAMES.index(joint)}]", joint)
                 for name, array, joint in picks)


_H, _L, _A = cv.JOINT_HIP, cv.JOINT_LEG, cv.JOINT_LEG_ACTUATOR
_HIP_SIGN = cv.HIP_EFFORT_SIGN   # (x * sign + 0.0: exact, and no -0.0 on the wire)
_ODOM_FRAME = {"header.frame_id": cv.FRAME_ODOM}

JOINT_STATES = Codec(
    cv.TOPIC_JOINT_STATES, cv.TOPIC_TYPES[cv.TOPIC_JOINT_STATES],
    _stamp() + _js_fields((("hip", "position", _H), ("w", "position", _L),
                           ("chi", "position", _A), ("dhip", "velocity", _H),
                           ("dw", "velocity", _L), ("dchi", "velocity", _A),
                           ("hip_effort", "effort", _H), ("F_K", "effort", _L))),
    {"name": list(cv.JOINT_NAMES), "position": [0.0] * 3, "velocity": [0.0] * 3,
     "effort": [0.0] * 3}, _js_from_row)
ODOM = Codec(
    cv.TOPIC_ODOM, cv.TOPIC_TYPES[cv.TOPIC_ODOM],
    _stamp() + (Field("x2", "pose.pose.position.x"), Field("z2", "pose.pose.position.z"),
                Field("qy", "pose.pose.orientation.y"), Field("qw", "pose.pose.orientation.w"),
                Field("vx", "twist.twist.linear.x"), Field("vz", "twist.twist.linear.z"),
                Field("wy", "twist.twist.angular.y")),
    {**_ODOM_FRAME, "child_frame_id": cv.FRAME_BASE}, _odom_from_row)
CONTACT = Codec(cv.TOPIC_CONTACT, cv.TOPIC_TYPES[cv.TOPIC_CONTACT], (Field("data", "data"),),
                from_row=lambda r, m: (m.u8(r[_K.contact]),))
FOOT = Codec(cv.TOPIC_FOOT, cv.TOPIC_TYPES[cv.TOPIC_FOOT],
             _stamp() + (Field("x0", "point.x"), Field("y0", "point.z")), _ODOM_FRAME,
             lambda r, m: (r[_K.x0], r[_K.y0]))
FOOT_WRENCH = Codec(cv.TOPIC_FOOT_WRENCH, cv.TOPIC_TYPES[cv.TOPIC_FOOT_WRENCH],
                    _stamp() + (Field("Fx", "wrench.force.x"), Field("Fy", "wrench.force.z")),
                    _ODOM_FRAME, lambda r, m: (r[_K.Fx], r[_K.Fy]))
CLOCK = Codec(cv.TOPIC_CLOCK, "rosgraph_msgs/msg/Clock", _stamp("clock"))
COMMAND = Codec(
    cv.TOPIC_COMMAND, cv.TOPIC_TYPES[cv.TOPIC_COMMAND],
    _stamp() + (Field("cmd_chi", "position[1]", _A), Field("cmd_hip_effort", "effort[0]", _H)),
    {"name": [_H, _A], "position": [0.0, 0.0], "effort": [0.0, 0.0]})
CONTROLLER_PHASE = Codec(cv.TOPIC_CONTROLLER_PHASE, cv.TOPIC_TYPES[cv.TOPIC_CONTROLLER_PHASE],
                         (Field("data", "data"),))
CMD_VEL = Codec(cv.TOPIC_CMD_VEL, cv.TOPIC_TYPES[cv.TOPIC_CMD_VEL],
                _stamp() + (Field("value", "twist.linear.x"),),
                {"header.frame_id": cv.FRAME_BASE})
DESIRED_HEIGHT = Codec(cv.TOPIC_DESIRED_HEIGHT, cv.TOPIC_TYPES[cv.TOPIC_DESIRED_HEIGHT],
                       (Field("value", "data"),))
DESIRED_POSITION = Codec(cv.TOPIC_DESIRED_POSITION, cv.TOPIC_TYPES[cv.TOPIC_DESIRED_POSITION],
                         _stamp() + (Field("value", "point.x"),), _ODOM_FRAME)

# ------------------------------------------------------ visualization (RViz2, Foxglove)
# /tf: one TFMessage per drawn state with the moving frames (TF_MOVING, parent -> child),
# each transform (x, z, qy, qw) of a planar pose (hopper_sim.model.urdf); /tf_static: the
# fixed ones; /hopper/markers: body, leg, foot, CG print, ground (MARKER_PARTS) in "odom".
# Values: hopper_sim.run.frames.  Every transform and marker carries the state's stamp.
TF_MOVING = ((cv.FRAME_ODOM, cv.FRAME_BASE), (cv.FRAME_BASE, cv.FRAME_HIP),
             (cv.FRAME_HIP, cv.FRAME_LEG), (cv.FRAME_HIP, cv.FRAME_ACTUATOR))
TF_FIXED = ((cv.FRAME_LEG, cv.FRAME_FOOT),)
_TFS = "tf2_msgs/msg/TFMessage"
POSE_NAMES = ("x", "z", "qy", "qw")


def stamp_names(i: int) -> tuple[str, str]:
    """The stamp fields of item i: the first is the codec's own (``sec``, ``nanosec``)."""
    return ("sec", "nanosec") if i == 0 else (f"sec{i}", f"nanosec{i}")


def _tf_codec(topic: str, frames: Sequence[tuple[str, str]]) -> Codec:
    items, fields = [], []
    for i, (parent, child) in enumerate(frames):
        t = _default("geometry_msgs/msg/TransformStamped")
        t.header.frame_id, t.child_frame_id = parent, child
        items.append(t)
        p = f"transforms[{i}]"
        fields += [Field(n, f"{p}.header.stamp.{k}") for n, k in zip(stamp_names(i),
                                                                     ("sec", "nanosec"))]
        fields += [Field(f"{n}{i}", f"{p}.transform.{path}") for n, path in zip(
            POSE_NAMES, ("translation.x", "translation.z", "rotation.y", "rotation.w"))]
    return Codec(topic, _TFS, fields, {"transforms": items})


TF = _tf_codec(cv.TOPIC_TF, TF_MOVING)
TF_STATIC = _tf_codec(cv.TOPIC_TF_STATIC, TF_FIXED)

#: marker (name, type, numbers carried per message); the rest is in the template
MARKER_PARTS = (("body", "CUBE", ("x", "z", "qy", "qw", "height")),
                ("leg", "LINE_STRIP", ("hip_x", "hip_z", "foot_x", "foot_z")),
                ("foot", "SPHERE", ("x", "z", "r", "g", "b")),
                ("cg_print", "LINE_LIST", ("start", "end")),
                ("ground", "CUBE", ("x",)))
_MARKER_PATHS = {"x": "pose.position.x", "z": "pose.position.z", "qy": "pose.orientation.y",
                 "qw": "pose.orientation.w", "height": "scale.z", "r": "color.r",
                 "g": "color.g", "b": "color.b", "hip_x": "points[0].x",
                 "hip_z": "points[0].z", "foot_x": "points[1].x", "foot_z": "points[1].z",
                 "start": "points[0].x", "end": "points[1].x"}
MARKER_NS = "hopper"


def _marker_codec() -> Codec:
    from hopper_sim.model import urdf as u
    M = TYPESTORE.types["visualization_msgs/msg/Marker"]
    point = TYPESTORE.types["geometry_msgs/msg/Point"]
    size = {"body": (u.BODY_WIDTH, u.BODY_DEPTH, 0.0),
            "leg": (2 * u.LEG_RADIUS, 0.0, 0.0),
            "foot": (2 * u.FOOT_RADIUS,) * 3,
            "cg_print": (u.CG_PRINT_WIDTH, 0.0, 0.0),
            "ground": (u.GROUND_LENGTH, u.BODY_DEPTH, u.GROUND_THICKNESS)}
    items, fields = [], []
    for i, (name, kind, values) in enumerate(MARKER_PARTS):
        m = _default("visualization_msgs/msg/Marker")
        m.header.frame_id, m.ns, m.id, m.type, m.action = cv.FRAME_ODOM, MARKER_NS, i, \
            getattr(M, kind), M.ADD
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = size[name]
        m.color.r, m.color.g, m.color.b, m.color.a = u.COLOURS[name]
        if kind.startswith("LINE"):
            m.points = [point(x=0.0, y=0.0, z=0.0), point(x=0.0, y=0.0, z=0.0)]
        if name == "ground":   # its top is the ground surface, z = 0 (the paper's y0 = 0)
            m.pose.position.z = -0.5 * u.GROUND_THICKNESS
        items.append(m)
        p = f"markers[{i}]"
        fields += [Field(n, f"{p}.header.stamp.{k}") for n, k in zip(stamp_names(i),
                                                                     ("sec", "nanosec"))]
        fields += [Field(f"{name}_{v}", f"{p}.{_MARKER_PATHS[v]}") for v in values]
    return Codec(cv.TOPIC_MARKERS, cv.VIZ_TOPIC_TYPES[cv.TOPIC_MARKERS], fields,
                 {"markers": items})


MARKERS = _marker_codec()
#: the visualization codecs by topic (their values: hopper_sim.run.frames)
VIZ: dict[str, Codec] = {c.topic: c for c in (TF, TF_STATIC, MARKERS)}


def robot_description_payload(text: str) -> bytes:
    """/robot_description (std_msgs/String) holding the URDF ``text``."""
    msgtype = cv.VIZ_TOPIC_TYPES[cv.TOPIC_ROBOT_DESCRIPTION]
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[msgtype](data=text), msgtype,
                                         little_endian=True))


def parse_robot_description(data: bytes) -> str | None:
    """The URDF text of a /robot_description message, or None if unreadable."""
    msg = _deserialize(bytes(data), cv.VIZ_TOPIC_TYPES[cv.TOPIC_ROBOT_DESCRIPTION])
    return None if msg is None else msg.data


#: the sim's per-state topics, in publishing order (then /clock)
STATE: tuple[Codec, ...] = (JOINT_STATES, ODOM, CONTACT, FOOT, FOOT_WRENCH)
#: the controller's answer to each state
CONTROLLER: tuple[Codec, ...] = (COMMAND, CONTROLLER_PHASE)
#: setpoint kind -> its topic's codec
SETPOINTS: dict[str, Codec] = {"speed": CMD_VEL, "height": DESIRED_HEIGHT,
                               "position": DESIRED_POSITION}
#: every codec by topic
CODECS: dict[str, Codec] = {c.topic: c for c in (*STATE, CLOCK, *CONTROLLER,
                                                 *SETPOINTS.values())}


# --------------------------------------------------------- the nodes' entry points
_STATE_MAPS = tuple((c.pack, c.from_row, c.stamped) for c in STATE)


def iter_state_payloads(row: Any) -> Iterator[bytes]:
    """The five sensor messages of one RECORD_COLUMNS row, in publishing order (STATE),
    each packed when it is asked for: the sim publishes the controller's inputs while
    the others are still to be packed."""
    r = row.tolist() if isinstance(row, np.ndarray) else row
    stamp = divmod(stamp_ns(r[_K.t]), NS)
    for pack, from_row, stamped in _STATE_MAPS:
        yield pack(stamp + from_row(r, _Scalar) if stamped else from_row(r, _Scalar))


def state_payloads(row: Any) -> tuple[bytes, ...]:
    """:func:`iter_state_payloads`, all five."""
    return tuple(iter_state_payloads(row))


def row_stamp_ns(row: Any) -> int:
    """The stamp [ns] every message of ``row`` carries."""
    return stamp_ns(float(row[_K.t]))


def clock_payload(ns: int) -> bytes:
    return CLOCK.pack(divmod(ns, NS))


def parse_clock(data: bytes) -> int | None:
    v = CLOCK.parse(data)
    return None if v is None else v[0] * NS + v[1]


_CMD_CHI, _CMD_EFFORT = COMMAND.index("cmd_chi"), COMMAND.index("cmd_hip_effort")


def pack_command(stamp: int, tau: float, chi: float) -> bytes:
    """/hopper/command answering the state stamped ``stamp`` [ns]: the paper's hip torque
    ``tau`` (sent as the hip's effort, HIP_EFFORT_SIGN * tau), actuator target."""
    sec, nsec = divmod(stamp, NS)
    return COMMAND.pack((sec, nsec, chi, _HIP_SIGN * tau + 0.0))  # + 0.0: no -0.0 on the wire


def parse_command(data: bytes) -> tuple[int, float, float] | None:
    """(stamp ns, tau, chi) of a /hopper/command, or None (unreadable, joints missing);
    ``tau`` is the paper's (the hip effort / HIP_EFFORT_SIGN, exact: the sign is +-1)."""
    v = COMMAND.parse(data)
    return None if v is None else (v[0] * NS + v[1], v[_CMD_EFFORT] / _HIP_SIGN, v[_CMD_CHI])


def bag_format(custom_data: Mapping[str, str] | None, written_by_rosbags: bool) -> int:
    """The hopper bag format (conventions.BAG_FORMAT) of a bag with this metadata.

    BAG_FORMAT_KEY's value in rosbag2's ``custom_data``; a bag without it is format 1
    (hip effort = tau) if rosbags wrote its metadata (this package's writers before
    the key), else (``ros2 bag record`` of the nodes, or no metadata.yaml: a killed
    recorder) the current format.  Raises ValueError for a format this version does
    not know.
    """
    raw = (custom_data or {}).get(cv.BAG_FORMAT_KEY)
    if raw is None:
        return 1 if written_by_rosbags else cv.BAG_FORMAT
    try:
        fmt = int(raw)
    except ValueError:
        fmt = -1
    if fmt not in cv.HIP_EFFORT_SIGN_OF_FORMAT:
        raise ValueError(f"bag format {raw!r} ({cv.BAG_FORMAT_KEY}) unknown to this version "
                         f"(formats {sorted(cv.HIP_EFFORT_SIGN_OF_FORMAT)})")
    return fmt


def phase_payload(phase: int) -> bytes:
    return CONTROLLER_PHASE.pack((int(phase),))


def parse_phase(data: bytes) -> int | None:
    v = CONTROLLER_PHASE.parse(data)
    return None if v is None else v[0]


def setpoint_payload(kind: str, stamp: int, value: float) -> bytes:
    """The message of a ``kind`` setpoint (SETPOINTS) stamped ``stamp`` [ns] (if stamped)."""
    codec = SETPOINTS[kind]
    return codec.pack((*divmod(stamp, NS), float(value)) if codec.stamped else (float(value),))


def parse_joint_states(data: bytes) -> tuple[int, tuple] | None:
    """(stamp ns, values in JOINT_STATES field order) or None."""
    v = JOINT_STATES.parse(data)
    return None if v is None else (v[0] * NS + v[1], v)


def parse_odom(data: bytes) -> tuple[int, tuple] | None:
    """(stamp ns, values in ODOM field order) or None."""
    v = ODOM.parse(data)
    return None if v is None else (v[0] * NS + v[1], v)


def parse_contact(data: bytes) -> int | None:
    v = CONTACT.parse(data)
    return None if v is None else v[0]


_J_HIP, _J_W, _J_CHI, _J_DHIP, _J_DW, _J_DCHI = (
    JOINT_STATES.index(n) for n in ("hip", "w", "chi", "dhip", "dw", "dchi"))
_O_X2, _O_Z2, _O_QY, _O_QW, _O_VX, _O_VZ, _O_WY = (
    ODOM.index(n) for n in ("x2", "z2", "qy", "qw", "vx", "vz", "wy"))


def sensed_finite(js: Sequence, odom: Sequence) -> bool:
    """Whether every value the controller senses from these messages is finite."""
    f = math.isfinite      # one expression, no generators: it runs on every state
    return f(js[_J_HIP]) and f(js[_J_W]) and f(js[_J_CHI]) and f(js[_J_DHIP]) and \
        f(js[_J_DW]) and f(js[_J_DCHI]) and f(odom[_O_X2]) and f(odom[_O_Z2]) and \
        f(odom[_O_QY]) and f(odom[_O_QW]) and f(odom[_O_VX]) and f(odom[_O_VZ]) and \
        f(odom[_O_WY])


def sensed_from_messages(js: Sequence, odom: Sequence, contact: int,
                         out: Sensed | None = None) -> Sensed:
    """What the controller senses, from message values only (JOINT_STATES, ODOM order).

    Time is the /joint_states stamp.  Pitch from the quaternion, world velocity
    from the base_link twist: the inverse of the row mapping (module doc).
    """
    s = out if out is not None else Sensed()
    th2 = 2.0 * _atan2(odom[_O_QY], odom[_O_QW])
    c, sn = _cos(th2), _sin(th2)
    vx, vz = odom[_O_VX], odom[_O_VZ]
    wy = odom[_O_WY]
    s.t = (js[0] * NS + js[1]) / 1e9
    s.theta2 = th2
    s.theta1 = th2 + js[_J_HIP]
    s.dtheta2 = wy
    s.dtheta1 = wy + js[_J_DHIP]
    s.w = js[_J_W]
    s.dw = js[_J_DW]
    s.chi = js[_J_CHI]
    s.x2 = odom[_O_X2]
    s.y2 = odom[_O_Z2]
    s.dx2 = c * vx + sn * vz
    s.dy2 = -sn * vx + c * vz
    s.contact = contact != 0
    return s


_T, _TH1, _TH2, _W, _DTH1, _DTH2, _DW, _CHI, _X2, _Y2, _DX2, _DY2, _CONTACT = (
    int(COL[n]) for n in ("t", "theta1", "theta2", "w", "dtheta1", "dtheta2", "dw", "chi",
                          "x2", "y2", "dx2", "dy2", "contact"))


def row_sensed(row: Any) -> tuple:
    """``sensed_from_messages`` of the row's messages without the messages (time: row t),
    as a tuple in :class:`Sensed` field order (``Sensed.__slots__``).

    The same floating-point operations in the same order (a test checks the
    results are bit-identical).  Plain arithmetic on a row (a tuple or an array):
    the headless runner calls it from Python, the batch engine
    (``hopper_sim.run.batch``) compiles it, so both see the same samples.
    """
    th2_true = row[_TH2]
    h = 0.5 * th2_true
    qy, qw = _sin(h), _cos(h)
    c, s = _cos(th2_true), _sin(th2_true)
    vx_w, vz_w = row[_DX2], row[_DY2]
    vx, vz = c * vx_w - s * vz_w, s * vx_w + c * vz_w
    th2 = 2.0 * _atan2(qy, qw)
    c, s = _cos(th2), _sin(th2)
    wy = row[_DTH2]
    return (row[_T], th2 + (row[_TH1] - th2_true), th2, wy + (row[_DTH1] - wy), wy, row[_W],
            row[_DW], row[_CHI], row[_X2], row[_Y2], c * vx + s * vz, -s * vx + c * vz,
            row[_CONTACT] != 0.0)


def sensed_from_row(row: Any, out: Sensed) -> Sensed:
    """:func:`row_sensed` into ``out`` (the headless runner's hot loop)."""
    (out.t, out.theta1, out.theta2, out.dtheta1, out.dtheta2, out.w, out.dw, out.chi, out.x2,
     out.y2, out.dx2, out.dy2, out.contact) = row_sensed(row)
    return out


class RowColumns:
    """Per-tick arrays by RECORD_COLUMNS name, indexed like a row: ``cols[COL.theta2]``."""

    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.arrays = arrays

    def __getitem__(self, i: int) -> np.ndarray:
        return self.arrays[RECORD_COLUMNS[i]]


# ------------------------------------------------------------ the reader's gather
def gather(buf: np.ndarray, starts: np.ndarray, offset: int, dtype: np.dtype) -> np.ndarray:
    """Values of ``dtype`` at ``starts + offset`` of the uint8 buffer (one numpy gather)."""
    size = dtype.itemsize
    pos = starts + offset
    if size == 1:
        return buf[pos].view(dtype)
    return buf[pos[:, None] + np.arange(size)].view(dtype).reshape(-1)


def extract(codec: Codec, buf: np.ndarray, starts: np.ndarray, sizes: np.ndarray
            ) -> tuple[dict[str, np.ndarray], int]:
    """The fields of ``codec`` of the messages at ``buf[starts[i]:starts[i] + sizes[i]]``.

    The template is the first message of the most common size (a bag of another
    publisher's messages has its own fixed layout); it is deserialized once to find
    each field's path by name, and every message of that size with its structural
    bytes is read by one numpy gather per field.  The others go through
    ``deserialize_cdr`` and are read by the same names.  Output dtypes:
    ``codec.out_dtypes``; a field a message lacks is NaN (floats) or 0.  Returns the
    arrays and the number of messages that took the slow (typestore) path.
    Raises what the typestore raises for a message it cannot read.
    """
    n = len(starts)
    dtypes = codec.out_dtypes
    out = {k: np.zeros(n, dtype=dt) if np.dtype(dt).kind in "iub" else np.full(n, np.nan, dt)
           for k, dt in dtypes.items()}
    if n == 0:
        return out, 0
    msgtype = codec.msgtype
    slow = np.ones(n, dtype=bool)
    values, counts = np.unique(sizes, return_counts=True)
    first = int(np.argmax(sizes == values[np.argmax(counts)]))
    traw = bytes(buf[starts[first]:starts[first] + sizes[first]])
    try:
        layout: Layout | None = walk(TYPESTORE, msgtype, traw)
        tpaths = codec.paths_for(TYPESTORE.deserialize_cdr(traw, msgtype))
    except Exception:
        layout = None
    if layout is not None:
        idx = np.flatnonzero(sizes == layout.size)
        sig = buf[starts[idx, None] + layout.sig_offsets]
        idx = idx[(sig == layout.sig_bytes).all(axis=1)]
        fast_starts = starts[idx]
        for name, path in tpaths.items():
            if path is not None:
                off, dt = layout.prims[path]
                out[name][idx] = gather(buf, fast_starts, off, dt)
        slow[idx] = False
    n_slow = int(slow.sum())
    for i in np.flatnonzero(slow):
        msg = TYPESTORE.deserialize_cdr(bytes(buf[starts[i]:starts[i] + sizes[i]]), msgtype)
        for name, path in codec.paths_for(msg).items():
            if path is not None:
                out[name][i] = resolve(msg, path)
    return out, n_slow
