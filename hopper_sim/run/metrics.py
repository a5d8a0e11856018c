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


def hops(t, contact, hip_y, foot_y, dx2, theta2) -> list[Hop]:
    """Every complete hop (touchdown, lift-off, next touchdown) in the arrays."""
    td, lo = contact_edges(t, contact)
    out = []
    for i0 in td:
        los = lo[lo > i0]
        if not len(los):
            break
        i1 = los[0]
        nxt = td[td > i1]
        if not len(nxt):
            break
        i2 = nxt[0]
        out.append(Hop(
            t_touchdown=float(t[i0]), t_liftoff=float(t[i1]), t_next_touchdown=float(t[i2]),
            stance_time=float(t[i1] - t[i0]), flight_time=float(t[i2] - t[i1]),
            apex_hip=float(np.max(hip_y[i1:i2])), apex_foot=float(np.max(foot_y[i1:i2])),
            touchdown_speed=float(dx2[i0]), mean_speed=float(np.mean(dx2[i0:i2])),
            theta2_mean=float(np.mean(theta2[i0:i2])),
            theta2_maxabs=float(np.max(np.abs(theta2[i0:i2])))))
    return out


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


def format_report(hop_list: list[Hop], plats: list[Plateau], max_hops: int = 12) -> str:
    """A plain-text table for the terminal."""
    lines = [f"{len(hop_list)} hops"]
    if hop_list:
        st = np.array([h.stance_fraction for h in hop_list[1:] or hop_list])
        lines.append(f"stance fraction of stride: mean {st.mean():.3f} "
                     f"(min {st.min():.3f}, max {st.max():.3f})")
        lines.append(" hop    t_TD  stance  flight  apex_hip  apex_foot  v_TD   v_mean  "
                     "theta2_mean  |theta2|max")
        step = max(1, len(hop_list) // max_hops)
        for i, h in list(enumerate(hop_list))[::step]:
            lines.append(f"{i:4d} {h.t_touchdown:7.3f} {h.stance_time:6.3f} "
                         f"{h.flight_time:7.3f} {h.apex_hip:9.3f} {h.apex_foot:10.3f} "
                         f"{h.touchdown_speed:+6.3f} {h.mean_speed:+7.3f} "
                         f"{h.theta2_mean:+11.3f} {h.theta2_maxabs:11.3f}")
    if plats:
        lines.append("plateau  kind    setpoint  t_start  t_end  steady_hops  mean_err  "
                     "rms_err  |theta2|max")
        for i, p in enumerate(plats):
            lines.append(f"{i:7d}  {p.kind:6s} {p.setpoint:9.3f} {p.t_start:8.2f} "
                         f"{p.t_end:6.2f} {p.steady_hops:12d} {p.mean_error:+9.4f} "
                         f"{p.rms_error:8.4f} {p.theta2_maxabs:11.3f}")
    return "\n".join(lines)
