"""The controller node's state assembly: three topics in, one sensed state out (no rclpy).

The sim publishes /joint_states, /odom and /hopper/contact of a state back to
back.  /joint_states and /odom carry the state's stamp; /hopper/contact
(std_msgs/UInt8) has none, so it belongs to the newest /joint_states that has
no contact yet: a node's messages reach a subscriber in publishing order (one
shared-memory/UDP port), and a contact that comes first waits for its state.
A state is complete when all three are in; older incomplete states will never
complete and are dropped (counted).  At most ``MAX_PENDING`` states wait: a
flood of stamps that never complete costs bounded memory.
"""
from __future__ import annotations

from typing import Any, NamedTuple

#: incomplete states kept per topic (the sim has at most a few in flight)
MAX_PENDING = 64


class Sample(NamedTuple):
    """One complete state: its stamp and what each topic said of it (a tuple: one is
    made per state, on lockstep's critical path)."""

    ns: int
    joint_states: Any
    odom: Any
    contact: int


class StateAssembler:
    def __init__(self) -> None:
        self.clear()
        self.dropped = 0        #: incomplete states given up (/joint_states never completed)

    def clear(self) -> None:
        """Forget everything (a restarted sim)."""
        self.js: dict[int, Any] = {}
        self.od: dict[int, Any] = {}
        self.ct: dict[int, int] = {}
        self.last_js = -1
        self.early: int | None = None

    def joint_states(self, ns: int, values: Any, answered_ns: int) -> Sample | None:
        self.js[ns] = values
        if ns > self.last_js:
            self.last_js = ns
            if self.early is not None:
                self.ct[ns], self.early = self.early, None
        return self._try(ns)

    def odom(self, ns: int, values: Any) -> Sample | None:
        self.od[ns] = values
        return self._try(ns)

    def contact(self, value: int, answered_ns: int) -> Sample | None:
        ns = self.last_js
        if ns > answered_ns and ns not in self.ct:
            self.ct[ns] = value
            return self._try(ns)
        self.early = value
        return None

    def _try(self, ns: int) -> Sample | None:
        if ns not in self.ct or ns not in self.js or ns not in self.od:
            self._bound()
            return None
        sample = Sample(ns, self.js.pop(ns), self.od.pop(ns), self.ct.pop(ns))
        for d in (self.js, self.od, self.ct):
            if d:      # mostly empty: the states come complete, one at a time
                for old in [k for k in d if k < ns]:
                    del d[old]
                    self.dropped += d is self.js
        return sample

    def _bound(self) -> None:
        for d in (self.js, self.od, self.ct):
            while len(d) > MAX_PENDING:
                del d[min(d)]
                self.dropped += d is self.js
