"""Load a hopper bag into typed numpy arrays on one time base, with its hop events.

    run = load_run("runs/fig10")          # rosbag2 dir (mcap/sqlite3), .mcap or .db3
    run.t, run.y2, run.theta2, ...        # per tick, paper names (hopper_sim.run.rundata.Run)
    run.events.times("touchdown")         # TOUCHDOWN, BOTTOM, LIFT-OFF, TOP [s]
    run.topics["odom"]["x2"]              # each topic as recorded, with its own times
    load_run("runs/two", namespace="/a")   # a bag of the hopper in namespace /a

Messages are mapped back to the paper's quantities exactly as hopper_sim.run.wire
writes them (see its docstring).  Only rosbag2 standard data are used, so a bag
from ``ros2 bag record`` of the same topics loads the same way:

* stamped topics are timed by their header stamp (sim time); unstamped ones
  (/hopper/contact, /hopper/controller_phase, /hopper/desired_height) by the
  stamp of the /odom message nearest in log time (identical in our own bags,
  where log time = stamp);
* every per-tick topic is put on the /odom time base: as is when the stamps
  match, else interpolated (continuous) or held (contact, phase);
* topic names are matched by their tail (hopper_sim.model.conventions.relative):
  ``/odom`` (the root namespace, ``hopper run --bag``) and ``/a/odom`` (a
  recorder in namespace ``/a``) alike; ``run.topics`` is keyed by the relative
  name, each Topic's ``name`` is the one in the bag.  A bag that holds the
  hopper of more than one namespace needs ``namespace=``;
* a bag cut short (recorder killed: MCAP without footer, maybe no
  metadata.yaml) is read up to its last complete record, with a
  :class:`TruncatedBagWarning` saying how much was recovered.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hopper_sim.model import conventions as cv
from hopper_sim.run import wire
from hopper_sim.run.errors import (
    BagError,
    EmptyBagError,
    MissingTopicError,
    TruncatedBagWarning,
    WrongTypeError,
)
from hopper_sim.run.rawbag import RawBag, RawTopic, read_bag
from hopper_sim.run.rundata import Recovery, Run, Topic

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = ["TOPICS", "REQUIRED", "load_run"]

_NS = 1_000_000_000


# ------------------------------------------------------------------ topic mapping
@dataclass(frozen=True)
class TopicDef:
    """How one topic's messages become named arrays: its wire codec, read by names."""

    codec: wire.Codec

    @property
    def topic(self) -> str:
        return self.codec.topic

    @property
    def msgtype(self) -> str:
        return self.codec.msgtype

    @property
    def stamped(self) -> bool:
        return self.codec.stamped

    @property
    def dtypes(self) -> dict[str, str]:
        """Output field -> dtype (stamps as int64)."""
        return self.codec.out_dtypes


#: /joint_states fields (paper names) besides the stamp
_JS = wire.JOINT_STATES.values

#: every topic the analysis reads, by name
TOPICS: dict[str, TopicDef] = {c.topic: TopicDef(c) for c in (
    *wire.STATE, *wire.CONTROLLER, *wire.SETPOINTS.values())}

#: topics without which a run cannot be analysed
REQUIRED = (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_CONTACT, cv.TOPIC_FOOT)
_PER_TICK = (cv.TOPIC_ODOM, cv.TOPIC_JOINT_STATES, cv.TOPIC_CONTACT, cv.TOPIC_FOOT,
             cv.TOPIC_FOOT_WRENCH, cv.TOPIC_COMMAND, cv.TOPIC_CONTROLLER_PHASE)
_SETPOINT_TOPICS = {cv.TOPIC_CMD_VEL: "speed", cv.TOPIC_DESIRED_HEIGHT: "height",
                    cv.TOPIC_DESIRED_POSITION: "position"}


# ----------------------------------------------------------------------- loading
class _Ours:
    """The bag names of our topics in any namespace (read_bag's filter)."""

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and cv.relative(name, TOPICS) is not None


def _namespace(raw: RawBag, namespace: str | None) -> tuple[str, dict[str, str]]:
    """The namespace whose hopper to load (the one given, else the only one in the bag)
    and, for each of our topics the bag has there, relative name -> name in the bag."""
    found: dict[str, dict[str, str]] = {}
    for name in raw.declared:
        got = cv.relative(name, TOPICS)
        if got is not None:
            found.setdefault(got[0], {})[got[1]] = name
    if namespace is not None:
        ns = cv.normalize_namespace(namespace)
    else:
        with_odom = sorted(n for n, names in found.items() if cv.TOPIC_ODOM in names)
        if len(with_odom) > 1:
            raise BagError(f"{raw.path}: the bag holds the hopper of {len(with_odom)} "
                           f"namespaces ({', '.join(with_odom)}); choose one "
                           "(load_run(..., namespace=NS))")
        ns = with_odom[0] if with_odom else "/"
    return ns, found.get(ns, {})


def _check_topics(raw: RawBag, required: Iterable[str], ns: str,
                  stored: Mapping[str, str]) -> None:
    present = list(raw.declared)
    for topic in required:
        name = stored.get(topic, cv.resolve(topic, ns))
        types = raw.declared.get(name)
        expected = cv.TOPIC_TYPES[topic]
        if not types:
            raise MissingTopicError(name, present)
        if expected not in types:
            raise WrongTypeError(name, expected, ", ".join(sorted(types)))


def _extract(raw: list[RawTopic], d: TopicDef) -> tuple[dict[str, np.ndarray], IntArray, int]:
    """Fields and log times of a topic over all its segments, sorted by (stamp or log) time."""
    parts: list[dict[str, np.ndarray]] = []
    logs: list[np.ndarray] = []
    slow = 0
    for rt in raw:
        if rt.encoding and rt.encoding != "cdr":
            raise BagError(f"topic {rt.topic}: serialization {rt.encoding!r} is not CDR")
        for seg in rt.segments:
            try:
                cols, ns = wire.extract(d.codec, seg.buf, seg.starts, seg.sizes)
            except Exception as exc:
                raise BagError(f"topic {rt.topic}: cannot decode {d.msgtype}: {exc}") from exc
            parts.append(cols)
            logs.append(seg.log_ns)
            slow += ns
    fields = {k: np.concatenate([p[k] for p in parts]) if parts else np.zeros(0, dt)
              for k, dt in d.dtypes.items()}
    log_ns = np.concatenate(logs).astype(np.int64) if logs else np.zeros(0, np.int64)
    if d.stamped:
        key = fields["sec"] * _NS + fields["nanosec"]
    else:
        key = log_ns
    if len(key) > 1 and (np.diff(key) < 0).any():
        order = np.argsort(key, kind="stable")
        fields = {k: v[order] for k, v in fields.items()}
        log_ns = log_ns[order]
    return fields, log_ns, slow


def _stamp_ns(fields: dict[str, np.ndarray]) -> IntArray:
    sec = fields.pop("sec")
    nsec = fields.pop("nanosec")
    return (sec * _NS + nsec).astype(np.int64)


def _map_to_stamps(log_ns: IntArray, ref_log: IntArray, ref_stamp: IntArray) -> IntArray:
    """Stamp of the reference message nearest in log time to each log time."""
    if len(ref_log) == len(log_ns) and np.array_equal(ref_log, log_ns):
        return ref_stamp.copy()
    if np.array_equal(ref_log, ref_stamp):
        return log_ns.copy()
    order = np.argsort(ref_log, kind="stable")
    rl, rs = ref_log[order], ref_stamp[order]
    j = np.clip(np.searchsorted(rl, log_ns), 1, len(rl) - 1) if len(rl) > 1 else np.zeros(
        len(log_ns), np.int64)
    if len(rl) > 1:
        j = np.where(np.abs(rl[j - 1] - log_ns) <= np.abs(rl[j] - log_ns), j - 1, j)
    return rs[j]


def _pair_with_companion(log_ns: IntArray, comp_log: IntArray, comp_stamp: IntArray) -> IntArray:
    """Stamps for a header-less topic sent one for one after a stamped companion.

    With equal counts the k-th message is the k-th companion's.  With ``d`` more (or
    fewer) companions -- messages DDS lost on one of the two -- the k-th message is the
    j-th companion's for some j in [k, k + d] (or [k - d, k]): within that window the
    companion nearest in log time is taken, so no stamp is more than d messages off
    however stale the log times are (they stop while the companion is held back) and
    the topic still spans the run (a stale end must not cut the states short).
    """
    n, m = len(log_ns), len(comp_stamp)
    if n == m:
        return comp_stamp.copy()
    k = np.arange(n)
    # the latest companion logged by then (log times sorted as the stamps: jitter)
    nearest = np.searchsorted(np.maximum.accumulate(comp_log), log_ns, "right") - 1
    lo, hi = k - max(0, n - m), k + max(0, m - n)
    j = np.clip(np.clip(nearest, lo, hi), 0, m - 1)
    return comp_stamp[np.maximum.accumulate(j)]


def _on_base(t: FloatArray, src_t: FloatArray, values: np.ndarray, hold: bool) -> np.ndarray:
    """``values`` sampled at ``src_t`` put on the time base ``t``.

    Of several samples with one stamp the first counts: a state is answered by the
    first command stamped with it (the sim ignores later ones, e.g. the safe output
    the controller's state watchdog repeats with the last state's stamp).
    """
    if len(src_t) == len(t) and np.array_equal(src_t, t):
        return values
    if len(src_t) == 0:
        return np.full(len(t), np.nan)
    keep = np.concatenate([[True], np.diff(src_t) > 0])   # first of equal stamps
    src_t, values = src_t[keep], values[keep]
    if hold:
        i = np.clip(np.searchsorted(src_t, t, "right") - 1, 0, None)
        return values[i]
    return np.interp(t, src_t, values.astype(np.float64), left=np.nan, right=np.nan)


def load_run(bag: str | Path, required: Iterable[str] = REQUIRED,
             progress: Callable[[str], None] | None = None,
             namespace: str | None = None) -> Run:
    """Read a hopper bag into a :class:`Run` (see the module docstring).

    ``required``: relative topic names (conventions); ``namespace``: the hopper's
    (default: the only one in the bag, ``/`` for ``/odom``).  Raises
    BagNotFoundError, EmptyBagError, MissingTopicError, WrongTypeError or BagError;
    warns TruncatedBagWarning for a bag cut short.
    """
    required = tuple(required)
    raw = read_bag(bag, topics=_Ours())
    if raw.total_messages == 0:
        how = " (truncated: " + "; ".join(raw.notes) + ")" if not raw.complete else ""
        raise EmptyBagError(f"{raw.path}: the bag holds no messages{how}")
    ns, stored = _namespace(raw, namespace)
    _check_topics(raw, required, ns, stored)
    if progress:
        progress(f"read {raw.message_count} messages of {len(raw.topic_names)} topics")
    topics: dict[str, Topic] = {}
    for rel, d in TOPICS.items():
        name = stored.get(rel, cv.resolve(rel, ns))
        rts = [r for r in raw.by_topic(name) if r.msgtype == d.msgtype]
        if not rts:
            if raw.declared.get(name) and rel not in required:
                warnings.warn(f"{raw.path}: topic {name} has type "
                              f"{', '.join(sorted(raw.declared[name]))}, expected {d.msgtype}: "
                              "ignored", RuntimeWarning, stacklevel=2)
            continue
        fields, log_ns, slow = _extract(rts, d)
        stamp = _stamp_ns(fields) if d.stamped else None
        topics[rel] = Topic(name, d.msgtype, np.zeros(0), log_ns, stamp, fields, slow)
    for rel in required:
        if rel not in topics or len(topics[rel].log_ns) == 0:
            raise MissingTopicError(cv.resolve(rel, ns), list(raw.declared), "has no messages")

    odom = topics[cv.TOPIC_ODOM]
    assert odom.stamp_ns is not None
    origin = 0 if odom.stamp_ns.min() < 10**15 else int(odom.stamp_ns.min())  # wall-clock stamps
    loose: set[str] = set()   # times known only to within a few ticks: they do not cut the run
    for rel, tp in topics.items():
        ns = tp.stamp_ns
        if ns is None:
            # A header-less topic sent one for one after a stamped one (reliable, in
            # order): the k-th message is the k-th state's when the counts agree, and
            # within the count difference of it when DDS lost a few.  Its log time is
            # only the recorder's latest stamp of the other topic, stale when that
            # topic's samples were held back (a DDS repair at a run's end logged 48
            # /hopper/contact messages at one time).
            comp = topics.get(cv.COMPANION.get(rel, ""))
            if comp is not None and comp.stamp_ns is not None and len(comp.stamp_ns):
                ns = _pair_with_companion(tp.log_ns, comp.log_ns, comp.stamp_ns)
                if len(ns) != len(comp.stamp_ns):
                    loose.add(rel)
            else:
                ns = _map_to_stamps(tp.log_ns, odom.log_ns, odom.stamp_ns)
        tp.t = (ns - origin) / 1e9   # division: k ms -> exactly k / 1000
    run = _assemble(raw, topics, required, loose)
    if not raw.complete or (raw.metadata_count is not None
                            and raw.total_messages < raw.metadata_count):
        reasons = tuple(raw.notes) or ("fewer messages than metadata.yaml lists",)
        if not raw.has_metadata and raw.path.is_dir():
            reasons += ("no metadata.yaml",)
        run.recovery = Recovery(raw.total_messages, float(run.t[0]), float(run.t[-1]),
                                raw.bytes_read, raw.bytes_total, raw.metadata_count, reasons)
        warnings.warn(TruncatedBagWarning(f"{raw.path}: truncated bag ({'; '.join(reasons)}): "
                                          f"{run.recovery.describe()}"), stacklevel=2)
    return run


def _assemble(raw: RawBag, topics: dict[str, Topic], required: tuple[str, ...],
              loose: set[str]) -> Run:
    odom = topics[cv.TOPIC_ODOM]
    # keep the span the per-tick topics share (a killed recorder ends them unevenly); an
    # optional topic that covers much less (a controller started late) does not count
    # and is NaN (held: its first value) outside its own span; nor does a loosely timed
    # one (held at its ends)
    req = [(tp.t[0], tp.t[-1]) for n, tp in topics.items()
           if n in required and n not in loose and len(tp)]
    t_lo, t_hi = max(s[0] for s in req), min(s[1] for s in req)
    for n, tp in topics.items():
        if n in _PER_TICK and n not in required and n not in loose and len(tp):
            a, b = max(tp.t[0], t_lo), min(tp.t[-1], t_hi)
            if b - a >= 0.9 * (t_hi - t_lo):
                t_lo, t_hi = a, b
    t_all, first = np.unique(odom.t, return_index=True)
    sel = first[(t_all >= t_lo) & (t_all <= t_hi)]
    if not sel.size:
        raise EmptyBagError(f"{raw.path}: the per-tick topics share no time span")
    t = odom.t[sel]
    o = {k: v[sel] for k, v in odom.fields.items()}
    theta2 = 2.0 * np.arctan2(o["qy"], o["qw"])
    c, s = np.cos(theta2), np.sin(theta2)
    cols: dict[str, Any] = dict(
        t=t, x2=o["x2"], y2=o["z2"], theta2=theta2, dx2=c * o["vx"] + s * o["vz"],
        dy2=-s * o["vx"] + c * o["vz"], dtheta2=o["wy"])

    def put(topic: str, names: Mapping[str, str], hold: bool = False) -> bool:
        tp = topics.get(topic)
        if tp is None or not len(tp):
            return False
        for out, src in names.items():
            cols[out] = _on_base(t, tp.t, tp.fields[src], hold)
        return True

    try:
        sign = cv.HIP_EFFORT_SIGN_OF_FORMAT[wire.bag_format(raw.custom_data,
                                                            raw.written_by_rosbags)]
    except ValueError as exc:
        raise BagError(f"{raw.path}: {exc}") from exc
    put(cv.TOPIC_JOINT_STATES, {k: k for k in _JS})
    cols["tau"] = cols.pop("hip_effort") / sign    # the paper's tau (conventions.py)
    cols["theta1"] = theta2 + cols.pop("hip")
    cols["dtheta1"] = cols["dtheta2"] + cols.pop("dhip")
    put(cv.TOPIC_FOOT, {"x0": "x0", "y0": "y0"})
    put(cv.TOPIC_CONTACT, {"contact": "data"}, hold=True)
    put(cv.TOPIC_FOOT_WRENCH, {"Fx": "Fx", "Fy": "Fy"})
    if put(cv.TOPIC_COMMAND, {"cmd_tau": "cmd_hip_effort", "cmd_chi": "cmd_chi"}):
        cols["cmd_tau"] = cols["cmd_tau"] / sign
        put(cv.TOPIC_CONTROLLER_PHASE, {"phase": "data"}, hold=True)
    cols["contact"] = np.asarray(cols["contact"]).astype(np.uint8)
    if "phase" in cols:
        cols["phase"] = np.asarray(cols["phase"]).astype(np.uint8)
    setpoints = []
    for topic, kind in _SETPOINT_TOPICS.items():
        tp = topics.get(topic)
        if tp is not None:
            setpoints += [(float(a), kind, float(b)) for a, b in zip(tp.t, tp["value"])]
    setpoints.sort(key=lambda s: s[0])
    return Run(path=raw.path, storage=raw.storage, setpoints=setpoints,
               topics=topics, message_count=raw.total_messages, **cols)
