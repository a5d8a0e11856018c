"""The sim node's loop logic, apart from the node: commands in, pacing, holds (no rclpy).

* :class:`CommandGate` decides what becomes of a /hopper/command: a stamp names
  the state it answers (0: unstamped, ``ros2 topic pub``: apply now); one
  stamped ahead of the newest published state answers nothing and is refused;
  a repeat or an overtaken one is ignored (the controller's watchdog repeats
  the last stamp); values beyond the actuator's limits are clamped to them
  (the stroke's end stops, the hip motor's tau_max) and counted.
* :class:`Pacer` paces realtime: state k is due at ``t0 + k dt`` of the wall
  clock; late states catch up in bursts of at most ``BURST`` per call; after a
  pause the clock restarts where the states are.
* :class:`Hold` is ``~/pause`` and ``hold_at``: a hold stops the first state
  due at ``hold_at`` (:func:`hopper_sim.run.schedule.is_due`) from being
  published until ``hold_at`` moves on or ``~/pause(false)`` releases it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from hopper_sim.model.params import ActuatorParams
from hopper_sim.run.schedule import is_due


class Verdict(NamedTuple):
    """What the sim does with one command (a tuple: one is made per command, on
    lockstep's critical path)."""

    apply: bool                 #: take (tau, chi) as the current command
    tau: float = 0.0
    chi: float = 0.0
    ns: int = -1                #: the stamp it answers
    fault: str | None = None    #: fault key to count (refused or clamped)
    detail: str = ""


class CommandGate:
    def __init__(self, actuator: ActuatorParams) -> None:
        self.actuator = actuator
        self.applied_ns = -1    #: stamp of the command in use

    def offer(self, ns: int, tau: float, chi: float, newest_ns: int, lockstep: bool) -> Verdict:
        if not (math.isfinite(tau) and math.isfinite(chi)):
            return Verdict(False, fault="command non-finite", detail=f"tau = {tau}, chi = {chi}")
        if ns == 0 and not lockstep:
            ns = self.applied_ns          # unstamped: apply now
        elif ns > newest_ns or ns < 0:
            return Verdict(False, fault="command stamped ahead",
                           detail=f"stamp {ns / 1e9:.6f} s answers no published state (a "
                                  "restarted sim, or another publisher)")
        elif ns <= self.applied_ns:
            return Verdict(False)         # a repeat (the controller's watchdog), or overtaken
        a = self.actuator
        fault = detail = None
        if not a.chi_min <= chi <= a.chi_max:
            fault, detail = "command clamped", f"chi = {chi} m outside the stroke " \
                                               f"[{a.chi_min}, {a.chi_max}] m"
            chi = min(max(chi, a.chi_min), a.chi_max)
        if abs(tau) > a.tau_max:
            fault, detail = "command clamped", f"tau = {tau} N m beyond the hip motor's " \
                                               f"{a.tau_max} N m"
            tau = math.copysign(a.tau_max, tau)
        self.applied_ns = ns
        return Verdict(True, tau, chi, ns, fault, detail or "")


class Pacer:
    """Realtime pacing of states on the wall clock (monotonic seconds)."""

    BURST = 20      #: most states published in one call when late
    EARLY = 0.2     #: a state may go out this fraction of a tick early

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.t0 = 0.0

    def restart(self, now: float, k: int) -> None:
        """State k is due now (start, or the end of a pause)."""
        self.t0 = now - k * self.dt

    def due(self, now: float) -> int:
        """How many states are due by ``now``."""
        return int((now - self.t0) / self.dt + self.EARLY) + 1

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.dt

    def lateness(self, now: float, k: int) -> float:
        """How late state k went out [s]."""
        return max(0.0, now - self.deadline(k))


class Hold:
    """``~/pause`` and ``hold_at``."""

    def __init__(self, paused: bool, hold_at: float, dt: float) -> None:
        self.paused, self.hold_at, self.dt = paused, hold_at, dt

    def holds(self, t: float) -> bool:
        """Is the state at sim time ``t`` held back?"""
        return self.paused or (self.hold_at > 0 and is_due(t, self.hold_at, self.dt))

    def release(self, t: float) -> None:
        """``~/pause(false)``: run on, past a ``hold_at`` that holds ``t`` too."""
        self.paused = False
        if self.hold_at > 0 and is_due(t, self.hold_at, self.dt):
            self.hold_at = 0.0
