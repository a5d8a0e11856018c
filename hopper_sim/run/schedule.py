"""The one rule for when a timed thing happens: a setpoint, a parameter change, a hold.

A thing stamped ``s`` is due at the first tick ``t`` with ``t >= s - dt/2``: the
tick nearest to ``s``.  Written as
``2 t >= 2 s - dt`` it reads the same in float seconds (the headless runner, the
sim's ``hold_at``, teleop's script) and in integer nanoseconds (the controller's
stamped setpoints), so that a scenario's change lands on the same tick headless
and over DDS.  Half a tick of margin on either side keeps the decision away from
float rounding: schedules are in round milliseconds, ticks at k ms (a stamp exactly
half way between two ticks is the one case where the two forms may round apart).
"""
from __future__ import annotations

import bisect
from collections.abc import Iterator
from typing import Generic, TypeVar

T = TypeVar("T")


def is_due(t, stamp, dt) -> bool:
    """Whether ``stamp`` is due at tick ``t`` (all in s, or all in ns)."""
    return 2 * t >= 2 * stamp - dt


class Schedule(Generic[T]):
    """Items waiting for their stamps, taken in stamp order (ties in arrival order)."""

    def __init__(self, items: list[tuple[float, T]] | None = None, limit: int | None = None):
        self._stamps: list = []
        self._items: list[T] = []
        self.limit = limit
        for stamp, item in items or ():
            self.add(stamp, item)

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp, item: T) -> bool:
        """Queue ``item``; False (nothing queued) when ``limit`` items already wait."""
        if self.limit is not None and len(self._stamps) >= self.limit:
            return False
        i = bisect.bisect_right(self._stamps, stamp)
        self._stamps.insert(i, stamp)
        self._items.insert(i, item)
        return True

    def next_stamp(self):
        """The earliest waiting stamp, or None."""
        return self._stamps[0] if self._stamps else None

    def pop_due(self, t, dt) -> Iterator[tuple[float, T]]:
        """Take every item due at tick ``t`` (see :func:`is_due`), earliest first."""
        while self._stamps and is_due(t, self._stamps[0], dt):
            yield self._stamps.pop(0), self._items.pop(0)

    def clear(self) -> None:
        self._stamps.clear()
        self._items.clear()
