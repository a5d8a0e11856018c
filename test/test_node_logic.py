"""The nodes' logic without DDS: state assembly, setpoint gate, command gate, pacing, holds."""
from __future__ import annotations

import math

import pytest

from hopper_control.safety import SetpointLimits
from hopper_sim.model.params import ActuatorParams, ParameterError
from hopper_sim.ros.assembler import MAX_PENDING, StateAssembler
from hopper_sim.ros.node_params import RecordNodeParams, SimNodeParams, TeleopNodeParams
from hopper_sim.ros.setpoints import HELD_MAX, SetpointGate
from hopper_sim.ros.sim_loop import CommandGate, Hold, Pacer

MS = 1_000_000


# ------------------------------------------------------------------ state assembly
def test_a_state_completes_in_any_order_of_its_three_topics() -> None:
    a = StateAssembler()
    assert a.odom(1 * MS, "od1") is None
    assert a.joint_states(1 * MS, "js1", answered_ns=0) is None
    s = a.contact(1, answered_ns=0)
    assert (s.ns, s.joint_states, s.odom, s.contact) == (MS, "js1", "od1", 1)
    # contact first: it waits for the next /joint_states
    assert a.contact(0, answered_ns=MS) is None
    assert a.joint_states(2 * MS, "js2", answered_ns=MS) is None
    s = a.odom(2 * MS, "od2")
    assert (s.ns, s.contact) == (2 * MS, 0)


def test_older_incomplete_states_are_dropped_and_counted() -> None:
    a = StateAssembler()
    a.joint_states(1 * MS, "js1", 0)          # its odom never comes
    a.odom(2 * MS, "od2")
    a.joint_states(2 * MS, "js2", 0)
    s = a.contact(1, 0)
    assert s.ns == 2 * MS and a.dropped == 1 and not a.js and not a.od


def test_a_flood_of_stamps_that_never_complete_is_bounded() -> None:
    a = StateAssembler()
    for k in range(10 * MAX_PENDING):
        a.odom(k * MS, k)                      # no /joint_states, ever
        a.joint_states(-k * MS - 1, k, 0)      # and states that never get an odom
    assert len(a.od) <= MAX_PENDING and len(a.js) <= MAX_PENDING
    assert a.dropped >= 9 * MAX_PENDING


# ------------------------------------------------------------------ setpoint gate
def test_setpoints_now_held_clamped_rejected() -> None:
    g = SetpointGate(SetpointLimits())
    assert g.offer("speed", 0.5, 0, answered_ns=5 * MS, frame="base_link").apply == 0.5
    assert g.offer("speed", 0.5, -7, 5 * MS, "").apply == 0.5        # a past stamp: now
    out = g.offer("speed", 9.0, 0, 5 * MS, "")
    assert out.apply == SetpointLimits().speed_max and out.fault == "speed setpoint clamped"
    for bad in (math.nan, math.inf, 1e9):
        out = g.offer("speed", bad, 0, 5 * MS, "")
        assert out.apply is None and out.fault == "speed setpoint rejected"
    assert g.offer("speed", 0.5, 0, 5 * MS, frame="odom").fault == "speed setpoint rejected"
    # a stamped one waits for its state: due at the nearest tick, the runner's rule
    assert g.offer("position", 2.0, 10 * MS, 5 * MS, "odom").apply is None
    assert list(g.due(9 * MS, MS)) == []
    assert list(g.due(10 * MS, MS)) == [("position", 2.0)]


def test_held_setpoints_are_bounded() -> None:
    g = SetpointGate(SetpointLimits())
    for k in range(HELD_MAX):
        assert g.offer("speed", 0.1, (10 + k) * MS, 0, "").fault is None
    out = g.offer("speed", 0.1, 10**15, 0, "")
    assert out.apply is None and "already wait" in out.detail


# ------------------------------------------------------------------ command gate
A = ActuatorParams()


def test_commands_answer_published_states_only() -> None:
    g = CommandGate(A)
    assert g.offer(3 * MS, 1.0, 0.1, newest_ns=2 * MS, lockstep=False).fault == \
        "command stamped ahead"
    assert g.offer(-MS, 1.0, 0.1, 2 * MS, False).fault == "command stamped ahead"
    v = g.offer(2 * MS, 1.0, 0.1, 2 * MS, False)
    assert v.apply and (v.tau, v.chi, v.ns) == (1.0, 0.1, 2 * MS) and v.fault is None
    assert not g.offer(2 * MS, 5.0, 0.1, 2 * MS, False).apply      # a repeat: ignored
    assert not g.offer(1 * MS, 5.0, 0.1, 2 * MS, False).apply      # overtaken
    assert g.offer(0, 5.0, 0.1, 2 * MS, False).apply               # unstamped: now
    assert g.offer(0, 5.0, 0.1, 2 * MS, True).fault is None        # lockstep: 0 is a stamp
    assert not g.offer(0, 5.0, 0.1, 2 * MS, True).apply


@pytest.mark.parametrize("tau, chi", [(math.nan, 0.1), (0.0, math.inf)])
def test_nonfinite_commands_are_refused(tau: float, chi: float) -> None:
    assert CommandGate(A).offer(MS, tau, chi, MS, False).fault == "command non-finite"


def test_commands_beyond_the_actuator_are_clamped_and_counted() -> None:
    g = CommandGate(A)
    v = g.offer(MS, -1e6, 5.0, MS, False)
    assert v.apply and v.tau == -A.tau_max and v.chi == A.chi_max
    assert v.fault == "command clamped"


# ------------------------------------------------------------------ pacing and holds
def test_pacer_catches_up_and_restarts_after_a_pause() -> None:
    p = Pacer(1e-3)
    p.restart(100.0, 0)
    assert p.due(100.0) == 1 and p.due(100.0101) == 11
    assert p.deadline(5) == pytest.approx(100.005)
    p.restart(200.0, 50)                 # paused; state 50 is due now
    assert p.due(200.0) == 51 and p.lateness(200.002, 50) == pytest.approx(0.002)


def test_hold_at_holds_the_state_due_then_and_pause_false_releases_it() -> None:
    h = Hold(paused=False, hold_at=2.0, dt=1e-3)
    assert not h.holds(1.999) and h.holds(2.0) and h.holds(3.0)
    h.release(2.0)
    assert not h.holds(2.0) and not h.paused
    h = Hold(paused=True, hold_at=0.0, dt=1e-3)
    assert h.holds(0.0)
    h.release(0.0)
    assert not h.holds(0.0)


# ------------------------------------------------------------------ node parameters
@pytest.mark.parametrize("change", [
    {"push_duration": 5e-324}, {"push_duration": math.nan}, {"duration": 1e308},
    {"rt_priority": math.inf}, {"mode": "fast"}, {"hold_at": "soon"},
    {"marker_rate": 0.0}, {"stats_file": True}, {"push_force_max": -1.0},
])
def test_sim_node_parameters_refuse_what_is_not_a_setting(change) -> None:
    with pytest.raises(ParameterError):
        SimNodeParams().replace(**change)


def test_other_nodes_parameters() -> None:
    with pytest.raises(ParameterError, match="bag: required"):
        RecordNodeParams()
    with pytest.raises(ParameterError, match="flush_period"):
        RecordNodeParams(bag="b", flush_period=1e-6)
    assert RecordNodeParams(bag="b", flush_period=0.0).flush_period == 0.0
    with pytest.raises(ParameterError, match="not a ROS node name"):
        TeleopNodeParams(sim_node="a b")


class _Queue:
    """A paced node's side of spin.take_queued: a deadline, queued events, progress."""

    def __init__(self, events: int, deadline: float, moves_on_event: int | None = None):
        self.events, self.handled, self.spins = events, 0, 0
        self._deadline, self.moves_on_event = deadline, moves_on_event

    def spin_once(self, _timeout: float) -> None:
        self.spins += 1
        if self.events:
            self.events -= 1
            self.handled += 1
            if self.handled == self.moves_on_event:   # e.g. a state fed a watchdog
                self._deadline = float("inf")

    def progress(self) -> int:
        return self.handled

    def deadline(self) -> float:
        return self._deadline


def test_a_late_paced_node_takes_what_has_queued_bounded() -> None:
    from hopper_sim.ros.spin import take_queued
    late = -1.0                          # a monotonic time long past
    q = _Queue(events=25, deadline=late)
    assert take_queued(q, q.spin_once, 64, late) == late
    assert (q.handled, q.spins) == (25, 26)   # all of them, then one empty look
    q = _Queue(events=500, deadline=late)
    take_queued(q, q.spin_once, 64, late)
    assert (q.handled, q.spins) == (64, 64)   # bounded: the node's own work comes next
    q = _Queue(events=25, deadline=late, moves_on_event=3)
    assert take_queued(q, q.spin_once, 64, late) == float("inf")
    assert q.handled == 3                     # the deadline moved on: no longer due
    q = _Queue(events=25, deadline=float("inf"))
    take_queued(q, q.spin_once, 64, float("inf"))
    assert q.spins == 0                       # not due: nothing taken here
    # a held sim's deadline() is always 2 ms ahead: the one waited for stays due
    q = _Queue(events=0, deadline=float("inf"))
    assert take_queued(q, q.spin_once, 0, late) == late
    assert take_queued(q, q.spin_once, 64, late) == late


def test_a_long_batch_reports_its_progress_while_it_lasts() -> None:
    """spin.take_batch: everything queued is taken, and ``after_batch`` (a recorder's
    ~/recorded) comes at the end and after every batch_period of a batch that outlasts
    it, each time with more taken: a starved recorder's backlog (3 ms a message here)
    shows progress long before it is through."""
    from hopper_sim.ros.spin import take_batch
    now = [0.0]

    class _Batch(_Queue):
        batch_period, exit_code = 0.01, None

        def __init__(self, events: int) -> None:
            super().__init__(events, deadline=float("inf"))
            self.reports: list[tuple[float, int]] = []

        def spin_once(self, timeout: float) -> None:
            if self.events:
                now[0] += 0.003      # the message's work
            super().spin_once(timeout)

        def after_batch(self) -> None:
            self.reports.append((now[0], self.handled))

    q = _Batch(events=100)
    take_batch(q, q.spin_once, lambda: now[0])
    assert q.handled == 100 and q.reports[-1] == (now[0], 100)
    times, taken = zip(*q.reports)
    # each report with more taken (the last, at the end, may repeat the one before:
    # the recorder publishes only a newer state)
    assert list(taken[:-1]) == sorted(set(taken[:-1])) and taken[-1] >= taken[-2]
    gaps = [b - a for a, b in zip((0.0,) + times, times)]
    assert max(gaps) < q.batch_period + 0.003 + 1e-12, gaps   # none later than a period on
    assert len(q.reports) >= 0.3 / 0.012                # ~25 over the batch's 0.3 s
    q = _Batch(events=2)                                # a short batch: one report
    take_batch(q, q.spin_once, lambda: now[0])
    assert [n for _, n in q.reports] == [2]


def test_a_niced_thread_gets_its_nice_back_for_the_teardown() -> None:
    """spin.set_thread_nice nices the calling thread only (a recorder's executor thread;
    the rest of the process keeps its nice), and restore_thread_nice puts it back where
    lowering a nice is permitted (root, or RLIMIT_NICE), so that a recorder's drain,
    close and exit do not crawl at nice 19 once the run is over."""
    import os
    import threading

    from hopper_sim.ros.spin import restore_thread_nice, set_thread_nice
    logs: list[str] = []

    class _Node:
        class _Log:
            info = warning = staticmethod(logs.append)

        @staticmethod
        def get_logger():
            return _Node._Log

    seen: dict[str, int] = {}
    probe: dict[str, bool] = {}

    def may_lower() -> None:   # whether this process may lower a nice (CAP_SYS_NICE, ...)
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, 19)
        try:
            os.setpriority(os.PRIO_PROCESS, tid, before)
            probe["permitted"] = True
        except OSError:
            probe["permitted"] = False
    t = threading.Thread(target=may_lower)
    t.start()
    t.join()

    def thread() -> None:
        tid = threading.get_native_id()
        seen["before"] = os.getpriority(os.PRIO_PROCESS, tid)
        niced = set_thread_nice(_Node, 19)
        seen["niced"] = os.getpriority(os.PRIO_PROCESS, tid)
        seen["main"] = os.getpriority(os.PRIO_PROCESS, threading.main_thread().native_id)
        restore_thread_nice(_Node, niced)
        seen["after"] = os.getpriority(os.PRIO_PROCESS, tid)
    t = threading.Thread(target=thread)
    t.start()
    t.join()
    assert seen["niced"] == 19, logs
    assert seen["main"] == seen["before"]          # only the calling thread
    permitted = probe["permitted"]
    assert seen["after"] == (seen["before"] if permitted else 19), logs
    assert (logs[-1] == f"teardown at nice {seen['before']}") if permitted else \
        ("not permitted" in logs[-1])
