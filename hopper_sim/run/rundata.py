"""One run of the hopper: per-tick arrays (paper names), setpoints, events, derived quantities.

The headless runner returns a :class:`Run` (``runner.run``), the bag writer takes
one (``bag.write_recording``) and the bag loader gives one back
(``analysis.load.load_run``), so a run and its bag read the same way:

    run.t, run.y2, run.theta2, ...        # per tick, paper names (Raibert & Brown 1984)
    run.hip_y, run.leg_cg(model), ...     # derived (formulas: hopper_sim.model.kinematics)
    run.events.times("touchdown")         # TOUCHDOWN, BOTTOM, LIFT-OFF, TOP [s]
    run.hops()                            # hopper_sim.run.metrics.hops

What a bag does not carry is None in a loaded run: the foot velocity (dx0, dy0;
:meth:`Run.foot_velocity` derives it from the body velocity and the joint rates),
the foot force (Fx, Fy) of a bag without /hopper/foot/wrench, the controller
arrays of a bag without controller topics.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hopper_control.params import ControllerParams
from hopper_sim.model import kinematics as kin
from hopper_sim.model.params import ModelParams
from hopper_sim.run import metrics

if TYPE_CHECKING:
    from hopper_sim.run.scenario import Scenario

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UInt8Array = npt.NDArray[np.uint8]

__all__ = ["CHUNK_TICKS", "CONTROLLER_FIELDS", "TICK_FIELDS", "Events", "Recovery", "Run", "Topic",
           "find_events"]

#: the controller's per-tick arrays: all present or all None
CONTROLLER_FIELDS = ("cmd_tau", "cmd_chi", "phase")
#: ticks per chunk of a streamed run (runner.stream) and of the bag writer: 10 s at 1 kHz,
#: ~4 MB of arrays, so memory does not grow with the duration
CHUNK_TICKS = 10_000


# ------------------------------------------------------------------------ events
@dataclass(frozen=True)
class Events:
    """The paper's four events as sample indices into ``t`` (first sample of the new phase).

    TOUCHDOWN / LIFT-OFF: the contact signal switches to stance / flight.  BOTTOM: in
    stance, the first sample where the body's vertical velocity y2' turns from < 0
    to >= 0; TOP: in flight, the first where it turns from > 0 to <= 0 (one each
    per stance / flight at most).
    """

    t: FloatArray
    touchdown: IntArray
    bottom: IntArray
    liftoff: IntArray
    top: IntArray

    NAMES = ("touchdown", "bottom", "liftoff", "top")
    LABELS = {"touchdown": "TOUCHDOWN", "bottom": "BOTTOM", "liftoff": "LIFT-OFF", "top": "TOP"}

    def times(self, name: str) -> FloatArray:
        return self.t[getattr(self, name)]

    def sequence(self) -> list[tuple[float, str]]:
        """All events as (time, name), in time order."""
        out = [(float(self.t[i]), n) for n in self.NAMES for i in getattr(self, n)]
        return sorted(out)

    def counts(self) -> dict[str, int]:
        return {n: int(len(getattr(self, n))) for n in self.NAMES}


def _first_per_run(cand: IntArray, run_id: IntArray) -> IntArray:
    if not cand.size:
        return cand
    _, first = np.unique(run_id[cand], return_index=True)
    return cand[first]


def find_events(t: FloatArray, contact: np.ndarray, dy2: FloatArray) -> Events:
    """TOUCHDOWN, BOTTOM, LIFT-OFF, TOP from the contact signal and y2' (see :class:`Events`)."""
    c = np.asarray(contact).astype(np.int8)
    td, lo = metrics.contact_edges(t, c)
    run_id = np.concatenate([[0], np.cumsum(np.diff(c) != 0)])
    same = np.concatenate([[False], np.diff(c) == 0])      # i and i-1 in the same phase
    v = np.asarray(dy2)
    up = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0)) + 1
    down = np.flatnonzero((v[:-1] > 0) & (v[1:] <= 0)) + 1
    bottom = _first_per_run(up[(c[up] == 1) & same[up]], run_id)
    top = _first_per_run(down[(c[down] == 0) & same[down]], run_id)
    as_i = lambda a: np.asarray(a, dtype=np.int64)
    return Events(np.asarray(t), as_i(td), as_i(bottom), as_i(lo), as_i(top))


# ------------------------------------------------------------------ provenance
@dataclass
class Topic:
    """One topic of a bag as recorded: its own times and named fields (paper names)."""

    name: str
    msgtype: str
    t: FloatArray                 #: sim time [s]
    log_ns: IntArray              #: log (receive) time [ns]
    stamp_ns: IntArray | None     #: header stamp [ns], None for unstamped types
    fields: dict[str, np.ndarray]
    slow: int = 0                 #: messages that needed the typestore (odd layout)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.fields[key]

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class Recovery:
    """What a truncated bag gave back."""

    messages: int
    t_first: float
    t_last: float
    bytes_read: int
    bytes_total: int
    expected_messages: int | None
    reasons: tuple[str, ...]

    def describe(self) -> str:
        pct = 100.0 * self.bytes_read / self.bytes_total if self.bytes_total else 0.0
        of = f" of {self.expected_messages} in metadata.yaml" if self.expected_messages else ""
        return (f"recovered {self.messages} messages{of}, {self.t_last - self.t_first:.3f} s of "
                f"sim time (t = {self.t_first:.3f} .. {self.t_last:.3f} s), from "
                f"{self.bytes_read} of {self.bytes_total} bytes ({pct:.1f} %)")


# --------------------------------------------------------------------------- run
@dataclass(eq=False)
class Run:
    """One run: per-tick (1 kHz) arrays of length N, setpoints and where it came from.

    Paper naming (Raibert & Brown 1984, Fig. 1); the paper's y is ROS z.  ``t`` is sim
    time [s] (every message stamp of its bag).  ``tau`` is the hip torque applied,
    ``cmd_tau`` / ``cmd_chi`` the controller's command answering the sample (stamped
    with it).  ``setpoints`` are sparse ``(t, kind, value)`` events, kind in
    ``bag.SETPOINT_TOPICS``.  Derived quantities are properties when they need only
    the arrays, methods taking the ModelParams when they need lengths or masses.
    """

    t: FloatArray             #: sim time [s]
    x0: FloatArray            #: foot [m]
    y0: FloatArray            #: (< 0: in the ground spring)
    theta1: FloatArray        #: leg angle from vertical [rad]
    theta2: FloatArray        #: body angle from vertical [rad]
    w: FloatArray             #: foot-to-hip distance [m]
    dtheta1: FloatArray
    dtheta2: FloatArray
    dw: FloatArray
    chi: FloatArray           #: leg actuator length [m]
    dchi: FloatArray
    x2: FloatArray            #: body CG, world frame [m]
    y2: FloatArray
    dx2: FloatArray           #: body CG velocity, world frame [m/s]
    dy2: FloatArray
    tau: FloatArray           #: hip torque applied [N m]
    F_K: FloatArray           #: leg axial force [N]
    contact: UInt8Array       #: 0 flight / 1 stance (conventions.Contact)
    dx0: FloatArray | None = None   #: foot velocity [m/s] (the simulator's; not in a bag)
    dy0: FloatArray | None = None
    Fx: FloatArray | None = None    #: ground reaction on the foot [N]
    Fy: FloatArray | None = None
    cmd_tau: FloatArray | None = None
    cmd_chi: FloatArray | None = None
    phase: UInt8Array | None = None  #: conventions.ControllerPhase
    setpoints: list[tuple[float, str, float]] = field(default_factory=list)
    # --- where it came from: a bag ...
    path: Path | None = None
    storage: str | None = None
    topics: dict[str, Topic] = field(default_factory=dict)   #: each topic as recorded
    recovery: Recovery | None = None                          #: set for a truncated bag
    message_count: int = 0
    # ... or the headless runner
    scenario: Scenario | None = None
    wall_s: float = 0.0                                        #: integration wall time [s]
    sim_events: list[tuple[float, str]] = field(default_factory=list)  #: simulator's (t, kind)

    # ------------------------------------------------------------------ basics
    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    @property
    def name(self) -> str:
        """A label: the bag's name, else the scenario's."""
        if self.path is not None:
            return self.path.name
        return self.scenario.name if self.scenario is not None else "run"

    @property
    def has_controller(self) -> bool:
        """Whether controller arrays are present (the writer checks all-or-none)."""
        return any(getattr(self, name) is not None for name in CONTROLLER_FIELDS)

    @property
    def truncated(self) -> bool:
        return self.recovery is not None

    def window(self, t0: float | None = None, t1: float | None = None) -> slice:
        """Sample slice with t0 <= t <= t1."""
        a = 0 if t0 is None else int(np.searchsorted(self.t, t0, "left"))
        b = self.n if t1 is None else int(np.searchsorted(self.t, t1, "right"))
        return slice(a, b)

    def ticks(self, sl: slice) -> Run:
        """The per-tick arrays in ``sl``, without setpoints or provenance (e.g. a chunk)."""
        arrays = {name: getattr(self, name) for name in TICK_FIELDS}
        return Run(**{k: None if v is None else np.asarray(v)[sl] for k, v in arrays.items()})

    def setpoint_series(self, kind: str, t: FloatArray | None = None) -> FloatArray | None:
        """The ``kind`` setpoint held between its events, sampled at ``t`` (default: run.t)."""
        sps = sorted((ts, v) for ts, k, v in self.setpoints if k == kind)
        if not sps:
            return None
        t = self.t if t is None else t
        ts = np.array([s[0] for s in sps])
        vs = np.array([s[1] for s in sps])
        i = np.searchsorted(ts, t + 1e-12, "right") - 1
        return np.where(i >= 0, vs[np.clip(i, 0, None)], np.nan)

    # ------------------------------------------------------- derived quantities
    @property
    def events(self) -> Events:
        """TOUCHDOWN, BOTTOM, LIFT-OFF, TOP (:func:`find_events`)."""
        return find_events(self.t, self.contact, self.dy2)

    @property
    def hip_x(self) -> FloatArray:
        """Hip position, horizontal [m]."""
        return kin.hip(self.x0, self.y0, self.theta1, self.w)[0]

    @property
    def hip_y(self) -> FloatArray:
        """Hip elevation [m] (top curve of Figs. 2 and 5)."""
        return kin.hip_height(self.y0, self.theta1, self.w)

    @property
    def body_cg(self) -> tuple[FloatArray, FloatArray]:
        """Body CG (x2, y2) [m], as recorded."""
        return self.x2, self.y2

    @property
    def speed(self) -> FloatArray:
        """Forward speed of the body CG, x2' [m/s]."""
        return self.dx2

    def leg_cg(self, m: ModelParams) -> tuple[FloatArray, FloatArray]:
        """Leg CG (x1, y1) [m]."""
        return kin.leg_cg(self.x0, self.y0, self.theta1, m)

    def system_cg(self, m: ModelParams) -> tuple[FloatArray, FloatArray]:
        """CG of leg and body together [m]."""
        return kin.system_cg(*self.leg_cg(m), self.x2, self.y2, m)

    def foot_velocity(self, m: ModelParams | None = None,
                      idx: npt.ArrayLike | slice | None = None) -> tuple[FloatArray, FloatArray]:
        """(x0', y0') [m/s]: the simulator's when recorded, else derived from the body
        velocity and the joint rates (needs the model's r2).

        ``idx`` (indices or a slice) limits the result to those samples.
        """
        k = slice(None) if idx is None else idx
        if self.dx0 is not None and self.dy0 is not None:
            return self.dx0[k], self.dy0[k]
        if m is None:
            raise ValueError("this run has no recorded foot velocity (a bag carries none): "
                             "pass the ModelParams to derive it")
        return kin.foot_velocity(self.dx2[k], self.dy2[k], self.theta1[k], self.theta2[k],
                                 self.w[k], self.dtheta1[k], self.dtheta2[k], self.dw[k], m)

    def leg_cg_velocity(self, m: ModelParams, idx: npt.ArrayLike | slice | None = None
                        ) -> tuple[FloatArray, FloatArray]:
        """(x1', y1') [m/s] (from :meth:`foot_velocity`)."""
        k = slice(None) if idx is None else idx
        dx0, dy0 = self.foot_velocity(m, k)
        return kin.leg_cg_velocity(dx0, dy0, self.theta1[k], self.dtheta1[k], m)

    def hops(self) -> list[metrics.Hop]:
        """Complete hops (hopper_sim.run.metrics.hops)."""
        return metrics.hops(self.t, self.contact, self.hip_y, self.y0, self.dx2, self.theta2)

    def fall(self, control: ControllerParams | None = None) -> metrics.Fall | None:
        """The first sample past the controller's fall limits (metrics.find_fall), or None;
        limits from ``control``, else the run's scenario, else the defaults."""
        if control is None:
            control = self.scenario.control if self.scenario is not None else ControllerParams()
        return metrics.find_fall(self.t, self.theta2, self.hip_y,
                                 control.fall_theta2, control.fall_hip)

    def summary(self) -> str:
        c = self.events.counts()
        sp = ", ".join(f"{k}={v:g}@{t:g}s" for t, k, v in self.setpoints)
        source = (f"{self.path}: {self.storage}, {self.message_count} messages"
                  if self.path is not None else f"{self.name}: headless")
        text = (f"{source}, {self.n} ticks, t = {self.t[0]:.3f} .. {self.t[-1]:.3f} s; "
                "events: " + ", ".join(f"{v} {k}" for k, v in c.items())
                + (f"; setpoints: {sp}" if sp else ""))
        if self.recovery:
            text += f"; TRUNCATED: {self.recovery.describe()}"
        return text


_FIELD_NAMES = [f.name for f in fields(Run)]
#: every per-tick array of a Run: the fields before ``setpoints``, in declaration order
TICK_FIELDS = tuple(_FIELD_NAMES[:_FIELD_NAMES.index("setpoints")])
assert set(CONTROLLER_FIELDS) <= set(TICK_FIELDS)
