"""Write hopper runs to rosbag2 bags (mcap or sqlite3) fast, with rosbags only.

Why not just ``typestore.serialize_cdr`` per message: it costs ~10 us each, and an
80 s run at 1 kHz is ~560k messages.  Every topic here has a fixed layout
(hopper_sim.run.wire): whole chunks of messages are filled at once through a
numpy structured view of the template, bytes exactly as rosbags writes them.
The message mapping (which row column goes where) is wire's module doc.
"""
from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterator, Sequence
from itertools import chain, cycle
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from hopper_sim.model import conventions as cv
from hopper_sim.run import wire
from hopper_sim.run.rundata import CONTROLLER_FIELDS, Run
from hopper_sim.run.wire import TYPESTORE

__all__ = [
    "RecordingWriter",
    "SETPOINT_TOPICS",
    "TYPESTORE",
    "read_messages",
    "stamps_ns",
    "write_recording",
]

FloatArray = npt.NDArray[np.float64]

#: setpoint kind -> topic it is written to
SETPOINT_TOPICS: dict[str, str] = {kind: cv.resolve(c.topic)
                                   for kind, c in wire.SETPOINTS.items()}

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
        codecs = wire.STATE + (wire.CONTROLLER if with_controller else ())
        self._codecs = codecs
        # the names resolved at the root namespace, as a root-namespace recorder stores them
        self._conns = [self._writer.add_connection(cv.resolve(c.topic), c.msgtype,
                                                   typestore=TYPESTORE)
                       for c in codecs]
        self._setpoint_conns: dict[str, Any] = {}  # added on first use: no empty topics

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
        stamps = np.repeat(ns, len(per_topic)).tolist()
        # C-level iteration: the per-message cost is then almost all rosbags' own write().
        deque(map(self._writer.write, cycle(self._conns), stamps,
                  chain.from_iterable(zip(*per_topic))), maxlen=0)
        self.message_count += n * len(per_topic)

    def write_setpoint(self, t: float, kind: str, value: float) -> None:
        """Write one setpoint event (kind in SETPOINT_TOPICS) stamped t."""
        _check_setpoint(t, kind, value)
        codec = wire.SETPOINTS[kind]
        if kind not in self._setpoint_conns:
            self._setpoint_conns[kind] = self._writer.add_connection(
                cv.resolve(codec.topic), codec.msgtype, typestore=TYPESTORE)
        ns = int(stamps_ns([t])[0])
        data = wire.setpoint_payload(kind, ns, value)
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


def _controller_columns(codec: wire.Codec, arrays: dict[str, np.ndarray]
                        ) -> dict[str, np.ndarray]:
    """The controller topics' fields: the command by its Run names, the phase."""
    if codec is wire.CONTROLLER_PHASE:
        return {"data": arrays["phase"]}
    return {name: arrays[name] for name in codec.values}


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
