"""``hopper bench --ros``: the node suite's timing over real DDS (figures printed, not asserted).

Runs fig10 through ``hopper launch`` (four processes) and prints:

1. realtime (1 kHz wall clock): tick period p50/p99, lateness, catch-up ticks,
   sim -> controller -> sim round trip p50/p99, commands that came too late
   for the next tick, CPU per node, messages recorded against published;
2. lockstep: real-time factor and round trip, in PAIRS runs each followed by its
   DDS floor: the same exchange with nothing but DDS (``ddsfloor``), the most
   lockstep could reach here; lockstep's speed as a share of the floor of its own
   topology is the median pair's.  The median step of each against the other's
   splits what lockstep adds per step: the nodes' own work (in a typical step) and
   the slow steps (on two cores, the three processes contending for them);
3. lockstep with ``--rt-priority`` (every node at SCHED_RR) in RR_PAIRS runs before
   the first RR_PAIRS of those pairs, each followed by its floor at the same priority,
   and its speed against theirs;
4. the floors of other topologies, and lockstep without a recorder beside the
   floor without one (what recording costs); the nodes' step in one process, no
   transport, against the floor's eight publishes (``node_step``): their own Python;
5. lockstep with each executor (``HOPPER_EXECUTOR`` = events | single | multi), and
   whether its bag is complete: the sim keeps pace with the recorder, so a recorder
   that cannot keep up shows as a slow run, not as a short bag.

Node output goes to the temporary directory (removed afterwards).

CPU per node is rusage of the process minus that of a 0.1 s run (imports,
numba cache loading, discovery; after a first such run that fills numba's cache),
divided by the run's wall time; below 0.5 % it is printed as "<1%" (the start-up
estimate's noise made a node that only waits negative).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import tempfile
from pathlib import Path

from rosbags.rosbag2 import Reader

from hopper_sim.app import node_step
from hopper_sim.app.ddsfloor import measure, measure_steps
from hopper_sim.app.launcher import launch
from hopper_sim.app.system import RECORDER_NICE

#: the ddsfloor topology of the suite in lockstep (sim -> controller, its two answers:
#: the command and the phase, a recorder)
SUITE_FLOOR = "the suite's 6 + command + phase, with a recorder process"
SUITE_ANSWERS = 2
PAIRS = 5            # lockstep runs, each followed by a floor run
PAIR_S = 10.0        # sim time of each of those lockstep runs [s]
RR_PAIRS = 3         # lockstep --rt-priority runs, each followed by its floor at that priority
FLOOR_STEPS = 5000


def share(rtf: float, floor_rtf: float) -> str:
    """Lockstep speed as a share of the DDS floor: "55 %" (speeds, i.e. floor time / time)."""
    return f"{100 * rtf / floor_rtf:.0f} %"


def _counts(path: Path) -> dict[str, int]:
    with Reader(path) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def _run(tmp: Path, name: str, mode: str, duration: float, env: dict | None = None,
         rt_priority: int | None = None, record: bool = True):
    saved = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        logs = tmp / f"{name}_logs"
        logs.mkdir()
        res = launch("fig10", str(tmp / name) if record else "", mode=mode, duration=duration,
                     quiet=True,
                     timeout=60 + 10 * duration, log_dir=str(logs), rt_priority=rt_priority)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if res.code != 0:
        tails = "\n".join(f"--- {f.name}\n" + "\n".join(f.read_text().splitlines()[-5:])
                          for f in sorted(logs.glob("*.log")))
        raise RuntimeError(f"{name}: {res.message}\n{tails}")
    return res, _counts(tmp / name) if record else {}


def _cpu_line(res, base, wall: float) -> str:
    parts = []
    for n in res.nodes:                 # the suite's processes, as hopper launch ran them
        share = 100 * (res.nodes[n].cpu_s - base.nodes[n].cpu_s) / wall
        # a node that only waits (teleop in lockstep) can use less than its start-up
        # estimate from the short run: below the estimate's noise, not negative
        parts.append(f"{n} {share:.0f}%" if share >= 0.5 else f"{n} <1%")
    return ", ".join(parts)


def rr_pair(tmp: Path, i: int, prio: int) -> tuple[float, float]:
    """Lockstep with ``--rt-priority`` (all four nodes at SCHED_RR), then its floor at the
    same priority -- a floor of the default scheduling would credit the priority to the
    nodes.  Returns (lockstep rtf, its share of that floor)."""
    res, counts = _run(tmp, f"lockstep_rr{i}", "lockstep", PAIR_S, rt_priority=prio)
    st = res.sim_stats
    floor_s, floor_median = measure_steps(3, FLOOR_STEPS, True, 3, SUITE_ANSWERS,
                                          rt_priority=prio)
    floor_rtf = 1e-3 / floor_s
    print(f"lockstep --rt-priority {prio} {PAIR_S:g} s, pair {i + 1} of {RR_PAIRS}: "
          f"{st['rtf']:.2f}x real time; bag {counts.get('/joint_states', 0)} of "
          f"{st['states']} states, {counts.get('/hopper/command', 0)} commands; then the "
          f"floor at SCHED_RR {prio}: {floor_rtf:.2f}x -> {share(st['rtf'], floor_rtf)}; "
          f"median step {st['period']['p50_ms'] * 1e3:.0f} us against the floor's "
          f"{floor_median * 1e6:.0f} us", flush=True)
    return st["rtf"], st["rtf"] / floor_rtf


def main(duration: float = 20.0, executors: bool = True) -> int:
    from hopper_sim.app.launcher import default_rt_priority
    prio = default_rt_priority()
    print(f"hopper bench --ros (fig10 through 4 processes, {os.cpu_count()} cores, "
          f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', 42)}, SCHED_RR priority of sim "
          f"and controller {prio or 'off (not permitted)'})", flush=True)
    with tempfile.TemporaryDirectory(prefix="hopper_bench_") as d:
        tmp = Path(d)
        # twice: the first may compile what numba has not cached (seconds of the
        # sim's CPU), which made the realtime CPU shares negative
        _run(tmp, "warm", "lockstep", 0.1)
        base, _ = _run(tmp, "base", "lockstep", 0.1)
        res, counts = _run(tmp, "realtime", "realtime", duration)
        st = res.sim_stats
        p, r, late = st["period"], st["rtt"], st["late"]
        print(f"realtime {duration:g} s: {st['states']} states in {st['wall_s']:.2f} s wall")
        print(f"  tick period p50 {p['p50_ms']:.3f} ms, p99 {p['p99_ms']:.3f} ms, max "
              f"{p['max_ms']:.2f} ms (target p99 <= 1.5 ms); lateness p99 "
              f"{late['p99_ms']:.2f} ms; {st['catchup_ticks']} ticks caught up")
        print(f"  round trip sim -> controller -> sim p50 {r['p50_ms']:.3f} ms, p99 "
              f"{r['p99_ms']:.3f} ms (target p99 <= 2 ms); {st['stale_commands']} ticks "
              f"({100 * st['stale_commands'] / max(st['states'], 1):.1f} %) stepped with the "
              f"previous command")
        print(f"  CPU per node (share of one core): {_cpu_line(res, base, st['wall_s'])}")
        n = st["states"]
        sensed = ("/joint_states", "/odom", "/hopper/contact", "/hopper/foot",
                  "/hopper/foot/wrench")
        lost = {t: n - counts.get(t, 0) for t in sensed}
        print(f"  dropped: states published {n}, missing from the bag "
              + ", ".join(f"{t} {k}" for t, k in lost.items())
              + f"; commands recorded {counts.get('/hopper/command', 0)} of {n} states")
        # lockstep against its floor in interleaved pairs: this machine's speed drifts
        # by tens of percent within minutes (two floor runs a minute apart: 1.60x, 1.99x)
        pairs = []    # (lockstep rtf, floor rtf, lockstep median step, floor's) [s]
        without_phase = []   # lockstep rtf / the floor's without the phase message
        niced = []           # lockstep rtf / the floor's with its listener at RECORDER_NICE
        rr = []       # (rtf, share of its floor) of lockstep --rt-priority, interleaved
        for i in range(PAIRS):
            if prio and i < RR_PAIRS:
                rr.append(rr_pair(tmp, i, prio))
            res, counts = _run(tmp, f"lockstep{i}", "lockstep", PAIR_S)
            st = res.sim_stats
            floor_s, floor_median = measure_steps(3, FLOOR_STEPS, True, 3, SUITE_ANSWERS)
            floor_rtf = 1e-3 / floor_s
            # the floor as it was measured until 2026-12-24: without the phase message
            one_rtf = 1e-3 / measure(3, FLOOR_STEPS, True, 3, 1)
            without_phase.append(st["rtf"] / one_rtf)
            # the floor whose listener yields the cores as the suite's recorder does.  One
            # such floor in eight stalled for its whole 120 s on 2026-12-25 (its state
            # process, not the suite): a line of the report, not the end of it
            try:
                niced_rtf = 1e-3 / measure_steps(3, FLOOR_STEPS, True, 3, SUITE_ANSWERS,
                                                 listener_nice=RECORDER_NICE)[0]
                niced.append(st["rtf"] / niced_rtf)
                niced_line = f"{niced_rtf:.2f}x -> {share(st['rtf'], niced_rtf)}"
            except (subprocess.SubprocessError, RuntimeError, ValueError) as exc:
                niced_line = f"did not finish ({type(exc).__name__})"
            pairs.append((st["rtf"], floor_rtf, st["period"]["p50_ms"] * 1e-3, floor_median))
            print(f"lockstep {PAIR_S:g} s, pair {i + 1} of {PAIRS}: {st['wall_s']:.2f} s wall, "
                  f"{st['rtf']:.2f}x real time (target >= 3x); round trip p50 "
                  f"{st['rtt']['p50_ms']:.3f} ms, p99 {st['rtt']['p99_ms']:.3f} ms; bag "
                  f"{counts.get('/joint_states', 0)} of {st['states']} states; CPU "
                  f"{_cpu_line(res, base, st['wall_s'])}; then the floor ({SUITE_FLOOR}): "
                  f"{floor_rtf:.2f}x -> {share(st['rtf'], floor_rtf)}; median step "
                  f"{st['period']['p50_ms'] * 1e3:.0f} us against the floor's "
                  f"{floor_median * 1e6:.0f} us; against the floor without the phase "
                  f"message: {one_rtf:.2f}x -> {share(st['rtf'], one_rtf)}; against the "
                  f"floor with its listener at nice {RECORDER_NICE}: {niced_line}; the sim "
                  f"waited for the recorder "
                  f"{st.get('recorder_waits', 0)} times", flush=True)
        shares = [rtf / floor for rtf, floor, _, _ in pairs]
        lockstep_rtf, floor_rtf, typical, floor_typical = \
            pairs[sorted(range(PAIRS), key=shares.__getitem__)[PAIRS // 2]]
        if rr:
            rr_rtf = statistics.median(r for r, _ in rr)
            default = statistics.median(rtf for rtf, _, _, _ in pairs[:len(rr)])
            print(f"lockstep --rt-priority {prio}: {rr_rtf:.2f}x real time, "
                  f"{rr_rtf / default:.2f}x the default's {default:.2f}x (medians of the "
                  f"{len(rr)} interleaved runs each); "
                  f"{100 * statistics.median(x for _, x in rr):.0f} % of its own floor "
                  f"(median of {len(rr)} pairs: "
                  f"{', '.join(f'{100 * x:.0f} %' for _, x in rr)})", flush=True)
        else:
            print("lockstep --rt-priority: SCHED_RR not permitted here, skipped")
        print("DDS floor of lockstep (bare exchange, no physics, controller or conversion; "
              "hopper_sim.app.ddsfloor), other topologies:")
        for label, n, listener, extra in (
                ("1 message per step, 2 processes", 1, False, 0),
                ("3 messages (the controller's inputs), 2 processes", 3, False, 0),
                ("one combined state message + the suite's 6, with a recorder", 1, True, 6)):
            s = measure(n, FLOOR_STEPS, listener, extra)
            print(f"  {label}: {s * 1e6:.0f} us/step = {1e-3 / s:.2f}x real time", flush=True)
        # what the recorder costs: the suite without it beside the floor without a listener
        bare = 1e-3 / measure(3, FLOOR_STEPS, False, 3, SUITE_ANSWERS)
        res, _ = _run(tmp, "lockstep_unrecorded", "lockstep", PAIR_S, record=False)
        rtf = res.sim_stats["rtf"]
        print(f"  the suite's 6 + command + phase, no recorder: {bare:.2f}x real time; lockstep "
              f"without a recorder next: {rtf:.2f}x, {share(rtf, bare)} of it", flush=True)
        print(f"lockstep at {share(lockstep_rtf, floor_rtf)} of the DDS floor of its topology "
              f"(median of {PAIRS} interleaved pairs: "
              f"{', '.join(f'{100 * x:.0f} %' for x in shares)}; {lockstep_rtf:.2f}x of "
              f"{floor_rtf:.2f}x real time; target >= 80 %): it adds "
              f"{1e6 * (1e-3 / lockstep_rtf - 1e-3 / floor_rtf):.0f} us per step; against "
              f"the floor without the phase message (as measured until 2026-12-24): "
              f"{100 * statistics.median(without_phase):.0f} %; against the floor whose "
              f"listener is at nice {RECORDER_NICE} as the recorder is: "
              + (f"{100 * statistics.median(niced):.0f} % "
                 f"({', '.join(f'{100 * x:.0f} %' for x in niced)})" if niced else
                 "none finished"), flush=True)
        print(f"  of which the nodes' own work in a typical step (median step "
              f"{typical * 1e6:.0f} us against the floor's {floor_typical * 1e6:.0f} us, "
              f"{share(floor_typical, typical)}): {1e6 * (typical - floor_typical):.0f} us; "
              f"the rest is the slow steps", flush=True)
        # the same without the two cores' scheduling: the nodes' Python, to a microsecond
        try:
            print("  " + node_step.report(node_step.run_isolated()), flush=True)
        except (subprocess.SubprocessError, OSError, ValueError) as exc:
            print(f"  the nodes' step in one process: did not finish ({exc})", flush=True)
        if executors:
            # without real-time priority (MultiThreadedExecutor's workers would starve under it);
            # MultiThreadedExecutor manages a few dozen ticks/s here: a short run is enough
            print("executors (lockstep, no real-time priority):")
            for kind, secs in (("events", 3.0), ("single", 3.0), ("multi", 0.2)):
                try:
                    res, counts = _run(tmp, f"ex_{kind}", "lockstep", secs,
                                       {"HOPPER_EXECUTOR": kind}, rt_priority=0)
                except RuntimeError as exc:
                    # a comparison, not the suite's executor: a run that did not finish
                    # is a line of the report (MultiThreadedExecutor once managed 124
                    # of 200 ticks in 57 s here), not the end of it
                    print(f"  {kind:<6}: did not finish ({str(exc).splitlines()[0]})",
                          flush=True)
                    continue
                st = res.sim_stats
                print(f"  {kind:<6}: {st['rtf']:.2f}x real time "
                      f"({share(st['rtf'], floor_rtf)} of the floor), round trip p50 "
                      f"{st['rtt']['p50_ms']:.3f} ms, p99 {st['rtt']['p99_ms']:.3f} ms; bag "
                      f"{counts.get('/joint_states', 0)} of {st['states']} states, the sim "
                      f"waited for the recorder {st.get('recorder_waits', 0)} times",
                      flush=True)
    return 0
