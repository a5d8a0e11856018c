"""Safety core: setpoint validation, burst-limited reporting, watchdog, e-stop, safe output.

Plain Python, no ROS: the controller and sim nodes host these objects and turn
their counters into ``/diagnostics``.  Every bad input is either clamped to a
documented limit or rejected, never passed on as a non-finite number.

Limits (``SetpointLimits``): speed |x2'_d| <= 2.5 m/s (Fig. 12 reaches 2.2 m/s,
the fastest run the paper shows; beyond it the model stubs its toe), height
0 <= H <= 1.0 m at the foot (Fig. 5's highest hop is 0.98 m), position within
+-1000 m of the origin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from hopper_control.sensing import Sensed
from hopper_sim.model.params import ParameterError, ParamGroup, param

OK, CLAMPED, REJECTED = "ok", "clamped", "rejected"


@dataclass(frozen=True)
class SetpointLimits(ParamGroup):
    """Documented limits of the commanded quantities."""

    PREFIX = "limits"
    speed_max: float = param(2.5, "m/s", "largest |desired speed| accepted (clamped beyond)",
                             lo=0.0, lo_open=True, hi=10.0)
    height_min: float = param(0.0, "m", "lowest desired foot height (0: stop hopping)",
                              lo=0.0, hi=1.0)
    height_max: float = param(1.0, "m", "highest desired foot height (clamped beyond)",
                              lo=0.0, lo_open=True, hi=3.0)
    position_max: float = param(1000.0, "m", "largest |desired position| (rejected beyond)",
                                lo=0.0, lo_open=True, hi=1.0e6)
    absurd_factor: float = param(100.0, "-", "a value beyond factor x limit is rejected, "
                                 "not clamped (a unit or sign slip, not a request)", lo=1.0,
                                 hi=1.0e6)


@dataclass(frozen=True)
class SafetyParams(ParamGroup):
    """Watchdogs, the safe output and fault reporting (shared by sim and controller)."""

    PREFIX = "safety"
    state_timeout: float = param(0.005, "s", "controller: no state for this long (wall clock) "
                                 "-> safe output; 0: off (lockstep, where the sim waits)",
                                 lo=0.0, hi=10.0)
    command_timeout: float = param(0.010, "s", "sim, realtime: no command for this long (wall "
                                   "clock) -> the sim's own safe command; 0: off", lo=0.0,
                                   hi=10.0)
    safe_repeat: float = param(0.010, "s", "controller: while states are missing, republish "
                               "the safe output this often", lo=0.001, hi=1.0)
    Kp_safe: float = param(1800.0, "N m/rad", "safe output in stance: the servo that rights "
                           "the body", lo=0.0, hi=1.0e5)
    Kv_safe: float = param(200.0, "N m s/rad", "safe output in stance: the servo's damping",
                           lo=0.0, hi=1.0e4)
    Kp_safe_flight: float = param(200.0, "N m/rad", "safe output in flight: the spring holding "
                                  "the leg in line with the body (soft: it must stay stable "
                                  "with the e-stop's answers tens of ms late)", lo=0.0, hi=1.0e5)
    Kv_safe_flight: float = param(30.0, "N m s/rad", "safe output in flight: the hold's damping",
                                  lo=0.0, hi=1.0e4)
    upright_max: float = param(1.2, "rad", "safe output: past this |theta1| or |theta2| "
                               "(modulo a turn) the hopper has fallen and the hip is passive "
                               "(no torque); the e-stop keeps it so until reset",
                               lo=0.0, hi=math.pi)
    diag_period: float = param(1.0, "s", "/diagnostics period (and one at once on every "
                               "level change)", lo=0.01, hi=60.0)
    log_quiet: float = param(1.0, "s", "faults closer together than this are one burst: "
                             "logged once, all counted", lo=0.0, hi=3600.0)

    def check(self) -> None:
        # a watchdog of less than a tick trips on every tick: off, or at least 1 ms
        for name in ("state_timeout", "command_timeout"):
            value = getattr(self, name)
            if value != 0.0 and value < 0.001:
                raise ParameterError(f"safety.{name} = {value} s: must be 0 (off) or >= 0.001 s")


@dataclass(frozen=True)
class Verdict:
    value: float | None     #: the value to use, or None if rejected
    action: str             #: OK, CLAMPED or REJECTED
    reason: str = ""


def validate_setpoint(kind: str, value: object, limits: SetpointLimits,
                      frame_id: str | None = None, expected_frame: str | None = None) -> Verdict:
    """Check one setpoint (``kind`` in speed, height, position)."""
    if expected_frame is not None and frame_id not in ("", expected_frame):
        return Verdict(None, REJECTED, f"{kind}: frame_id {frame_id!r}, expected "
                                       f"{expected_frame!r} (or empty)")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return Verdict(None, REJECTED, f"{kind}: not a number ({value!r})")
    v = float(value)
    if not math.isfinite(v):
        return Verdict(None, REJECTED, f"{kind}: non-finite value {v}")
    if kind == "speed":
        lo, hi = -limits.speed_max, limits.speed_max
    elif kind == "height":
        lo, hi = limits.height_min, limits.height_max
    elif kind == "position":
        lo, hi = -limits.position_max, limits.position_max
        if not lo <= v <= hi:
            return Verdict(None, REJECTED, f"position {v} m outside +-{hi} m")
    else:
        raise ValueError(f"unknown setpoint kind {kind!r}")
    span = max(abs(lo), abs(hi))
    if abs(v) > limits.absurd_factor * span:
        return Verdict(None, REJECTED, f"{kind}: absurd magnitude {v}")
    if v < lo or v > hi:
        c = min(max(v, lo), hi)
        return Verdict(c, CLAMPED, f"{kind}: {v} clamped to {c} (limits [{lo}, {hi}])")
    return Verdict(v, OK)


@dataclass
class FaultLog:
    """Counts faults by reason and says when to log: once per burst, not per message.

    A burst is a run of faults with gaps shorter than ``quiet`` seconds; the first
    fault of a burst is logged, the rest only counted (the count is reported with
    the next burst's first line and on /diagnostics).
    """

    quiet: float = 1.0
    counts: dict[str, int] = field(default_factory=dict)
    total: int = 0
    _last: float = -math.inf
    _suppressed: int = 0

    def record(self, key: str, now: float) -> str | None:
        """Count a fault; returns the line to log, or None inside a burst."""
        self.counts[key] = self.counts.get(key, 0) + 1
        self.total += 1
        new_burst = now - self._last > self.quiet
        self._last = now
        if not new_burst:
            self._suppressed += 1
            return None
        note = f" ({self._suppressed} more in the previous burst)" if self._suppressed else ""
        self._suppressed = 0
        return key + note


class Watchdog:
    """Trips once nothing arrived for longer than ``timeout`` (of the caller's clock).

    ``timeout`` 0 is off.  Never fed: no verdict (the caller decides what silence
    before the first input means).  ``since`` is when the current trip began and
    ``trips`` counts them; the nodes' state and command watchdogs are this class.
    """

    def __init__(self, timeout: float):
        if not timeout >= 0:
            raise ValueError("watchdog timeout must be >= 0 (0: off)")
        self.timeout = timeout
        self.last: float | None = None
        self.since: float | None = None
        self.trips = 0

    @property
    def tripped(self) -> bool:
        return self.since is not None

    def feed(self, now: float) -> bool:
        """Something arrived; True if that ends a trip."""
        self.last = now
        ended = self.since is not None
        self.since = None
        return ended

    @property
    def silence(self) -> float | None:
        """How long nothing had arrived when the current trip was noticed (None: not tripped):
        the watchdog's own reaction time, timeout plus how late the caller looked."""
        return None if self.since is None or self.last is None else self.since - self.last

    def deadline(self) -> float | None:
        """When :meth:`check` trips if nothing arrives (None: off, never fed, or tripped)."""
        if self.timeout <= 0 or self.last is None or self.since is not None:
            return None
        return self.last + self.timeout

    def check(self, now: float) -> bool:
        """Has the watchdog expired (and is not fed since)?  A new trip is counted."""
        if self.since is None and self.timeout > 0 and self.last is not None and \
                now - self.last > self.timeout:
            self.since = now
            self.trips += 1
        return self.since is not None


class EStop:
    """Latched emergency stop: set by any True, cleared only by an explicit reset().

    While active its answers are :meth:`output`: :func:`safe_command`, until the
    hopper falls; from then on the passive hip, until reset().
    """

    def __init__(self) -> None:
        self.active = False
        self.triggers = 0
        self.fallen = False

    def command(self, value: bool) -> None:
        if value:
            if not self.active:
                self.triggers += 1
            self.active = True
        # a False message does not release the latch: reset() must be called

    def reset(self) -> None:
        self.active = False
        self.fallen = False

    def output(self, s: Sensed, safety: SafetyParams, chi_safe: float,
               tau_max: float) -> tuple[float, float]:
        """The e-stop's answer to the sensed state ``s``, with the fall latched.

        The controller computes it from states one round trip old, and a fallen
        hopper tumbling through an upright-looking state in contact would get the
        stance servo's torque (up to tau_max) when it is no longer there: with
        answers 20 ms late, :func:`safe_command` alone spun the fallen start of
        ``test_safety_core`` to 39 rad/s (10 on time); latched, it stays at 6.3
        with answers 0-60 ms late.
        """
        self.fallen = self.fallen or fallen(s, safety.upright_max)
        if self.fallen:
            return 0.0, chi_safe
        return safe_command(s, safety, chi_safe, tau_max)


def fallen(s: Sensed, upright_max: float) -> bool:
    """|theta1| or |theta2| past ``upright_max``, modulo a turn (non-finite: fallen)."""
    if not (math.isfinite(s.theta1) and math.isfinite(s.theta2)):
        return True        # (math.remainder raises on an infinity)
    return (abs(math.remainder(s.theta1, math.tau)) > upright_max
            or abs(math.remainder(s.theta2, math.tau)) > upright_max)


def safe_command(s: Sensed, safety: SafetyParams, chi_safe: float,
                 tau_max: float) -> tuple[float, float]:
    """The documented safe output: stop thrusting, hold the leg, servo the body upright.

    Actuator to ``chi_safe`` (the short end of the stroke: no more thrust; the
    hopping energy dies away in the losses).  In stance the hip servos the body
    upright, eq. (29) with its stabilising sign (``Kp_safe``, ``Kv_safe``); in
    flight, where the body cannot be righted, the hip holds the leg in line with
    the body (``Kp_safe_flight``, ``Kv_safe_flight``).  The torque is clamped to
    the hip motor's ``tau_max`` (a fallen body far from upright asks a servo for
    tens of kN m), and a non-finite sensed state gives no torque.  The angles are
    servoed modulo a turn: a tumbled hopper whose leg has gone round the body must
    not be driven to unwind the turns at tau_max (a fuzzed, fallen run spun the
    leg to 244 rad/s that way and blew the energy bound).

    Past ``upright_max`` (a fall) the hip is passive, as the controller's own
    output after a fall (``kernel._safe_output``).  The body servo is eq. (29)'s
    stance law: it pushes on a planted, near-vertical leg; without one its
    reaction spins the leg about the foot (a fuzzed realtime run, its answers 10
    ms late, reached 226 rad/s at the hip and the energy bound that way).  A hip
    spring-damper instead (used here before) dissipates only when it acts at once.

    The flight hold is soft because the e-stop's answers come from the
    controller, one round trip late (20 ms seen on a loaded machine).  A PD on the
    hip angle of the floating pair, inertia I ~ 1.1 kg m^2 (the leg's 1.23 and the
    body's 10.2 about the hip, in series), crosses over where I w^2 = |Kp + i Kv w|;
    its phase margin atan(Kv w / Kp) over w is the delay it stands.  The stance
    gains there (1800, 200) cross at 182 rad/s and stand 8 ms, the controller's own
    flight servo (1200, 60) 21 ms, and (200, 30) -- critically damped, time
    constant 74 ms, the leg in line well within a flight -- 48 ms.  Measured with a
    delay line (``test_safety_core``, the e-stop's output): at 20 ms late the
    stance gains in flight spin the leg to 38 rad/s against 6 on time, (200, 30)
    to 7.  The stance servo
    itself, pushing on the planted leg, holds at 20 ms (7.8 against 5.8 rad/s) but
    not at 40 (19).
    """
    if not all(map(math.isfinite, (s.theta1, s.theta2, s.dtheta1, s.dtheta2))):
        return 0.0, chi_safe     # (math.remainder raises on an infinity)
    if fallen(s, safety.upright_max):
        return 0.0, chi_safe
    if s.contact:
        tau = -(safety.Kp_safe * math.remainder(s.theta2, math.tau)
                + safety.Kv_safe * s.dtheta2)
    else:
        tau = (safety.Kp_safe_flight * math.remainder(s.theta1 - s.theta2, math.tau)
               + safety.Kv_safe_flight * (s.dtheta1 - s.dtheta2))
    if not math.isfinite(tau):
        return 0.0, chi_safe
    return min(max(tau, -tau_max), tau_max), chi_safe
