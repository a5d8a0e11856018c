"""Write hopper runs to rosbag2 bags (mcap or sqlite3) fast, with rosbags only.

Why not just ``typestore.serialize_cdr`` per message: it costs ~10 us each, and an
80 s run at 1 kHz is ~560k messages.  Every topic here has a fixed layout
(hopper_sim.run.wire): whole chunks of messages are filled at once through a
numpy structured view of the template, bytes exactly as rosbags writes them.
The message mapping (which row column goes where) is wire's module doc.

Every bag also carries what RViz2 and Foxglove draw the robot from
(conventions.VIZ_TOPIC_TYPES): /robot_description (the URDF of the run's model,
hopper_sim.model.urdf) and /tf_static once, at the first state; /tf and
/hopper/markers at VIZ_RATE_HZ (hopper_sim.run.frames).  metadata.yaml holds each
topic's offered QoS (conventions.OFFERED_QOS) and, as custom data, the run's
identity (:func:`run_metadata`: scenario, parameter digest, hopper_sim version).
"""
from __future__ import annotations

import hashlib
import json
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from itertools import chain, cycle
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

import hopper_sim
from hopper_sim.model import conventions as cv
from hopper_sim.model import urdf
from hopper_sim.model.params import SimParams
from hopper_sim.run import frames, rosbags_compat, wire
from hopper_sim.run.rundata import CHUNK_TICKS, CONTROLLER_FIELDS, Run
from hopper_sim.run.wire import TYPESTORE

__all__ = [
    "RecordingWriter",
    "SETPOINT_TOPICS",
    "TYPESTORE",
    "mark_format",
    "read_messages",
    "run_metadata",
    "stamps_ns",
    "write_recording",
]

FloatArray = npt.NDArray[np.float64]

#: setpoint kind -> topic it is written to
SETPOINT_TOPICS: dict[str, str] = {kind: cv.resolve(c.topic)
                                   for kind, c in wire.SETPOINTS.items()}

_STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_CHUNK_TICKS = CHUNK_TICKS  # ticks serialized at once by write_recording (bounds memory)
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


# -------------------------------------------------------------------------- writer
class RecordingWriter:
    """Streaming bag writer: feed it Run chunks (``Run.ticks``) as the sim runs.

    Opens the bag on construction (rosbags refuses an existing path).  Use as a
    context manager; on an exception the bag is aborted (no metadata.yaml).
    """

    def __init__(self, path: str | Path, storage: str = "mcap", with_controller: bool = True,
                 sim: SimParams | None = None, custom: dict[str, str] | None = None) -> None:
        if storage not in _STORAGES:
            raise ValueError(f"storage must be one of {sorted(_STORAGES)}, got {storage!r}")
        sim = sim if sim is not None else SimParams()
        description = urdf.robot_urdf(sim)   # a model that cannot be drawn: refused here
        self.path = Path(path)
        self.with_controller = with_controller
        self.message_count = 0
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=_STORAGES[storage])
        self._writer.open()
        self._put = rosbags_compat.fast_write(self._writer)   # = _writer.write, faster
        mark_format(self._writer)
        for key, value in (custom or {}).items():
            self._writer.set_custom_data(key, value)
        codecs = wire.STATE + (wire.CONTROLLER if with_controller else ())
        self._codecs = codecs
        self._conns = [self._add(c.topic, c.msgtype) for c in codecs]
        self._setpoint_conns: dict[str, Any] = {}  # added on first use: no empty topics
        # what the viewers draw from (module doc)
        self._description = wire.robot_description_payload(description)
        self._frames = frames.Frames(urdf.joints(sim))
        self._viz_conns = {t: self._add(t, cv.VIZ_TOPIC_TYPES[t]) for t in cv.VIZ_TOPIC_TYPES}
        self._started = False
        self._slot: int | None = None
        self._cg_print = frames.CgPrint()

    def _add(self, topic: str, msgtype: str) -> Any:
        # the name resolved at the root namespace, as a root-namespace recorder stores it
        return self._writer.add_connection(
            cv.resolve(topic), msgtype, typestore=TYPESTORE,
            offered_qos_profiles=rosbags_compat.qos_profiles(cv.OFFERED_QOS.get(topic)))

    def _write_once(self, ns: int) -> None:
        """/robot_description and /tf_static, stamped with the first state."""
        sec, nsec = divmod(ns, _NS_PER_S)
        static = frames.pack(wire.TF_STATIC, self._frames.tf_static(sec, nsec))
        for topic, data in ((cv.TOPIC_ROBOT_DESCRIPTION, self._description),
                            (cv.TOPIC_TF_STATIC, static)):
            self._put(self._viz_conns[topic], ns, data)
        self.message_count += 2
        self._started = True

    def _viz(self, arrays: dict[str, np.ndarray], rows: Any, ns: np.ndarray,
             sec: np.ndarray, nanosec: np.ndarray) -> tuple[np.ndarray, list[list[bytes]]]:
        """The drawn ticks of a chunk and their /tf and /hopper/markers messages."""
        start, end = self._cg_print.columns(arrays["x2"], arrays["contact"])
        due, self._slot = frames.due_mask(ns, self._slot)
        idx = np.flatnonzero(due)
        if not len(idx):
            return idx, []
        js = {k: v[idx] for k, v in wire.JOINT_STATES.columns(rows).items()}
        odom = {k: v[idx] for k, v in wire.ODOM.columns(rows).items()}
        s, n = sec[idx], nanosec[idx]
        tf = self._frames.tf(s, n, js, odom)
        mk = self._frames.markers(s, n, js, odom, arrays["contact"][idx],
                                  (start[idx], end[idx]))
        return idx, [wire.TF.fill(tf, len(idx)), wire.MARKERS.fill(mk, len(idx))]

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
        rows = wire.RowColumns(arrays)
        per_topic = []
        for codec in self._codecs:
            cols = _controller_columns(codec, arrays) if codec.from_row is None else \
                codec.columns(rows)
            cols["sec"], cols["nanosec"] = sec, nanosec
            per_topic.append(codec.fill(cols, n))
        if not self._started:
            self._write_once(int(ns[0]))
        idx, viz = self._viz(arrays, rows, ns, sec, nanosec)
        viz_conns = [self._viz_conns[cv.TOPIC_TF], self._viz_conns[cv.TOPIC_MARKERS]]
        ticks = list(zip(*per_topic))
        stamps = ns.tolist()
        write, k = self._put, len(per_topic)
        # tick-major, each drawn tick's frames right after its state; C-level iteration
        # over the ticks between: the per-message cost is then almost all rosbags' write()
        a = 0
        for j, i in enumerate(idx.tolist() + [n - 1]):
            b = i + 1
            deque(map(write, cycle(self._conns), np.repeat(stamps[a:b], k).tolist(),
                      chain.from_iterable(ticks[a:b])), maxlen=0)
            a = b
            if j < len(idx):
                for conn, msgs in zip(viz_conns, viz):
                    write(conn, stamps[i], msgs[j])
        self.message_count += n * len(per_topic) + len(idx) * len(viz)

    def write_setpoint(self, t: float, kind: str, value: float) -> None:
        """Write one setpoint event (kind in SETPOINT_TOPICS) stamped t."""
        _check_setpoint(t, kind, value)
        codec = wire.SETPOINTS[kind]
        if kind not in self._setpoint_conns:
            self._setpoint_conns[kind] = self._add(codec.topic, codec.msgtype)
        ns = int(stamps_ns([t])[0])
        data = wire.setpoint_payload(kind, ns, value)
        self._put(self._setpoint_conns[kind], ns, data)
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


def _controller_columns(codec: wire.Codec, arrays: dict[str, np.ndarray]
                        ) -> dict[str, np.ndarray]:
    """The controller topics' fields: the command by its Run names, the phase."""
    if codec is wire.CONTROLLER_PHASE:
        return {"data": arrays["phase"]}
    assert codec is wire.COMMAND
    return {"cmd_chi": arrays["cmd_chi"],
            "cmd_hip_effort": cv.HIP_EFFORT_SIGN * arrays["cmd_tau"] + 0.0}  # wire's sign


def mark_format(writer: Writer) -> None:
    """Name the bag format (conventions.BAG_FORMAT) in an open rosbags Writer's custom data."""
    writer.set_custom_data(cv.BAG_FORMAT_KEY, str(cv.BAG_FORMAT))


def _slice(rec: Run, start: int, stop: int, setpoints: list[tuple[float, str, float]]) -> Run:
    chunk = rec.ticks(slice(start, stop))
    chunk.setpoints = setpoints
    return chunk


def write_recording(path: str | Path, rec: Run, storage: str = "mcap") -> int:
    """Write a whole Run to a new bag; returns the number of messages written."""
    _, n = _validated(rec)  # fail before creating anything on disk
    pending = sorted(rec.setpoints, key=lambda s: s[0])
    t = np.asarray(rec.t, dtype=np.float64)
    sim = rec.scenario.sim if rec.scenario is not None else None
    with RecordingWriter(path, storage, with_controller=rec.has_controller, sim=sim,
                         custom=run_metadata(rec.scenario)) as writer:
        for start in range(0, max(n, 1), _CHUNK_TICKS):
            stop = min(start + _CHUNK_TICKS, n)
            # setpoints go just before the chunk whose time span reaches them
            k = len(pending) if stop >= n else int(np.searchsorted(
                [s[0] for s in pending], t[stop], side="left"))
            writer.write_chunk(_slice(rec, start, stop, pending[:k]))
            pending = pending[k:]
        return writer.message_count


def params_digest(scenario: Any) -> str:
    """sha256 of the run's parameters (sim groups and controller) as canonical JSON."""
    doc = {"sim": {g: getattr(scenario.sim, g).as_dict() for g in SimParams.GROUPS},
           "control": scenario.control.as_dict(), "initial": scenario.initial,
           "schedule": [(e.t, e.changes) for e in scenario.schedule]}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


#: custom data keys of metadata.yaml (rosbag2 custom_data)
META_SCENARIO, META_DIGEST, META_VERSION = ("hopper_sim.scenario", "hopper_sim.params_digest",
                                            "hopper_sim.version")


def run_metadata(scenario: Any | None) -> dict[str, str]:
    """The run's identity for a bag's custom data: scenario name, parameter digest
    (:func:`params_digest`; "" without a scenario), hopper_sim version."""
    return {META_SCENARIO: scenario.name if scenario is not None else "",
            META_DIGEST: params_digest(scenario) if scenario is not None else "",
            META_VERSION: hopper_sim.__version__}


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
