"""Write hopper runs to rosbag2 bags (mcap or sqlite3) fast, with rosbags only.

Why not just ``typestore.serialize_cdr`` per message: it is slow per message, and an
80 s run at 1 kHz is ~560k messages.  Every topic here has fixed strings and
fixed array lengths, so its CDR bytes have a fixed layout: we serialize one
template per topic with the typestore, find where each numeric field lands, and
fill whole chunks of messages at once through a numpy structured view.  The
layout is checked against ``serialize_cdr`` on first use (falling back to the
typestore if they ever disagree), so the bytes are exactly what rosbags writes.

Message mapping (stamps = sim time ``t``; topic names and types: conventions.py):

* /joint_states  JointState  name=JOINT_NAMES, position=[theta1-theta2, w, chi],
  velocity=[dtheta1-dtheta2, dw, dchi], effort=[tau, F_K, 0]
* /odom  Odometry ("odom" -> "base_link"): position (x2, 0, y2), pitch theta2,
  twist in base_link: linear (c*dx2 - s*dy2, 0, s*dx2 + c*dy2), angular.y = dtheta2
* /hopper/contact UInt8; /hopper/foot PointStamped (x0, 0, y0);
  /hopper/foot/wrench WrenchStamped force (Fx, 0, Fy)
* controller: /hopper/command JointState name=[hip, leg_actuator],
  position=[0, cmd_chi], velocity=[], effort=[cmd_tau, 0]; /hopper/controller_phase UInt8
* setpoints: speed -> /cmd_vel TwistStamped; height -> /hopper/desired_height
  Float64; position -> /hopper/desired_position PointStamped
"""
from __future__ import annotations

import warnings
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import chain, cycle
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hopper_sim.model import conventions as cv
from hopper_sim.run.rundata import CONTROLLER_FIELDS, Run

__all__ = [
    "RecordingWriter",
    "SETPOINT_TOPICS",
    "SPECS",
    "TYPESTORE",
    "read_messages",
    "serialize_topic",
    "stamps_ns",
    "write_recording",
]

FloatArray = npt.NDArray[np.float64]

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

#: setpoint kind -> topic it is written to
SETPOINT_TOPICS: dict[str, str] = {
    "speed": cv.TOPIC_CMD_VEL,
    "height": cv.TOPIC_DESIRED_HEIGHT,
    "position": cv.TOPIC_DESIRED_POSITION,
}

_STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_CHUNK_TICKS = 10_000  # ticks serialized at once by write_recording (bounds memory)
_NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------- data
# What the bag carries of a Run (hopper_sim.run.rundata): every per-tick array but
# the foot velocity dx0, dy0 (checked when present, never written).
_STATE_FIELDS = (
    "t", "x0", "y0", "theta1", "theta2", "w", "dtheta1", "dtheta2",
    "dw", "chi", "dchi", "x2", "y2", "dx2", "dy2", "tau", "F_K", "Fx", "Fy",
)
_UNWRITTEN_FIELDS = ("dx0", "dy0")
_UINT8_FIELDS = ("contact", "phase")


def _as_array(name: str, value: Any, dtype: type) -> np.ndarray:
    """Coerce one field, refusing what would corrupt a bag (NaN, wrong shape, out of range)."""
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise ValueError(f"Run.{name} must be 1-D, got shape {arr.shape}")
    if dtype is np.uint8:
        if arr.size and not np.issubdtype(arr.dtype, np.integer) and not np.issubdtype(
            arr.dtype, np.bool_
        ):
            bad = ~np.isfinite(arr) | (arr != np.round(arr))
            if bad.any():
                raise ValueError(f"Run.{name} must be integer, bad at index {int(np.argmax(bad))}")
        bad = (arr < 0) | (arr > 255)
        if bad.any():
            raise ValueError(f"Run.{name} must fit uint8, bad at index {int(np.argmax(bad))}")
        return np.ascontiguousarray(arr, dtype=np.uint8)
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        idx = int(np.argmin(finite))
        raise ValueError(f"Run.{name} is not finite at index {idx} ({arr[idx]})")
    return arr


def _validated(rec: Run) -> tuple[dict[str, np.ndarray], int]:
    """Coerce and check every array; return them by name and the tick count."""
    names = list(_STATE_FIELDS) + ["contact"]
    names += [n for n in _UNWRITTEN_FIELDS if getattr(rec, n) is not None]
    present = [n for n in CONTROLLER_FIELDS if getattr(rec, n) is not None]
    if present:
        missing = [n for n in CONTROLLER_FIELDS if getattr(rec, n) is None]
        if missing:
            raise ValueError(f"Run.{missing[0]} is None but {present[0]} is given "
                             "(controller arrays are all or none)")
        names += list(CONTROLLER_FIELDS)
    arrays: dict[str, np.ndarray] = {}
    for name in names:
        value = getattr(rec, name)
        if value is None:
            raise ValueError(f"Run.{name} is required")
        arrays[name] = _as_array(name, value, np.uint8 if name in _UINT8_FIELDS else np.float64)
    # blame the odd one out, not t, when t itself is the short array
    lengths = Counter(len(a) for a in arrays.values())
    n = max(lengths, key=lambda m: (lengths[m], m == len(arrays["t"])))
    for name, arr in arrays.items():
        if len(arr) != n:
            raise ValueError(f"Run.{name} has length {len(arr)}, but {lengths[n]} "
                             f"other arrays have length {n}")
    if n and arrays["t"].min() < 0:
        raise ValueError(f"Run.t is negative at index {int(np.argmax(arrays['t'] < 0))}")
    if n and arrays["t"].max() >= 2**31:
        raise ValueError("Run.t exceeds the int32 seconds of builtin_interfaces/Time")
    contact = arrays["contact"]
    if (contact > 1).any():
        raise ValueError(f"Run.contact must be 0/1, bad at index {int(np.argmax(contact > 1))}")
    for i, sp in enumerate(rec.setpoints):
        _check_setpoint(*sp, where=f"Run.setpoints[{i}]")
    return arrays, n


def _check_setpoint(t: float, kind: str, value: float, where: str = "setpoint") -> None:
    if kind not in SETPOINT_TOPICS:
        raise ValueError(f"{where}: kind {kind!r} not in {sorted(SETPOINT_TOPICS)}")
    if not (np.isfinite(t) and 0 <= t < 2**31):
        raise ValueError(f"{where}: t={t!r} must be finite and >= 0")
    if not np.isfinite(value):
        raise ValueError(f"{where}: value={value!r} is not finite")


def stamps_ns(t: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Sim time [s] -> integer ns, rounded to nearest so that 0.001*k is exactly k ms."""
    return np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


# --------------------------------------------------------------- message builders
def _msg(typename: str) -> Any:
    return TYPESTORE.types[typename]


def _header(v: Mapping[str, Any], frame_id: str) -> Any:
    time = _msg("builtin_interfaces/msg/Time")(sec=int(v["sec"]), nanosec=int(v["nanosec"]))
    return _msg("std_msgs/msg/Header")(stamp=time, frame_id=frame_id)


def _vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _msg("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _point(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _msg("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))


def _f64(values: Sequence[float]) -> FloatArray:
    return np.array(values, dtype=np.float64)


def _build_joint_states(v: Mapping[str, Any]) -> Any:
    return _msg("sensor_msgs/msg/JointState")(
        header=_header(v, ""),
        name=list(cv.JOINT_NAMES),
        position=_f64([v["pos0"], v["pos1"], v["pos2"]]),
        velocity=_f64([v["vel0"], v["vel1"], v["vel2"]]),
        effort=_f64([v["eff0"], v["eff1"], 0.0]),
    )


def _build_command(v: Mapping[str, Any]) -> Any:
    return _msg("sensor_msgs/msg/JointState")(
        header=_header(v, ""),
        name=[cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR],
        position=_f64([0.0, v["pos1"]]),
        velocity=_f64([]),
        effort=_f64([v["eff0"], 0.0]),
    )


def _build_odom(v: Mapping[str, Any]) -> Any:
    pose = _msg("geometry_msgs/msg/Pose")(
        position=_point(v["px"], 0.0, v["pz"]),
        orientation=_msg("geometry_msgs/msg/Quaternion")(
            x=0.0, y=float(v["qy"]), z=0.0, w=float(v["qw"])),
    )
    twist = _msg("geometry_msgs/msg/Twist")(
        linear=_vec3(v["vx"], 0.0, v["vz"]), angular=_vec3(0.0, v["wy"], 0.0))
    return _msg("nav_msgs/msg/Odometry")(
        header=_header(v, cv.FRAME_ODOM),
        child_frame_id=cv.FRAME_BASE,
        pose=_msg("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36)),
        twist=_msg("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=np.zeros(36)),
    )


def _build_uint8(v: Mapping[str, Any]) -> Any:
    return _msg("std_msgs/msg/UInt8")(data=int(v["data"]))


def _build_foot(v: Mapping[str, Any]) -> Any:
    return _msg("geometry_msgs/msg/PointStamped")(
        header=_header(v, cv.FRAME_ODOM), point=_point(v["px"], 0.0, v["pz"]))


def _build_wrench(v: Mapping[str, Any]) -> Any:
    wrench = _msg("geometry_msgs/msg/Wrench")(force=_vec3(v["fx"], 0.0, v["fz"]), torque=_vec3())
    return _msg("geometry_msgs/msg/WrenchStamped")(header=_header(v, cv.FRAME_ODOM), wrench=wrench)


def _build_cmd_vel(v: Mapping[str, Any]) -> Any:
    twist = _msg("geometry_msgs/msg/Twist")(linear=_vec3(v["value"]), angular=_vec3())
    return _msg("geometry_msgs/msg/TwistStamped")(header=_header(v, cv.FRAME_BASE), twist=twist)


def _build_height(v: Mapping[str, Any]) -> Any:
    return _msg("std_msgs/msg/Float64")(data=float(v["value"]))


def _build_position(v: Mapping[str, Any]) -> Any:
    return _msg("geometry_msgs/msg/PointStamped")(
        header=_header(v, cv.FRAME_ODOM), point=_point(v["value"]))


Columns = dict[str, np.ndarray]


def _cols_joint_states(a: Columns) -> Columns:
    return {"pos0": a["theta1"] - a["theta2"], "pos1": a["w"], "pos2": a["chi"],
            "vel0": a["dtheta1"] - a["dtheta2"], "vel1": a["dw"], "vel2": a["dchi"],
            "eff0": a["tau"], "eff1": a["F_K"]}


def _cols_odom(a: Columns) -> Columns:
    p = a["theta2"]
    c, s = np.cos(p), np.sin(p)
    return {"px": a["x2"], "pz": a["y2"], "qy": np.sin(p / 2), "qw": np.cos(p / 2),
            "vx": c * a["dx2"] - s * a["dy2"], "vz": s * a["dx2"] + c * a["dy2"],
            "wy": a["dtheta2"]}


_STAMP = (("sec", "<i4"), ("nanosec", "<u4"))


@dataclass(frozen=True)
class _TopicSpec:
    """How one topic's messages are built: numeric fields, a builder and the column source."""

    topic: str
    build: Callable[[Mapping[str, Any]], Any]
    fields: tuple[tuple[str, str], ...]            # (name, numpy dtype) of variable fields
    columns: Callable[[Columns], Columns] | None = None  # per-tick arrays -> field columns

    @property
    def msgtype(self) -> str:
        return cv.TOPIC_TYPES[self.topic]


_F8 = "<f8"
_SENSED = (
    _TopicSpec(cv.TOPIC_JOINT_STATES, _build_joint_states,
               _STAMP + tuple((f, _F8) for f in
                              ("pos0", "pos1", "pos2", "vel0", "vel1", "vel2", "eff0", "eff1")),
               _cols_joint_states),
    _TopicSpec(cv.TOPIC_ODOM, _build_odom,
               _STAMP + tuple((f, _F8) for f in ("px", "pz", "qy", "qw", "vx", "vz", "wy")),
               _cols_odom),
    _TopicSpec(cv.TOPIC_CONTACT, _build_uint8, (("data", "u1"),),
               lambda a: {"data": a["contact"]}),
    _TopicSpec(cv.TOPIC_FOOT, _build_foot, _STAMP + (("px", _F8), ("pz", _F8)),
               lambda a: {"px": a["x0"], "pz": a["y0"]}),
    _TopicSpec(cv.TOPIC_FOOT_WRENCH, _build_wrench, _STAMP + (("fx", _F8), ("fz", _F8)),
               lambda a: {"fx": a["Fx"], "fz": a["Fy"]}),
)
_CONTROLLER = (
    _TopicSpec(cv.TOPIC_COMMAND, _build_command, _STAMP + (("pos1", _F8), ("eff0", _F8)),
               lambda a: {"pos1": a["cmd_chi"], "eff0": a["cmd_tau"]}),
    _TopicSpec(cv.TOPIC_CONTROLLER_PHASE, _build_uint8, (("data", "u1"),),
               lambda a: {"data": a["phase"]}),
)
_SETPOINT = {
    "speed": _TopicSpec(cv.TOPIC_CMD_VEL, _build_cmd_vel, _STAMP + (("value", _F8),)),
    "height": _TopicSpec(cv.TOPIC_DESIRED_HEIGHT, _build_height, (("value", _F8),)),
    "position": _TopicSpec(cv.TOPIC_DESIRED_POSITION, _build_position, _STAMP + (("value", _F8),)),
}
SPECS: dict[str, _TopicSpec] = {s.topic: s for s in (*_SENSED, *_CONTROLLER, *_SETPOINT.values())}


# ------------------------------------------------------------------ fast serializer
def _serialize_one(spec: _TopicSpec, values: Mapping[str, Any]) -> bytes:
    msg = spec.build(values)
    return bytes(TYPESTORE.serialize_cdr(msg, spec.msgtype, little_endian=True))


def _sentinel(dtype: str, k: int) -> Any:
    """A value whose every byte is 0x11*k, so a field's full extent shows in a byte diff."""
    return np.frombuffer(bytes([0x11 * k]) * np.dtype(dtype).itemsize, dtype=dtype)[0].item()


@dataclass(frozen=True)
class _Layout:
    """Template bytes of one topic and a structured dtype placing each field at its offset."""

    template: npt.NDArray[np.uint8]
    dtype: np.dtype


def _derive_layout(spec: _TopicSpec) -> _Layout:
    """Locate each field by serializing the template with two sentinels and diffing."""
    base = {name: 0 for name, _ in spec.fields}
    template = np.frombuffer(_serialize_one(spec, base), dtype=np.uint8)
    offsets = []
    for name, dtype in spec.fields:
        a, b = (np.frombuffer(_serialize_one(spec, {**base, name: _sentinel(dtype, k)}), np.uint8)
                for k in (1, 2))
        if len(a) != len(template) or len(b) != len(template):
            raise AssertionError(f"{spec.topic}.{name}: message size depends on the value")
        diff = np.flatnonzero(a != b)
        size = np.dtype(dtype).itemsize
        if diff.size != size or diff[-1] - diff[0] != size - 1:
            raise AssertionError(f"{spec.topic}.{name}: not a contiguous {size}-byte field")
        offsets.append(int(diff[0]))
    dt = np.dtype({"names": [n for n, _ in spec.fields], "formats": [d for _, d in spec.fields],
                   "offsets": offsets, "itemsize": len(template)})
    return _Layout(template.copy(), dt)


def _fill(layout: _Layout, cols: Mapping[str, np.ndarray], n: int) -> list[bytes]:
    """Build n messages: tile the template, write each column through a structured view."""
    buf = np.tile(layout.template, (n, 1))
    rows = buf.view(layout.dtype).reshape(n)
    for name in layout.dtype.names or ():
        rows[name] = cols[name]
    return buf.view(f"V{layout.template.size}").reshape(n).tolist()


def _random_values(spec: _TopicSpec, rng: np.random.Generator) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, dtype in spec.fields:
        if name == "sec":
            out[name] = int(rng.integers(0, 2**31))
        elif name == "nanosec":
            out[name] = int(rng.integers(0, _NS_PER_S))
        elif dtype == "u1":
            out[name] = int(rng.integers(0, 256))
        else:
            out[name] = float(rng.standard_normal() * 10.0 ** rng.integers(-5, 6))
    return out


def _check_layout(spec: _TopicSpec, layout: _Layout) -> bool:
    """True if the fast bytes equal serialize_cdr for a few random messages."""
    rng = np.random.default_rng(12345)
    samples = [_random_values(spec, rng) for _ in range(3)]
    cols = {name: np.array([s[name] for s in samples], dtype=dt) for name, dt in spec.fields}
    fast = _fill(layout, cols, len(samples))
    return all(f == _serialize_one(spec, s) for f, s in zip(fast, samples))


_LAYOUTS: dict[str, _Layout | None] = {}


def _layout_for(spec: _TopicSpec) -> _Layout | None:
    """Checked layout of a topic, or None (-> typestore path) if the check ever fails."""
    if spec.topic not in _LAYOUTS:
        layout: _Layout | None
        try:
            layout = _derive_layout(spec)
            ok = _check_layout(spec, layout)
        except AssertionError as err:
            ok, reason = False, str(err)
        else:
            reason = "bytes differ from serialize_cdr"
        if not ok:
            warnings.warn(f"hopper_sim.run.bag: fast serializer disabled for {spec.topic} ({reason}); "
                          "using the slow typestore path", RuntimeWarning, stacklevel=3)
            layout = None
        _LAYOUTS[spec.topic] = layout
    return _LAYOUTS[spec.topic]


def serialize_topic(topic: str, cols: Mapping[str, np.ndarray], n: int,
                    fast: bool = True) -> list[bytes]:
    """CDR bytes of n messages of ``topic`` from field columns (names as in SPECS[topic].fields).

    Public mainly so tests can compare the fast path with ``fast=False`` (typestore).
    """
    spec = SPECS[topic]
    layout = _layout_for(spec) if fast else None
    if layout is not None:
        return _fill(layout, cols, n)
    names = [name for name, _ in spec.fields]
    return [_serialize_one(spec, {k: cols[k][i] for k in names}) for i in range(n)]


# -------------------------------------------------------------------------- writer
class RecordingWriter:
    """Streaming bag writer: feed it Run chunks (``Run.ticks``) as the sim runs.

    Opens the bag on construction (rosbags refuses an existing path).  Use as a
    context manager; on an exception the bag is aborted (no metadata.yaml).
    """

    def __init__(self, path: str | Path, storage: str = "mcap", with_controller: bool = True) -> None:
        if storage not in _STORAGES:
            raise ValueError(f"storage must be one of {sorted(_STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.with_controller = with_controller
        self.message_count = 0
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=_STORAGES[storage])
        self._writer.open()
        specs = _SENSED + (_CONTROLLER if with_controller else ())
        self._specs = specs
        self._conns = [self._writer.add_connection(s.topic, s.msgtype, typestore=TYPESTORE)
                       for s in specs]
        self._setpoint_conns: dict[str, Any] = {}  # added on first use: no empty topics
        for spec in specs:
            _layout_for(spec)

    def write_chunk(self, chunk: Run) -> None:
        """Write the chunk's setpoints, then all its ticks (tick-major, topic order fixed)."""
        if chunk.has_controller != self.with_controller:
            raise ValueError(f"chunk {'has' if chunk.has_controller else 'lacks'} controller arrays "
                             f"but writer has with_controller={self.with_controller}")
        arrays, n = _validated(chunk)
        for t, kind, value in sorted(chunk.setpoints, key=lambda s: s[0]):
            self.write_setpoint(t, kind, value)
        if n == 0:
            return
        ns = stamps_ns(arrays["t"])
        sec, nanosec = np.divmod(ns, _NS_PER_S)
        per_topic = []
        for spec in self._specs:
            assert spec.columns is not None
            cols = spec.columns(arrays)
            cols["sec"], cols["nanosec"] = sec, nanosec
            per_topic.append(serialize_topic(spec.topic, cols, n))
        stamps = np.repeat(ns, len(per_topic)).tolist()
        # C-level iteration: the per-message cost is then almost all rosbags' own write().
        deque(map(self._writer.write, cycle(self._conns), stamps,
                  chain.from_iterable(zip(*per_topic))), maxlen=0)
        self.message_count += n * len(per_topic)

    def write_setpoint(self, t: float, kind: str, value: float) -> None:
        """Write one setpoint event (kind in SETPOINT_TOPICS) stamped t."""
        _check_setpoint(t, kind, value)
        spec = _SETPOINT[kind]
        if kind not in self._setpoint_conns:
            self._setpoint_conns[kind] = self._writer.add_connection(
                spec.topic, spec.msgtype, typestore=TYPESTORE)
        ns = int(stamps_ns([t])[0])
        sec, nanosec = divmod(ns, _NS_PER_S)
        data = _serialize_one(spec, {"sec": sec, "nanosec": nanosec, "value": float(value)})
        self._writer.write(self._setpoint_conns[kind], ns, data)
        self.message_count += 1

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml).  Idempotent."""
        if self._writer.storage is not None:
            self._writer.close()

    def abort(self) -> None:
        """Stop without finishing the bag, e.g. after an error."""
        self._writer.abort()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _slice(rec: Run, start: int, stop: int, setpoints: list[tuple[float, str, float]]) -> Run:
    chunk = rec.ticks(slice(start, stop))
    chunk.setpoints = setpoints
    return chunk


def write_recording(path: str | Path, rec: Run, storage: str = "mcap") -> int:
    """Write a whole Run to a new bag; returns the number of messages written."""
    _, n = _validated(rec)  # fail before creating anything on disk
    pending = sorted(rec.setpoints, key=lambda s: s[0])
    t = np.asarray(rec.t, dtype=np.float64)
    with RecordingWriter(path, storage, with_controller=rec.has_controller) as writer:
        for start in range(0, max(n, 1), _CHUNK_TICKS):
            stop = min(start + _CHUNK_TICKS, n)
            # setpoints go just before the chunk whose time span reaches them
            k = len(pending) if stop >= n else int(np.searchsorted(
                [s[0] for s in pending], t[stop], side="left"))
            writer.write_chunk(_slice(rec, start, stop, pending[:k]))
            pending = pending[k:]
        return writer.message_count


# -------------------------------------------------------------------------- reader
def read_messages(path: str | Path, topics: Sequence[str] | None = None
                  ) -> Iterator[tuple[str, int, Any]]:
    """Yield (topic, log time ns, deserialized message) from a bag, in time order."""
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, t_ns, TYPESTORE.deserialize_cdr(raw, conn.msgtype)
