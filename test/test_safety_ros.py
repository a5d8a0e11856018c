"""Faults over real DDS: a killed sim, a hung controller, e-stops, a blow-up, bad input.

Each test runs sim and controller as processes on its own ROS_DOMAIN_ID
(``ros_helpers``), watches them from a node in the test process and stops every
process it started.  Times are wall-clock times in the test process: from the
signal it sends (or the message it publishes) to the message it receives, so
they include DDS delivery both ways.
"""
from __future__ import annotations

import math
import os
import random
import signal
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import UDP_ONLY_ENV, ReaderSide, domain, procs, ros_env, ros_node, spin_until  # noqa: F401

from hopper_control.safety import EStop, SafetyParams, safe_command
from hopper_sim.app import launcher
from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ActuatorParams
from hopper_sim.run import bag, wire

pytestmark = pytest.mark.ros
SAFE = int(cv.ControllerPhase.SAFE)
CHI_MIN = ActuatorParams().chi_min
TAU_MAX = ActuatorParams().tau_max
#: after the last answer to a state the dead sim sent: how long a command or report
#: published before it may still arrive (two topics, two readers: arrivals may swap) [s]
IN_FLIGHT = 0.05
SAFETY = SafetyParams()

#: the issue's bound for noticing a dead peer, from the signal to the message
REACTION = 0.020
#: the looser bound on when this test process receives a node's report of it [s]
OBSERVED = 0.25
#: sim time may run up to this many times the wall clock while a late sim catches up
CATCH_UP = 2
#: the pair's desired speed [m/s]: hopping in place upright the hip torque is exactly 0,
#: in control and in the safe command alike, and a check that one equals the other
#: would pass on 0 == 0
RUN_SPEED = 0.2



def safe_tau(s) -> float:
    """The hip torque of the documented safe output for the sensed state ``s``."""
    return safe_command(s, SAFETY, CHI_MIN, TAU_MAX)[0]

def ns_of(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def pair_by_count(phases, cmd, paired, settled: int, win: int) -> int:
    """Extend ``paired`` (wall, stamp of its command, phase) to every phase of ``phases``
    (wall, newest command index at its arrival, phase), by Watch.phase's rule; returns how
    many of them are settled: the first phases whose window has come.  The same for any
    header-less companion of a stamped stream (/hopper/contact of /joint_states: ``cmd``
    then holds (wall, stamp) of the stamped messages in arrival order).

    The window of phase i is the phases from i on through ``win`` arrival counts (runs
    of phases taken at one newest command index), settled once a later count has begun:
    a burst of phases that all arrived at one count (a reader held back by DDS for
    0.75 s, then given hundreds at once, while the commands had kept coming) is one
    arrival, and the window reaches past it to phases that came in time.  Pairs not
    settled are made again at the next call.
    Until 2026-12-24 the window was ``win`` phases, and the newest ``win`` of each call
    were made again: a burst longer than the window, or more than ``win`` phases
    between two calls, kept a phase booked to a later command for good, and the e-stop
    test judged its first answer against the wrong state.
    """
    del paired[settled:]
    # runs of phases taken at one arrival count: within a run the smallest
    # (newest - k) is its last phase's, so a window is the next ``win`` runs
    runs: list[list[int]] = []          # [first, last, newest]
    for k in range(len(paired), len(phases)):
        newest = phases[k][1]
        if runs and runs[-1][2] == newest:
            runs[-1][1] = k
        else:
            runs.append([k, k, newest])
    unsettled = None
    for r, (first, last, _) in enumerate(runs):
        ds = [newest - end for _, end, newest in runs[r:r + win] if newest >= 0]
        d = min(ds) if ds else None
        if unsettled is None and r + win >= len(runs):   # its window not closed yet
            unsettled = first
        for i in range(first, last + 1):
            t, _, ph = phases[i]
            paired.append((t, cmd[i + d][1] if d is not None and i + d >= 0 else -1, ph))
    return len(phases) if unsettled is None else unsettled


def test_phase_pairing_settles_once_its_window_has_come():
    """No DDS: a phase taken after the next command is booked to that command while its
    window has not come, and to its own once it has, however many phases came between
    two calls; a burst of phases held back while the commands kept coming is paired too."""
    cmd, phases = [], []

    def answer(stamp, phase):
        cmd.append((0.0, stamp, 0.0, 0.0))
        phases.append((0.0, len(cmd) - 1, phase))

    for k in range(5):
        answer(10 * k, 1)
    cmd.append((0.0, 50, 0.0, 0.0))
    cmd.append((0.0, 60, 0.0, 0.0))
    phases.append((0.0, len(cmd) - 1, 1))          # phase of 50, after command 60
    paired: list = []
    settled = pair_by_count(phases, cmd, paired, 0, 4)
    assert paired[-1][1] == 60 and settled < len(phases)   # not settled: the newest
    phases.append((0.0, len(cmd) - 1, 10))         # phase of 60
    for k in range(7, 40):                          # far more than a window before the next call
        answer(10 * k, 10)
    settled = pair_by_count(phases, cmd, paired, settled, 4)
    assert [(s, ph) for _, s, ph in paired[4:8]] == [(40, 1), (50, 1), (60, 10), (70, 10)]
    # a burst: 30 phases held back while their commands came, then given at once
    for k in range(40, 70):
        cmd.append((0.0, 10 * k, 0.0, 0.0))
    for _ in range(40, 70):
        phases.append((0.0, len(cmd) - 1, 10))
    settled = pair_by_count(phases, cmd, paired, settled, 4)
    assert settled <= 40                             # the burst waits for phases in time
    for k in range(70, 80):
        answer(10 * k, 10)
    settled = pair_by_count(phases, cmd, paired, settled, 4)
    assert settled >= 70
    assert [s for _, s, _ in paired[:settled]] == [10 * k for k in range(settled)]


class Watch:
    """The test node's view: every hopper message with its arrival (monotonic) time.

    The 1 kHz streams are taken raw and parsed with the nodes' own codec (run/wire.py)
    (~1 us each): a test node that deserializes 5 kHz of messages in Python falls
    behind on 2 shared cores, and then what it measures is itself.
    """

    def __init__(self, node, ex, states: bool = False, js: bool = True):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import UInt8

        from hopper_sim.ros import qos
        self.node, self.ex = node, ex
        self.cmd: list[tuple[float, int, float, float]] = []     # (wall, stamp, tau, chi)
        self._phases: list[tuple[float, int, int]] = []   # (wall, newest cmd index, phase)
        self._paired: list[tuple[float, int, int]] = []   # (wall, stamp of its cmd, phase)
        self._settled = 0     # how many of _paired had their whole window when paired
        self.js: dict[int, tuple] = {}   # stamp -> values, wire.JOINT_STATES order
        self.od: dict[int, tuple] = {}   # stamp -> values, wire.ODOM order
        self._contacts: list[tuple[float, int, int]] = []  # (wall, newest js index, contact)
        self._contact_paired: list[tuple[float, int, int]] = []
        self._contact_settled = 0
        self._contact_map: dict[int, int] = {}   # stamp -> contact, its pairs settled or not
        self.js_wall: list[tuple[float, int]] = []
        self.diag: list[tuple[float, str, int, str, dict]] = []  # (wall, name, level, msg, kv)
        self.last_js = -1
        node.create_subscription(JointState, cv.TOPIC_COMMAND, self._cmd, qos.RECORD_QOS, raw=True)
        node.create_subscription(UInt8, cv.TOPIC_CONTROLLER_PHASE, self._phase, qos.RECORD_QOS,
                                 raw=True)
        if js:
            self.add_js()
        node.create_subscription(DiagnosticArray, cv.TOPIC_DIAGNOSTICS, self._diag,
                                 qos.DIAGNOSTICS_QOS)
        if states:
            self.add_state_topics()

    def add_js(self) -> None:
        from sensor_msgs.msg import JointState

        from hopper_sim.ros import qos
        self.node.create_subscription(JointState, cv.TOPIC_JOINT_STATES, self._js, qos.RECORD_QOS,
                                      raw=True)

    def add_state_topics(self) -> None:
        """/odom and /hopper/contact too (and /hopper/foot*, as a recorder would: a sim
        told to wait for 2 subscribers then starts)."""
        from nav_msgs.msg import Odometry
        from std_msgs.msg import UInt8

        from hopper_sim.ros import qos
        from hopper_sim.ros.codec import msg_class
        node = self.node
        node.create_subscription(Odometry, cv.TOPIC_ODOM, self._od, qos.RECORD_QOS, raw=True)
        node.create_subscription(UInt8, cv.TOPIC_CONTACT, self._contact, qos.RECORD_QOS, raw=True)
        for topic in (cv.TOPIC_FOOT, cv.TOPIC_FOOT_WRENCH):
            node.create_subscription(msg_class(wire.CODECS[topic].msgtype), topic,
                                     lambda _d: None, qos.RECORD_QOS, raw=True)

    def _cmd(self, data):
        got = wire.parse_command(data)
        if got is not None:
            self.cmd.append((time.monotonic(), *got))

    def _phase(self, data):
        self._phases.append((time.monotonic(), len(self.cmd) - 1, wire.parse_phase(data)))

    #: phases whose arrivals set one phase's command (see phase)
    PAIR_WINDOW = 20

    @property
    def phase(self) -> list[tuple[float, int, int]]:
        """(wall, stamp of its command, phase) of each phase received.

        The controller publishes each command (stamped), then its phase (not): phase i
        answers command i + d, d the commands this node took before its phase reader
        matched (minus any it lost since).  The command is published first, so at a
        phase's arrival the newest command taken is never older than its own, and newer
        when this executor took the next command first; booking a phase to the newest
        command misnamed the state it answered.  So d for phase i is the smallest
        (newest command index - k) at the arrivals of the phases k >= i up to PAIR_WINDOW
        arrival counts on (pair_by_count): one of them arrived before the next command.  A
        window, not the whole run: a message lost (a stalled reader) shifts d only near it.  Assumes only the
        controller publishes commands (the fuzz test's own commands shift its
        pairing; it uses only the count).
        """
        self._pair()
        return self._paired

    def _pair(self) -> int:
        """Pair the phases taken since the last call; how many pairs are settled."""
        if len(self._paired) != len(self._phases):     # they depend on the phases taken only
            self._settled = pair_by_count(self._phases, self.cmd, self._paired, self._settled,
                                          self.PAIR_WINDOW)
        return self._settled

    def _js(self, data):
        ns, v = wire.parse_joint_states(data)
        self.js[ns] = v
        self.last_js = ns
        self.js_wall.append((time.monotonic(), ns))

    def _od(self, data):
        ns, v = wire.parse_odom(data)
        self.od[ns] = v

    def _contact(self, data):
        self._contacts.append((time.monotonic(), len(self.js_wall) - 1, wire.parse_contact(data)))

    @property
    def contact(self) -> dict[int, int]:
        """/hopper/contact by the stamp of its /joint_states (the sim publishes them 1:1,
        the state first): paired by count as the phases are (pair_by_count).  Booked to
        the newest state taken, as until 2026-12-24, a burst of contacts after their
        reader was held back all went to one stamp, and the states they belong to never
        got theirs (the e-stop test timed out waiting for its answer's state)."""
        if len(self._contact_paired) == len(self._contacts):
            return self._contact_map        # the pairs depend on the contacts taken only
        n = self._contact_settled
        for _, ns, _ in self._contact_paired[n:]:      # made again below
            self._contact_map.pop(ns, None)
        self._contact_settled = pair_by_count(self._contacts, self.js_wall, self._contact_paired,
                                              n, self.PAIR_WINDOW)
        for _, ns, c in self._contact_paired[n:]:
            if ns >= 0:
                self._contact_map[ns] = c
        return self._contact_map

    def _diag(self, m):
        for st in m.status:
            self.diag.append((time.monotonic(), st.name, st.level[0], st.message,
                              {kv.key: kv.value for kv in st.values}))

    def settle(self, what: str, timeout: float = 10.0) -> None:
        """Wait until the pairing of every phase come so far is settled (pair_by_count)."""
        n = len(self._phases)
        self.until(lambda: self._pair() >= n, timeout, f"{what} (pairing settled)")

    def spin(self, seconds: float) -> None:
        spin_until(self.ex, lambda: False, seconds)

    def until(self, cond, timeout: float, what: str = "") -> None:
        assert spin_until(self.ex, cond, timeout), f"timed out waiting for {what}"

    def answers(self, after: float = -math.inf) -> list[tuple[float, int, int]]:
        """The first phase of each state's stamp (the state's answer), arrived after
        ``after``; later ones of a stamp are the state watchdog's repeats."""
        seen, out = set(), []
        for t, s, ph in self.phase:
            if s not in seen:
                seen.add(s)
                if t > after:
                    out.append((t, s, ph))
        return out

    def diags(self, node_name: str, after: float = -math.inf):
        return [d for d in self.diag if d[1] == f"hopper_sim: {node_name}" and d[0] > after]

    def effort(self, ns: int) -> float:
        """The hip torque (the paper's tau) that drove the step into the state ``ns``."""
        return self.js[ns][wire.JOINT_STATES.index("hip_effort")] / cv.HIP_EFFORT_SIGN

    def chi(self, ns: int) -> float:
        return self.js[ns][wire.JOINT_STATES.index("chi")]

    def sensed(self, ns: int):
        return wire.sensed_from_messages(self.js[ns], self.od[ns], self.contact[ns])


def start_pair(procs, dom: int, tmp_path: Path, sim_args=(), ctl_args=(), ctl_env=None):
    """A realtime sim and its controller, the hopper running at RUN_SPEED."""
    ctl = procs("controller", ["-p", "wait_for_subscribers:=0", "-p",
                               f"control.speed:={RUN_SPEED}", *ctl_args], dom,
                tmp_path / "controller.log", env=ctl_env)
    sim = procs("sim", ["-p", "mode:=realtime", "-p", "start_delay:=0.2", *sim_args], dom,
                tmp_path / "sim.log")
    return ctl, sim


def wait_exit(child, timeout: float = 15.0) -> int | None:
    end = time.monotonic() + timeout
    while child.code is None and time.monotonic() < end:
        launcher.reap({child.name: child})
        time.sleep(0.02)
    return child.code


# ------------------------------------------------------------------------------ tests
def test_killed_sim_controller_goes_safe_within_20ms_and_resumes(tmp_path, procs, ros_node):
    dom = domain(40)
    _, sim = start_pair(procs, dom, tmp_path)
    node, ex = ros_node(dom)
    w = Watch(node, ex, js=False)   # the answers only: a lighter test node times truer
    w.until(lambda: len(w.phase) > 1500, 60, "1.5 s of control")
    assert all(ph != SAFE for _, _, ph in w.answers()[-1000:])   # control, not safe output
    os.killpg(sim.proc.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    w.spin(1.0)
    after = [(t, s, ph) for t, s, ph in w.phase if t > t_kill]   # (wall, its stamp, phase)
    safe = [(t, s) for t, s, ph in after if ph == SAFE]
    assert safe, (f"no safe output within 1 s of the kill; {len(after)} answers after it, "
                  f"log: {(tmp_path / 'controller.log').read_text()[-600:]}")
    first_safe, last_safe_stamp = safe[0]
    print(f"sim killed -> controller's safe output received: {1e3 * (first_safe - t_kill):.1f} ms")
    assert first_safe - t_kill <= REACTION, f"{1e3 * (first_safe - t_kill):.1f} ms"
    # ... and it stays there: only safe output (tau 0, chi_min) from then on, repeated.
    # States the sim sent before it died may still be in flight when the watchdog trips
    # (on a loaded machine their delivery may come tens of ms late, and the watchdog may
    # even have tripped on a stalled sim just before the kill): answering them is right.
    # A control answer after the first safe output must be one of them: a state newer
    # than every one answered before (the safe output carries the last answered stamp),
    # each answered once, all within OBSERVED of the kill.
    late = [(t, s) for t, s, ph in after if t > first_safe and ph != SAFE]
    told = [(round(t - t_kill, 4), s) for t, s in late[:5]]   # (s after the kill, stamp)
    stamps = [s for _, s in late]
    assert all(s > last_safe_stamp for s in stamps) and stamps == sorted(set(stamps)), (
        f"control answers after the first safe output that answer no new state: {told}")
    assert all(t - t_kill <= OBSERVED for t, _ in late), f"control answers late: {told}"
    # the outage has settled IN_FLIGHT after the last of them (a command and its phase
    # travel on two topics: their arrivals may swap)
    settled = max([first_safe, *(t for t, _ in late)]) + IN_FLIGHT
    tail = [c for c in w.cmd if c[0] >= settled]
    wrong = [(tau, chi) for _, _, tau, chi in tail if not (tau == 0.0 and chi == CHI_MIN)]
    assert not wrong, f"not the passive safe output: {wrong[:5]}"
    # repeated through the 1 s outage
    assert len(tail) >= 0.5 / SAFETY.safe_repeat, (
        f"{len(tail)} safe commands from {settled - t_kill:.3f} s after the kill; all "
        f"after the kill at (s): {[round(c[0] - t_kill, 3) for c in w.cmd if c[0] > t_kill]}")
    # the controller says so: its first non-OK status after the kill is the WARN (a
    # periodic OK may still arrive in the 5 ms before the watchdog trips), and no OK
    # follows it once the outage has settled
    diags = w.diags("controller", t_kill)
    warn = [i for i, d in enumerate(diags) if d[2] != 0]
    assert warn, diags
    assert diags[warn[0]][2] == 1 and "no state" in diags[warn[0]][3]
    ok_in_outage = [d[:4] for d in diags[warn[0]:] if d[2] != 1 and d[0] >= settled]
    assert not ok_in_outage, ok_in_outage
    # a new sim (its time starts again at 0): control resumes within 1 s of its first state
    n_js = len(w.js_wall)
    w.add_js()
    w.add_state_topics()
    # it starts once the controller (and this node) subscribe to its topics, and both
    # sides of those matches have had start_delay to complete (as a launch does)
    procs("sim", ["-p", "mode:=realtime", "-p", "wait_for_subscribers:=2"], dom,
          tmp_path / "sim2.log")
    w.until(lambda: len(w.js_wall) > n_js, 60, "the new sim's states")
    t_first = w.js_wall[n_js][0]
    w.until(lambda: any(t > t_first and ph != SAFE for t, _, ph in w.phase), 5, "control")
    t_resume = next(t for t, _, ph in w.phase if t > t_first and ph != SAFE)
    print(f"new sim's first state -> control resumed: {1e3 * (t_resume - t_first):.1f} ms")
    assert t_resume - t_first <= 1.0
    w.spin(0.5)
    assert all(ph != SAFE for _, _, ph in w.answers(t_resume + 0.1))
    # the controller says OK again and counts the restart (a loaded machine may first
    # show a state watchdog blip: a WARN, then OK at the next report)
    w.until(lambda: any(d[2] == 0 for d in w.diags("controller", t_resume)), 5,
            "an OK /diagnostics after the resume")
    ok = next(d for d in w.diags("controller", t_resume) if d[2] == 0)
    assert ok[4]["sim_restarts"] == "1", ok


def test_hung_controller_sim_reports_within_20ms_and_applies_safe_command(tmp_path, procs,
                                                                         ros_node):
    dom = domain(41)
    # The hang is SIGSTOP, which freezes the DDS threads too.  Over Fast DDS's shared
    # memory transport, a controller frozen while its receive thread holds its port's
    # interprocess mutex blocks every writer that sends to it: the sim then sits in
    # publish() (boost's lock timeout, 1 s per attempt; gdb: SharedMemManager::Port::
    # try_push -> interprocess_mutex::lock) and reports nothing at all -- this test's
    # one-in-a-few-dozen failure.  A hung controller whose DDS threads still run holds
    # no such lock; to test the sim's watchdog, the controller talks UDP on loopback
    # only (a full socket drops datagrams, it never blocks the sender).  rmw_fastrtps's
    # LOCALHOST range adds shared memory itself, hence SYSTEM_DEFAULT and the profile.
    # The sim waits for the controller and this node (2 subscribers): started alone, a
    # realtime sim ran 1.9 s on its safe command before the UDP-only controller's first
    # answer, its hopping died (no thrust), and the controller found a hopper at rest,
    # every hip torque 0.
    ctl, sim = start_pair(procs, dom, tmp_path, sim_args=("-p", "wait_for_subscribers:=2"),
                          ctl_env=UDP_ONLY_ENV)
    node, ex = ros_node(dom)
    w = Watch(node, ex, states=True)
    w.until(lambda: len(w.phase) > 1500 and len(w.od) > 500, 60, "control and states")
    assert all(ph != SAFE for _, _, ph in w.answers()[-1000:])   # running, not fallen
    last = sorted(w.js)[-500:]
    assert max(abs(w.effort(ns)) for ns in last) > 1.0, (   # the hip working
        f"{len(w.js)} states, the last 500 from t = {last[0] / 1e9:.3f} to "
        f"{last[-1] / 1e9:.3f} s: efforts {sorted({w.effort(ns) for ns in last})[:8]}, "
        f"phases {sorted({ph for _, _, ph in w.phase})}")
    threads = [(Path("/proc") / str(ctl.proc.pid) / "task" / t / "comm").read_text().strip()
               for t in os.listdir(f"/proc/{ctl.proc.pid}/task")]
    assert not [t for t in threads if t.startswith("dds.shm")], threads   # no shared memory
    os.killpg(ctl.proc.pid, signal.SIGSTOP)     # hung: no clean-up, no goodbye
    t_stop = time.monotonic()
    try:
        w.spin(0.6)
    finally:
        os.killpg(ctl.proc.pid, signal.SIGCONT)
    t_cont = time.monotonic()
    # commands come back: the sim reports OK again and uses them
    w.until(lambda: any(d[2] == 0 for d in w.diags("sim", t_cont)), 5, "sim OK again")
    # The last command before the hang: the newest stamp this node took before the
    # SIGCONT (the controller sent nothing in between; after it, it answers the states
    # queued during the hang, so the stamps alone show no gap).  The hang's WARN is
    # reported at a sim time after that command.  Not "taken before the SIGSTOP": a
    # descheduled test process takes commands sent before the SIGSTOP after it (seen:
    # 184 ms late), and a blip's WARN 102 ms of sim time before the last command then
    # passed for the hang's.
    last_cmd_ns = max(stamp for wall, stamp, _, _ in w.cmd if wall < t_cont)
    warn = [d for d in w.diags("sim", t_stop)
            if d[2] == 1 and float(d[4]["sim_time"]) * 1e9 > last_cmd_ns]
    assert warn and "no command" in warn[0][3], [(d[0] - t_stop, d[2], d[3]) for d in w.diag]
    # The sim's own reaction, on its own clock: the silence its watchdog saw when it
    # tripped (from the last command it took to noticing, on the sim's wall clock).  The
    # observer's clock is not the sim's: this test process, descheduled on a busy core,
    # has received that WARN 85 ms after the SIGSTOP while the sim had reacted in time,
    # so the delivery gets only the looser bound OBSERVED.
    silence = float(warn[0][4]["command_silence"])
    assert SAFETY.command_timeout < silence <= REACTION, f"{1e3 * silence:.1f} ms"
    assert warn[0][0] - t_stop <= OBSERVED, f"{1e3 * (warn[0][0] - t_stop):.1f} ms"
    # The safe command is applied: each state's hip effort is the torque that drove the
    # step into it, safe_command of the state before; chi heads for chi_min.
    stamps = sorted(ns for ns in w.js if ns in w.od and ns in w.contact)
    tol = 1e-9 * max(1.0, SAFETY.Kp_safe)
    first_safe = next(ns for prev, ns in zip(stamps, stamps[1:])
                      if ns > last_cmd_ns and ns - prev == 1_000_000
                      and abs(w.effort(ns) - safe_tau(w.sensed(prev))) < tol)
    # How long, in sim time, the sim held the last command before it: the states just
    # before the first safe one that repeat one torque, read from the sim's own output.
    # Not from that command's stamp: a controller running behind answers states tens of
    # ms old (seen: 90 ms), and the stamp then says how late it was, not how long the
    # sim held it.  In sim time the hold may last longer than the wall-clock reaction
    # when the sim is catching up on a late schedule (bursts of Pacer.BURST states: 22
    # ms seen at a load of 4), hence CATCH_UP.
    before = [ns for ns in stamps if ns < first_safe]
    held = w.effort(before[-1])
    held_from = before[-1]
    for ns in reversed(before):
        if w.effort(ns) != held:
            break
        held_from = ns
    hold = (first_safe - held_from) / 1e9
    print(f"controller hung -> sim's watchdog tripped after {1e3 * silence:.1f} ms of silence; "
          f"the last command held for {1e3 * hold:.0f} ms of sim time (its stamp "
          f"{(first_safe - last_cmd_ns) / 1e6:.0f} ms before the first safe state); the WARN "
          f"was received {1e3 * (warn[0][0] - t_stop):.1f} ms after the SIGSTOP")
    assert 0 < hold <= CATCH_UP * REACTION, f"{1e3 * hold:.0f} ms of sim time"
    # from there on for 0.47 s, every state
    late = [ns for ns in stamps if first_safe <= ns < first_safe + 470_000_000]
    assert len(late) > 300
    worst = 0.0
    for prev, ns in zip(late, late[1:]):
        if ns - prev != 1_000_000:
            continue
        worst = max(worst, abs(w.effort(ns) - safe_tau(w.sensed(prev))))
    assert worst < tol
    assert max(abs(w.effort(ns)) for ns in late) > 1.0    # a check of torques, not of 0 == 0
    chi = [w.chi(ns) for ns in late]
    assert chi[-1] == pytest.approx(CHI_MIN, abs=1e-6)


def test_estop_toggled_50_times_latched_until_reset(tmp_path, procs, ros_node):
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger

    from hopper_sim.ros import qos
    dom = domain(42)
    # Hopping in place (speed 0): 50 e-stops of a running hopper, each stopping its thrust
    # mid-stride, make it fall within a few cycles, and a fallen controller stays SAFE
    # after the reset.  In place, upright, every torque is 0: what the safe output's
    # torques are is tested on a running hopper by the hung-controller test (the sim's
    # safe command) and without DDS by test_safety_core (EStop.output, with its latch).
    start_pair(procs, dom, tmp_path, ctl_args=("-p", "control.speed:=0.0"))
    node, ex = ros_node(dom)
    w = Watch(node, ex, states=True)
    pub = node.create_publisher(Bool, cv.TOPIC_ESTOP, qos.ESTOP_QOS)
    reset = node.create_client(Trigger, "/controller/reset_estop")
    # commands flowing too: this node's readers match the controller's writers one by
    # one (its command reader has matched 0.13 s after its phase reader), and an
    # e-stop's answers are judged by the commands' stamps
    w.until(lambda: len(w.phase) > 1000 and len(w.cmd) > 500 and len(w.od) > 500 and
            pub.get_subscription_count() >= 1 and
            reset.service_is_ready(), 60, "control, the e-stop topic and service")
    lags, wall_ms, checked = [], [], 0
    for k in range(50):
        # phases before the e-stop answer states up to its own: this cycle reads on from
        # them (the whole list is 1000s long, read at every spin)
        p0, c0 = max(0, len(w.phase) - Watch.PAIR_WINDOW), len(w.cmd)
        t_pub = time.monotonic()
        pub.publish(Bool(data=True))
        # the controller reports the e-stop at once, naming the newest state it had
        # answered when the e-stop landed: every later state must be answered safe
        w.until(lambda: any(d[4]["estop"] == "True" for d in w.diags("controller", t_pub)), 5,
                f"e-stop {k} reported")
        at = int(next(d[4]["estop_at_state_ns"] for d in w.diags("controller", t_pub)
                      if d[4]["estop"] == "True"))
        w.until(lambda: any(s > at for _, s, _ in w.phase[p0:]), 5, f"an answer after e-stop {k}")
        # judged on settled pairs only (pair_by_count): a phase answering the e-stop's own
        # state, taken after the next command or in a burst, is booked to a later state
        # until its window has come
        w.settle(f"the answers after e-stop {k}")
        w.until(lambda: any(s > at for _, s, _ in w.phase[p0:]), 5, f"an answer after e-stop {k}")
        first = min((s, ph) for _, s, ph in w.phase[p0:] if s > at)
        lags.append((first[0] - at) / 1e6)
        assert first[1] == SAFE, f"e-stop {k}: state {first[0]} answered with phase {first[1]}"
        wall_ms.append(1e3 * (next(t for t, s, ph in w.phase[p0:] if s > at) - t_pub))
        # the first command after it is the safe one too (judged below: its state's
        # /odom and contact must have come), told by its own stamp, not by a pairing
        s1 = min(s for _, s, _, _ in w.cmd[c0:] if s > at)
        w.until(lambda: s1 in w.od and s1 in w.contact, 5, f"the state of e-stop {k}'s answer")
        pub.publish(Bool(data=False))        # releasing the button does not release the latch
        w.spin(0.03)
        # and more than 10 answers held: a loaded machine delivers fewer in 30 ms (10
        # seen at a load of 4), so wait for them rather than fail on the count
        w.until(lambda: sum(1 for _, s, _ in w.phase[p0:] if s > at) > 10, 5,
                f"answers after e-stop {k}")
        held = [ph for _, s, ph in w.phase[p0:] if s > at]
        assert len(held) > 10 and all(ph == SAFE for ph in held), f"latch released at {k}"
        t_held = time.monotonic()    # every command taken before this one is held safe
        fut = reset.call_async(Trigger.Request())
        w.until(fut.done, 5, "reset")
        t_reset = time.monotonic()
        w.until(lambda: any(t > t_reset and ph != SAFE for t, _, ph in w.phase[p0:]), 5,
                f"control after reset {k}")
        # every safe command of this e-stop (taken before the reset was asked: the first
        # may be tens of ms after the e-stop's state, when the controller skipped states
        # that came late): no thrust, the safe command of its state.  A stamp's later
        # commands are the state watchdog's repeats (tau 0), judged in the kill test.
        # The controller's EStop latches a fall (passive hip until the reset): the
        # oracle is an EStop fed the same states in the same order.
        first_checked, seen, oracle = False, set(), EStop()
        for t, s, tau, chi in w.cmd[c0:]:
            if at < s and t < t_held and s not in seen and s in w.od and s in w.contact:
                seen.add(s)
                want = oracle.output(w.sensed(s), SAFETY, CHI_MIN, TAU_MAX)[0]
                assert chi == CHI_MIN and tau == pytest.approx(want, rel=1e-12, abs=1e-9)
                checked += 1
                first_checked = first_checked or s == s1
        assert first_checked, (
            f"e-stop {k}: first command {s1} not judged (e-stop at {at}; commands "
            f"{[c[1] for c in w.cmd if c[1] > at][:5]}; {len(w.od)} odom, {len(w.contact)} "
            f"contact; s1 in them: {s1 in w.od}, {s1 in w.contact})")
    # Within one tick of landing: the very next answer was safe, every time (asserted
    # above).  It is the next state's unless the controller dropped that state, one of
    # whose three messages came late (counted as dropped_states).
    assert np.median(lags) == 1.0, lags
    assert checked > 50 * 10
    print(f"e-stop: publish -> first safe answer received: median "
          f"{np.median(wall_ms):.1f} ms, max {max(wall_ms):.1f} ms (50 e-stops)")
    w.until(lambda: w.diags("controller") and
            w.diags("controller")[-1][4]["estop_triggers"] == "50", 3, "50 e-stops counted")


def test_injected_blowup_error_within_one_step_no_nan(tmp_path, procs, ros_node):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    dom = domain(43)
    _, sim = start_pair(procs, dom, tmp_path)
    node, ex = ros_node(dom)
    w = Watch(node, ex, states=True)
    setp = node.create_client(SetParameters, "/sim/set_parameters")
    w.until(lambda: len(w.phase) > 1000 and len(w.js) > 500 and len(w.od) > 500 and
            setp.service_is_ready(), 60, "control, states and the parameter service")
    # safety.* changes while running: /diagnostics every 0.2 s instead of every 1 s
    fut = setp.call_async(SetParameters.Request(parameters=[Parameter(
        name="safety.diag_period", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=0.2))]))
    w.until(fut.done, 5, "parameter set")
    assert fut.result().results[0].successful
    t_set = time.monotonic()
    # judged on the sim's clock (each report's sim_time), not on when this process got
    # them: a descheduled observer sees a burst late, not a slower period
    w.until(lambda: len(w.diags("sim", t_set + 0.25)) >= 6, 10, "six /diagnostics")
    sim_t = [float(d[4]["sim_time"]) for d in w.diags("sim", t_set + 0.25)[:6]]
    spacing = float(np.median(np.diff(sim_t)))
    assert 0.0 < spacing <= 0.4, sim_t                 # 0.2 s now; 1 s at the old period
    # a model the integrator cannot step is refused now (a ground 10^5 times stiffer)...
    fut = setp.call_async(SetParameters.Request(parameters=[Parameter(
        name="model.K_G", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                               double_value=1e9))]))
    w.until(fut.done, 5, "parameter set")
    assert not fut.result().results[0].successful
    assert "too fast for rk6" in fut.result().results[0].reason
    # ...so the blow-up guard is injected through its own bound: |E| beyond 1 J
    fut = setp.call_async(SetParameters.Request(parameters=[Parameter(
        name="integrator.max_energy", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=1.0))]))
    w.until(fut.done, 5, "parameter set")
    assert fut.result().results[0].successful
    assert wait_exit(sim, 30) == 4
    w.spin(0.5)
    err = [d for d in w.diags("sim") if d[2] == 2]
    assert err and "diverged" in err[0][3], [d[3] for d in w.diags("sim")]
    t_bad = float(err[0][3].split("t = ")[1].split(" s")[0])
    last = max(w.js)
    # detected in the step that diverged: every state before it was published, it was not
    assert round(t_bad * 1000) == round(last / 1e6) + 1
    assert sorted(w.js)[-200:] == list(range(last - 199_000_000, last + 1, 1_000_000))
    for ns, v in (*w.js.items(), *w.od.items()):
        assert np.isfinite(v[2:]).all(), ns
    assert "diverged" in (tmp_path / "sim.log").read_text()


def test_lockstep_controller_lost_mid_run_is_a_clear_error(tmp_path, procs):
    """lockstep never hangs: the controller dies mid-run -> ERROR, exit code 3."""
    dom = domain(45)
    ctl = procs("controller", ["-p", "wait_for_subscribers:=0", "-p", "lockstep:=true"], dom,
                tmp_path / "controller.log")
    sim = procs("sim", ["-p", "mode:=lockstep", "-p", "lockstep_timeout:=3.0", "-p",
                        "wait_for_subscribers:=1"], dom, tmp_path / "sim.log")
    end = time.monotonic() + 60
    while "started" not in (tmp_path / "sim.log").read_text() and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    os.killpg(ctl.proc.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    assert wait_exit(sim, 20) == 3
    # the timeout, then at most 1 s for the survivors to take what was sent, then exit
    assert time.monotonic() - t_kill < 3.0 + 3.0
    log = (tmp_path / "sim.log").read_text()
    assert "no /hopper/command for the state at t =" in log


# ------------------------------------------------------------------------------- fuzz
def bad_inputs(rng: random.Random, n: int):
    """(kind, payload) of ``n`` bad inputs, each one that must be rejected or clamped."""
    nonfinite = [math.nan, math.inf, -math.inf]
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.22:    # /cmd_vel
            v = rng.choice(nonfinite + [rng.uniform(2.6, 200), -rng.uniform(2.6, 200),
                                        rng.choice([1, -1]) * 10 ** rng.uniform(3, 300)])
            frame = cv.FRAME_BASE if rng.random() < 0.7 else ""
            if rng.random() < 0.2:
                v, frame = rng.uniform(-1, 1), rng.choice(["map", "odom", "x" * 300])
            out.append(("speed", (v, frame)))
        elif r < 0.40:  # /hopper/desired_height
            out.append(("height", rng.choice(nonfinite + [-rng.uniform(1e-3, 50),
                                                          rng.uniform(1.01, 50),
                                                          10 ** rng.uniform(3, 300)])))
        elif r < 0.52:  # /hopper/desired_position
            v = rng.choice(nonfinite + [rng.choice([1, -1]) * rng.uniform(1001, 1e12)])
            frame = cv.FRAME_ODOM
            if rng.random() < 0.3:
                v, frame = rng.uniform(-5, 5), rng.choice(["base_link", "map"])
            out.append(("position", (v, frame)))
        elif r < 0.70:  # /hopper/command to the sim
            out.append(("command", rng.choice(["nan_tau", "inf_chi", "short", "names", "none"])))
        else:           # ros2 param set
            name, value = rng.choice([
                ("control.K1", math.nan), ("control.K1", -1.0), ("control.K1", "fast"),
                ("control.K2", math.inf), ("control.method", 7), ("control.method", "two"),
                ("control.speed", 1e9), ("control.speed", math.nan), ("control.speed", 3.0),
                ("control.height", -0.5), ("control.height", True), ("model.M1", -1.0),
                ("model.M1", math.nan), ("actuator.chi_min", 0.5), ("limits.speed_max", -1.0),
                ("safety.state_timeout", -1.0), ("safety.diag_period", math.inf),
                ("control.retract", "never"), ("control.Kp_stance", [1.0, 2.0])])
            out.append(("param", (name, value)))
    return out


def test_fuzzed_setpoints_commands_and_parameters(tmp_path, procs, ros_node):
    """>= 2000 bad inputs: none crashes a node, each one is counted, no NaN anywhere."""
    from geometry_msgs.msg import PointStamped, TwistStamped
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter as RclpyParameter
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    dom = domain(44)
    ctl, sim = start_pair(procs, dom, tmp_path)
    rec = procs("record", ["-p", f"bag:={tmp_path / 'bag'}"], dom, tmp_path / "record.log")
    node, ex = ros_node(dom)
    w = Watch(node, ex)
    qos = QoSProfile(depth=1000)
    pubs = {"speed": node.create_publisher(TwistStamped, cv.TOPIC_CMD_VEL, qos),
            "height": node.create_publisher(Float64, cv.TOPIC_DESIRED_HEIGHT, qos),
            "position": node.create_publisher(PointStamped, cv.TOPIC_DESIRED_POSITION, qos),
            "command": node.create_publisher(JointState, cv.TOPIC_COMMAND, qos)}
    setp = node.create_client(SetParameters, "/controller/set_parameters")
    # (/hopper/command: sim, recorder and this node's own Watch; setpoints: controller and
    # recorder) and the readers' side of those matches, or the first faults sent are lost
    side = ReaderSide(node)
    want = {"controller": {pubs[k].topic_name: 1 for k in ("speed", "height", "position")},
            "sim": {pubs["command"].topic_name: 2}}           # the controller's and ours
    w.until(lambda: len(w.phase) > 500 and setp.service_is_ready() and
            all(p.get_subscription_count() >= (3 if k == "command" else 2)
                for k, p in pubs.items()) and side.has(want), 60, "nodes")
    inputs = bad_inputs(random.Random(20261214), 2200)
    sent = {"controller": 0, "sim": 0}
    for _i, (kind, payload) in enumerate(inputs):
        if kind == "speed":
            m = TwistStamped()
            m.header.frame_id = payload[1]
            m.twist.linear.x = float(payload[0])
            pubs[kind].publish(m)
        elif kind == "height":
            pubs[kind].publish(Float64(data=float(payload)))
        elif kind == "position":
            m = PointStamped()
            m.header.frame_id = payload[1]
            m.point.x = float(payload[0])
            pubs[kind].publish(m)
        elif kind == "command":
            m = JointState(name=[cv.JOINT_HIP, cv.JOINT_LEG_ACTUATOR], position=[0.0, 0.05],
                           effort=[1.0, 0.0])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(max(w.last_js, 0),
                                                                1_000_000_000)
            if payload == "nan_tau":
                m.effort[0] = math.nan
            elif payload == "inf_chi":
                m.position[1] = math.inf
            elif payload == "short":
                m.position = [0.0]
            elif payload == "names":
                m.name = ["hip", "knee"]
            else:
                m.name, m.position, m.effort = [], [], []
            pubs[kind].publish(m)
        else:
            name, value = payload
            p = RclpyParameter(name, value=value).to_parameter_msg()
            fut = setp.call_async(SetParameters.Request(parameters=[Parameter(
                name=p.name, value=p.value)]))
            w.until(fut.done, 5, f"set {name}")
            assert not fut.result().results[0].successful, (name, value)
        sent["sim" if kind == "command" else "controller"] += 1
        # pace: the sim keeps only its 10 newest commands (the newest is what it applies)
        w.spin(0.002 if kind == "command" else 0.0005)
    # a good setpoint last: the run goes on
    pubs["speed"].publish(TwistStamped())

    def counted():
        c = w.diags("controller")
        s = w.diags("sim")
        return c and s and int(c[-1][4]["faults"]) >= sent["controller"] and \
            int(s[-1][4]["bad_commands"]) >= sent["sim"]
    assert spin_until(ex, counted, 10), (sent, w.diags("controller")[-1:], w.diags("sim")[-1:])
    cdiag, sdiag = w.diags("controller")[-1][4], w.diags("sim")[-1][4]
    assert int(cdiag["faults"]) == sent["controller"], cdiag
    assert int(sdiag["bad_commands"]) == sent["sim"], sdiag
    assert sent["controller"] + sent["sim"] >= 2000
    # logged once per burst, not once per input
    log = (tmp_path / "controller.log").read_text()
    assert log.count("[WARN]") < 50
    assert ctl.code is None and sim.code is None and rec.code is None
    n_before = len(w.phase)
    w.spin(0.3)
    assert len(w.phase) > n_before + 100          # still answering
    # Non-finite values reached the recorder only from the fuzzer: it dropped exactly
    # those, so sim and controller published none (and the bag holds none, below).
    nonfinite: dict[str, int] = {}
    for kind, payload in inputs:
        v = {"speed": lambda: payload[0], "height": lambda: payload,
             "position": lambda: payload[0],
             "command": lambda: math.nan if payload in ("nan_tau", "inf_chi") else 0.0,
             "param": lambda: 0.0}[kind]()
        if not math.isfinite(v):
            topic = {"speed": cv.TOPIC_CMD_VEL, "height": cv.TOPIC_DESIRED_HEIGHT,
                     "position": cv.TOPIC_DESIRED_POSITION, "command": cv.TOPIC_COMMAND}[kind]
            topic = cv.resolve(topic)      # the recorder names it as its bag does
            nonfinite[topic] = nonfinite.get(topic, 0) + 1
    w.until(lambda: w.diags("record") and int(w.diags("record")[-1][4]["dropped_nonfinite"])
            >= sum(nonfinite.values()), 10, "the recorder's drop counts")
    rdiag = w.diags("record")[-1][4]
    dropped = {k.split(" ", 1)[1]: int(v) for k, v in rdiag.items()
               if k.startswith("dropped_nonfinite ") and int(v)}
    assert dropped == nonfinite
    launcher.stop({"record": rec}, ["record"], sigint_wait=10.0)
    assert rec.code == 0, (tmp_path / "record.log").read_text()
    n = 0
    for topic, _, msg in bag.read_messages(tmp_path / "bag"):
        n += 1
        assert all_finite(msg), (topic, msg)
    assert n > 1000


def all_finite(msg) -> bool:
    """Every float in a (rosbags) message, recursively."""
    if isinstance(msg, float):
        return math.isfinite(msg)
    if isinstance(msg, np.ndarray):
        return msg.dtype.kind != "f" or bool(np.isfinite(msg).all())
    if isinstance(msg, (list, tuple)):
        return all(all_finite(x) for x in msg)
    if hasattr(msg, "__dataclass_fields__"):
        return all(all_finite(getattr(msg, f)) for f in msg.__dataclass_fields__)
    return True
