"""Per-hop and per-plateau metrics from sampled arrays (headless runs and bags alike).

Hops are found from the contact signal alone, as they would be from a bag:
a hop is a stance (touchdown -> lift-off) followed by its flight (lift-off ->
next touchdown).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Hop:
    t_touchdown: float
    t_liftoff: float
    t_next_touchdown: float
    stance_time: float       #: s
    flight_time: float       #: s
    apex_hip: float          #: max hip height in the flight [m]
    apex_foot: float         #: max foot height in the flight [m]
    touchdown_speed: float   #: body x2' at touchdown [m/s]
    mean_speed: float        #: mean body x2' over the whole stride [m/s]
    theta2_mean: float       #: mean body angle over the stride [rad]
    theta2_maxabs: float     #: max |body angle| over the stride [rad]

    @property
    def stance_fraction(self) -> float:
        return self.stance_time / (self.stance_time + self.flight_time)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["stance_fraction"] = self.stance_fraction
        return d


@dataclass(frozen=True)
class Plateau:
    t_start: float
    t_end: float
    kind: str
    setpoint: float
    mean_error: float        #: mean (value - setpoint) over the steady hops [unit of kind]
    rms_error: float
    theta2_maxabs: float     #: max |theta2| over the plateau [rad]
    steady_hops: int


@dataclass(frozen=True)
class Fall:
    """The first sample past a fall limit: the controller's own rule
    (``HopperController._fallen``, limits ``control.fall_theta2`` / ``control.fall_hip``)
    applied to the recorded state, so an open-loop run or a bag can say it too."""
    t: float                 #: time of the first fallen sample [s]
    cause: str               #: which limit: "theta2" (body past fall_theta2) or "hip" (hip below fall_hip)
    index: int               #: sample index of the fall
    theta2: float            #: body angle at the fall [rad]
    hip_y: float             #: hip height at the fall [m]
    last_good_t: float       #: time of the last sample inside both limits [s] (nan if none)

    def describe(self) -> str:
        what = (f"|theta2| {abs(self.theta2):.3f} rad" if self.cause == "theta2"
                else f"hip at {self.hip_y:.3f} m")
        return f"fell at t = {self.t:.3f} s ({what}; last good state at t = {self.last_good_t:.3f} s)"


def find_fall(t: np.ndarray, theta2: np.ndarray, hip_y: np.ndarray,
              fall_theta2: float, fall_hip: float) -> Fall | None:
    """The first sample where ``not (|theta2| <= fall_theta2 and hip >= fall_hip)``
    (a non-finite value counts as a fall, as in the controller), or None."""
    th, hip = np.asarray(theta2, float), np.asarray(hip_y, float)
    with np.errstate(invalid="ignore"):
        bad = ~((np.abs(th) <= fall_theta2) & (hip >= fall_hip))
    idx = np.flatnonzero(bad)
    if not len(idx):
        return None
    i = int(idx[0])
    cause = "theta2" if not abs(th[i]) <= fall_theta2 else "hip"
    return Fall(t=float(t[i]), cause=cause, index=i, theta2=float(th[i]), hip_y=float(hip[i]),
                last_good_t=float(t[i - 1]) if i > 0 else float("nan"))


def contact_edges(t: np.ndarray, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices of touchdowns (0 -> 1) and lift-offs (1 -> 0)."""
    c = np.asarray(contact).astype(np.int8)
    d = np.diff(c)
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


def hops_until(hop_list: list[Hop], t_stop: float) -> list[Hop]:
    """The hops over by ``t_stop`` (their next touchdown at or before it): a run's gait
    up to its fall.  What a fallen body does after (a passive hip, tumbling) is not a
    hop of the gait, and too chaotic to compare between two runs."""
    return [h for h in hop_list if h.t_next_touchdown <= t_stop]


def hops(t, contact, hip_y, foot_y, dx2, theta2) -> list[Hop]:
    """Every complete hop (touchdown, lift-off, next touchdown) in the arrays."""
    counter = HopCounter()
    counter.feed(t, contact, hip_y, foot_y, dx2, theta2)
    return counter.hops


class HopCounter:
    """:func:`hops` fed chunk by chunk (a streamed run): the same hops, bit for bit, in
    memory bounded by the longest hop, not the run (per open hop: its extrema, its samples
    of x2' and theta2, so that the means are numpy's pairwise sums of the whole hop as
    in a whole run, and as the batch engine reproduces them).

    A hop is touchdown i0 -> lift-off i1 -> next touchdown i2 (the first such edges in
    turn); its stance and flight come as runs of equal contact, reduced per run.
    """

    def __init__(self) -> None:
        self.hops: list[Hop] = []
        self._last_contact: int | None = None
        self._open: dict | None = None      # the hop from its touchdown on

    def feed(self, t, contact, hip_y, foot_y, dx2, theta2) -> list[Hop]:
        """Take the next samples; returns the hops they completed."""
        c = np.asarray(contact).astype(np.int8)
        if not len(c):
            return []
        t, hip_y, foot_y = np.asarray(t, float), np.asarray(hip_y, float), np.asarray(foot_y, float)
        dx2, theta2 = np.asarray(dx2, float), np.asarray(theta2, float)
        edges = np.flatnonzero(np.diff(c)) + 1
        first_is_edge = self._last_contact is not None and c[0] != self._last_contact
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([starts[1:], [len(c)]])
        seg = dict(max_hip=np.maximum.reduceat(hip_y, starts),
                   max_foot=np.maximum.reduceat(foot_y, starts))
        done = len(self.hops)
        h = self._open
        for k, s in enumerate(starts.tolist()):
            if k > 0 or first_is_edge:
                if c[s] == 1:                       # TOUCHDOWN: closes a hop, opens the next
                    if h is not None and h["t_lo"] is not None:
                        self._close(h, float(t[s]))
                    h = dict(t_td=float(t[s]), v_td=float(dx2[s]), t_lo=None, dx2=[], th2=[],
                             max_hip=-np.inf, max_foot=-np.inf)
                elif h is not None:                 # LIFT-OFF
                    h["t_lo"] = float(t[s])
            if h is None:
                continue                            # before the first touchdown
            h["dx2"].append(dx2[s:ends[k]].copy())
            h["th2"].append(theta2[s:ends[k]].copy())
            if h["t_lo"] is not None:               # the flight: apex heights
                h["max_hip"] = float(np.maximum(h["max_hip"], seg["max_hip"][k]))
                h["max_foot"] = float(np.maximum(h["max_foot"], seg["max_foot"][k]))
        self._open = h
        self._last_contact = int(c[-1])
        return self.hops[done:]

    def _close(self, h: dict, t_next: float) -> None:
        dx2, th2 = np.concatenate(h["dx2"]), np.concatenate(h["th2"])
        self.hops.append(Hop(
            t_touchdown=h["t_td"], t_liftoff=h["t_lo"], t_next_touchdown=t_next,
            stance_time=h["t_lo"] - h["t_td"], flight_time=t_next - h["t_lo"],
            apex_hip=h["max_hip"], apex_foot=h["max_foot"], touchdown_speed=h["v_td"],
            mean_speed=float(np.mean(dx2)), theta2_mean=float(np.mean(th2)),
            theta2_maxabs=float(np.max(np.abs(th2)))))


def plateaus(hop_list: list[Hop], setpoints: list[tuple[float, str, float]], t_end: float,
             kind: str, settle_fraction: float = 0.5) -> list[Plateau]:
    """Per setpoint plateau of ``kind`` ('speed' or 'height'): errors over steady hops.

    "Steady" = hops starting in the last ``settle_fraction`` of the plateau (we
    call a plateau settled after its first half).  Height errors use the foot apex.
    """
    sps = sorted((t, v) for t, k, v in setpoints if k == kind)
    out = []
    for j, (t0, value) in enumerate(sps):
        t1 = sps[j + 1][0] if j + 1 < len(sps) else t_end
        if t1 <= t0:
            continue
        ts = t0 + (1.0 - settle_fraction) * (t1 - t0)
        sel = [h for h in hop_list if h.t_touchdown >= ts and h.t_next_touchdown <= t1]
        allp = [h for h in hop_list if h.t_touchdown >= t0 and h.t_next_touchdown <= t1]
        vals = np.array([h.mean_speed if kind == "speed" else h.apex_foot for h in sel])
        err = vals - value if len(vals) else np.array([np.nan])
        out.append(Plateau(t0, t1, kind, value, float(np.mean(err)),
                           float(np.sqrt(np.mean(err ** 2))),
                           float(max((h.theta2_maxabs for h in allp), default=np.nan)),
                           len(sel)))
    return out
