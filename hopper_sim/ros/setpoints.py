"""The controller node's setpoint gate: validate, clamp, hold until due (no rclpy).

A setpoint (speed on /cmd_vel, height, position) is checked against ``limits.*``
(hopper_control.safety.validate_setpoint): rejected when non-finite, absurd, or
with the wrong frame_id; clamped beyond a limit.  A stamped one whose stamp lies
ahead of the state is held and applied at the first state it is due at
(:func:`hopper_sim.run.schedule.is_due`, the headless runner's rule), before that
state's update; stamp 0, or one in the past, applies now.  At most
``HELD_MAX`` wait: more is a flood, not a schedule.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_control.safety import CLAMPED, REJECTED, SetpointLimits, validate_setpoint
from hopper_sim.model import conventions as cv
from hopper_sim.run.schedule import Schedule

#: setpoint kind -> the frame_id its stamped message must carry (or "")
SETPOINT_FRAMES = {"speed": cv.FRAME_BASE, "position": cv.FRAME_ODOM, "height": None}
HELD_MAX = 1000


@dataclass(frozen=True)
class Outcome:
    """What became of one setpoint message."""

    apply: float | None        #: apply this value now (None: not now)
    fault: str | None = None   #: the fault key to count, if any
    detail: str = ""


class SetpointGate:
    def __init__(self, limits: SetpointLimits) -> None:
        self.limits = limits
        self.held: Schedule[tuple[str, float]] = Schedule(limit=HELD_MAX)

    def offer(self, kind: str, value: float, stamp_ns: int, answered_ns: int,
              frame: str | None = None) -> Outcome:
        """A setpoint message; ``frame`` None for unstamped types (no frame to check)."""
        expected = SETPOINT_FRAMES[kind] if frame is not None else None
        verdict = validate_setpoint(kind, value, self.limits, frame, expected)
        if verdict.action == REJECTED:
            return Outcome(None, f"{kind} setpoint rejected", verdict.reason)
        fault = f"{kind} setpoint clamped" if verdict.action == CLAMPED else None
        if stamp_ns <= 0 or stamp_ns <= answered_ns:
            return Outcome(verdict.value, fault, verdict.reason)
        if not self.held.add(stamp_ns, (kind, verdict.value)):
            return Outcome(None, f"{kind} setpoint rejected",
                           f"{HELD_MAX} stamped setpoints already wait for their time")
        return Outcome(None, fault, verdict.reason)

    def due(self, ns: int, dt_ns: int) -> Iterator[tuple[str, float]]:
        """The held setpoints due at the state stamped ``ns``, in stamp order."""
        for _, item in self.held.pop_due(ns, dt_ns):
            yield item
