"""The one due rule (hopper_sim.run.schedule): seconds and nanoseconds agree."""
from __future__ import annotations

import pytest

from hopper_sim.run.schedule import Schedule, is_due

DT, DT_NS = 1e-3, 1_000_000


@pytest.mark.parametrize("stamp_ms", [0, 1, 2000, 2000.4, 2000.6, 12345.0])
def test_due_at_the_nearest_tick_in_s_and_ns(stamp_ms: float) -> None:
    ticks = range(0, 13_000)
    first_s = next(k for k in ticks if is_due(k * DT, stamp_ms * 1e-3, DT))
    first_ns = next(k for k in ticks if is_due(k * DT_NS, round(stamp_ms * 1e6), DT_NS))
    assert first_s == first_ns
    assert first_s == round(stamp_ms)       # the nearest tick


def test_schedule_takes_items_in_stamp_order_ties_in_arrival_order() -> None:
    s: Schedule[str] = Schedule([(2.0, "b"), (1.0, "a"), (2.0, "c")])
    assert s.next_stamp() == 1.0
    assert list(s.pop_due(0.5, DT)) == []
    assert [x for _, x in s.pop_due(1.0, DT)] == ["a"]
    assert [x for _, x in s.pop_due(2.0, DT)] == ["b", "c"]
    assert len(s) == 0 and s.next_stamp() is None


def test_schedule_limit_refuses_more() -> None:
    s: Schedule[int] = Schedule(limit=2)
    assert s.add(1, 1) and s.add(2, 2)
    assert not s.add(3, 3)
    assert len(s) == 2
