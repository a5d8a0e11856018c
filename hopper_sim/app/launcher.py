"""``hopper launch SCENARIO --bag OUT``: the four nodes as separate processes, no ros2 launch.

Starts the node suite of hopper_sim.app.system (record, controller, sim and
teleop in script mode, with the parameters ros2 launch gives them too) as
``python -m hopper_sim.app.cli <node> --ros-args ...``, each in its own process
group, with ROS_DOMAIN_ID (``--domain-id``, else $ROS_DOMAIN_ID, else 42) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (unless set).  The sim starts paused;
teleop releases it once every link is matched, so the bag holds the run from
t = 0.  In lockstep, teleop runs with ``sync:=true``: the run is deterministic
and reproduces ``hopper run`` tick for tick.  When sim and teleop have
finished, controller and record get SIGINT (then SIGTERM, then SIGKILL after
timeouts); a node that fails, or a run that overruns ``--timeout``, stops them
all and the exit code is 1.  Children are stopped however the launcher ends
(SIGINT/SIGTERM handled; on SIGKILL the kernel sends them SIGTERM: PDEATHSIG).

In realtime, the sim's and the controller's threads (executor and DDS) run
SCHED_FIFO (``--rt-priority``, default 20 where permitted): on 2 cores that shortens
the tick period's p99 and, with the DDS threads included, the round trip's
(``hopper bench --ros`` measures both).  Not in lockstep: there nothing is paced,
and two FIFO threads trading the CPU as fast as they can starve the recorder.
The recorder takes its queues every 10 ms; teleop runs at nice 10.

``--set k=v`` overrides like ``hopper run``; the launcher writes the resolved
scenario (overrides merged into its ``set:``, ``params`` made absolute) to a
temporary directory and hands it to every node with the scenario's params file.
"""
from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from subprocess import Popen
from typing import Any

import yaml

from hopper_sim.app import system

DEFAULT_DOMAIN_ID = 42
#: the largest ROS_DOMAIN_ID (ROS 2 "Domain ID" docs: 0-232; above, the DDS ports overflow)
MAX_DOMAIN_ID = 232
#: sched_get_priority_max(SCHED_FIFO) on Linux
MAX_RT_PRIORITY = 99


@dataclass
class Child:
    name: str
    proc: Popen
    code: int | None = None
    cpu_s: float = 0.0
    started: float = field(default_factory=time.monotonic)
    wall_s: float = 0.0


@dataclass
class LaunchResult:
    code: int
    message: str
    nodes: dict[str, Child]
    sim_stats: dict[str, Any]
    wall_s: float


def _child_setup(nice: int = 0):
    def setup() -> None:
        """In the child: own process group; SIGTERM when the launcher dies; nice."""
        _pdeathsig()
        if nice:
            os.nice(nice)
    return setup


def _pdeathsig() -> None:
    """In the child: own process group; SIGTERM when the launcher dies."""
    os.setpgrp()
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def resolved_scenario(name: str, sets: dict[str, Any], duration: float | None,
                      out_dir: Path) -> tuple[Path, Path, Any]:
    """Write the scenario with overrides merged; returns (scenario file, params file, Scenario)."""
    from hopper_sim.run.scenario import load, params_path, resolve
    load(name, sets)  # validate with the user's names and lines
    path = resolve(name)
    from hopper_sim.model import yamlio
    doc = yamlio.load(path.read_text(), str(path)) or {}   # the numbers load() read
    sc = dict(doc["scenario"]) if "scenario" in doc else {}
    pf = params_path(path)
    sc["params"] = str(pf)
    sc["set"] = {**(sc.get("set") or {}), **sets}
    if duration is not None:
        sc["duration"] = float(duration)
        sc["schedule"] = [e for e in sc.get("schedule") or [] if e.get("t", 0) <= duration]
    out = out_dir / f"{path.stem}.yaml"
    out.write_text(yaml.safe_dump({"scenario": sc}, sort_keys=False))
    return out, pf, load(out)


def launch_args(sc_file: Path, pf: Path, sc, bag: str, mode: str, storage: str,
                stats_file: str, rt_priority: int = 0) -> system.LaunchArgs:
    """The suite's arguments for a resolved scenario (``$HOPPER_SIM_TIME_NODES``: a
    comma-separated list of nodes to give use_sim_time, for comparisons)."""
    sim_time = tuple(n for n in os.environ.get("HOPPER_SIM_TIME_NODES", "").split(",") if n)
    return system.LaunchArgs(scenario=str(sc_file), mode=mode, bag=bag, storage=storage,
                             params_file=str(pf), duration=float(sc.duration),
                             rt_priority=rt_priority, stats_file=stats_file,
                             sim_time_nodes=sim_time)


def ros_arg(value: Any) -> str:
    """A parameter value as ``-p name:=VALUE`` needs it (parsed as YAML by rcl)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"a parameter value must be finite, got {value}")
        # "1e-05" is a string to YAML 1.1: give every float its point ("1.0e-05")
        mantissa, e, exponent = repr(value).partition("e")
        return (mantissa if "." in mantissa else mantissa + ".0") + e + exponent
    text = str(value)
    # a string YAML would read as something else ("", "true", "1.5", "~"): quote it
    return text if text and yaml.safe_load(text) == text else json.dumps(text)


def node_commands(args: system.LaunchArgs,
                  python: str = sys.executable) -> dict[str, list[str]]:
    """name -> argv of each node of the suite, in start order."""
    out = {}
    for spec in system.nodes(args):
        cmd = [python, "-m", "hopper_sim.app.cli", spec.executable, "--ros-args"]
        if spec.params_file:
            cmd += ["--params-file", spec.params_file]
        for name, value in spec.params.items():
            cmd += ["-p", f"{name}:={ros_arg(value)}"]
        out[spec.name] = cmd
    return out


def default_rt_priority(priority: int = 20) -> int:
    """SCHED_FIFO priority for the sim's and controller's threads if we may use it, else 0."""
    import resource
    try:
        soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    except (AttributeError, OSError):
        return 0
    allowed = os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority
    return priority if allowed else 0


def ros_env(domain_id: int | None) -> dict[str, str]:
    env = dict(os.environ)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN_ID))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def stop(children: dict[str, Child], names, sigint_wait: float = 10.0,
         sigterm_wait: float = 3.0) -> None:
    """SIGINT, then SIGTERM, then SIGKILL (each to the child's process group)."""
    for sig, wait in ((signal.SIGINT, sigint_wait), (signal.SIGTERM, sigterm_wait),
                      (signal.SIGKILL, 5.0)):
        alive = [children[n] for n in names if n in children and children[n].code is None]
        if not alive:
            return
        for ch in alive:
            try:
                os.killpg(ch.proc.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(ch.code is None for ch in alive):
            reap(children)
            time.sleep(0.02)


def reap(children: dict[str, Child]) -> None:
    for ch in children.values():
        if ch.code is None:
            try:
                pid, status, ru = os.wait4(ch.proc.pid, os.WNOHANG)
            except ChildProcessError:
                ch.code = ch.proc.returncode if ch.proc.returncode is not None else -1
                continue
            if pid:
                ch.code = os.waitstatus_to_exitcode(status)
                ch.proc.returncode = ch.code
                ch.cpu_s = ru.ru_utime + ru.ru_stime
                ch.wall_s = time.monotonic() - ch.started


class _Interrupted(Exception):
    pass


def launch(scenario: str, bag: str, mode: str = "lockstep", sets: dict[str, Any] | None = None,
           duration: float | None = None, domain_id: int | None = None, storage: str = "mcap",
           timeout: float | None = None, log_dir: str | None = None,
           extra_args: dict[str, list[str]] | None = None, quiet: bool = False,
           grace: float = 0.5, rt_priority: int | None = None) -> LaunchResult:
    """Run one scenario through the node suite; never leaves a child behind."""
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be lockstep or realtime, got {mode!r}")
    if Path(bag).exists():
        raise ValueError(f"{bag} exists; the bag must be a new directory")
    say = (lambda *a: None) if quiet else (lambda *a: print("hopper launch:", *a, flush=True))
    work = Path(tempfile.mkdtemp(prefix="hopper_launch_"))
    try:
        sc_file, pf, sc = resolved_scenario(scenario, dict(sets or {}), duration, work)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    stats_file = str(work / "sim_stats.json")
    if rt_priority is None:  # realtime only: in lockstep it would starve the recorder
        rt_priority = int(os.environ.get(
            "HOPPER_RT_PRIORITY", default_rt_priority() if mode == "realtime" else 0))
    args = launch_args(sc_file, pf, sc, str(Path(bag).resolve()), mode, storage, stats_file,
                       rt_priority)
    nice = {spec.name: spec.nice for spec in system.nodes(args)}
    cmds = node_commands(args)
    for name, extra in (extra_args or {}).items():
        cmds[name] += extra
    env = ros_env(domain_id)
    timeout = timeout or max(60.0, 3.0 * sc.duration + 60.0)
    children: dict[str, Child] = {}
    code, message = 1, ""
    sim_done = None

    def interrupted(signum, _frame):
        raise _Interrupted(signal.Signals(signum).name)

    old = {s: signal.signal(s, interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        say(f"{sc.name} ({sc.duration:g} s, {mode}) -> {bag}, ROS_DOMAIN_ID="
            f"{env['ROS_DOMAIN_ID']}")
        for name in cmds:
            out = open(Path(log_dir) / f"{name}.log", "w") if log_dir else None
            children[name] = Child(name, Popen(cmds[name], env=env, stdout=out, stderr=out,
                                               stdin=__import__("subprocess").DEVNULL,
                                               preexec_fn=_child_setup(nice[name])))
            if out:
                out.close()
        while True:
            reap(children)
            failed = [ch for ch in children.values() if ch.code not in (None, 0)]
            if failed:
                message = ", ".join(f"{ch.name} exited with {ch.code}" for ch in failed)
                break
            if children["sim"].code == 0 and children["teleop"].code == 0:
                code, message = 0, "scenario finished"
                break
            if children["sim"].code == 0 and sim_done is None:
                sim_done = time.monotonic()
            if sim_done is not None and time.monotonic() - sim_done > 5.0:
                # the sim has run the whole scenario; teleop missed its last /clock
                stop(children, ("teleop",))
                code, message = 0, "scenario finished (teleop stopped after the sim)"
                break
            if any(children[n].code == 0 for n in ("record", "controller")):
                message = "a node quit early: " + ", ".join(
                    n for n in ("record", "controller") if children[n].code == 0)
                break
            if time.monotonic() - t0 > timeout:
                message = f"timeout after {timeout:g} s"
                break
            time.sleep(0.05)
        if code == 0:
            time.sleep(grace)  # let the last messages reach the recorder
    except _Interrupted as exc:
        code, message = 130, f"interrupted ({exc})"
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        try:
            stop(children, ("teleop", "sim", "controller", "record"))
        finally:
            for s, h in old.items():
                signal.signal(s, h)
    if code == 0 and any(ch.code != 0 for ch in children.values()):
        code = 1
        message = ", ".join(f"{ch.name} exited with {ch.code}" for ch in children.values()
                            if ch.code != 0)
    stats = {}
    if Path(stats_file).exists():
        stats = json.loads(Path(stats_file).read_text())
    shutil.rmtree(work, ignore_errors=True)
    wall = time.monotonic() - t0
    for ch in children.values():
        say(f"  {ch.name:<10} exit {ch.code}, cpu {ch.cpu_s:.2f} s")
    say(f"{message} in {wall:.1f} s" + (f"; {stats.get('states')} states, "
                                        f"{stats.get('rtf', 0):.2f}x real time" if stats else ""))
    return LaunchResult(code, message, children, stats, wall)


def add_parser(sub) -> None:
    p = sub.add_parser("launch", help="run a scenario through the ROS 2 nodes (separate "
                       "processes) into a bag", description=__doc__,
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name (fig10) or file")
    p.add_argument("--bag", required=True, help="output rosbag2 directory (must not exist)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[])
    p.add_argument("--duration", type=float, help="override the scenario duration [s]")
    p.add_argument("--domain-id", type=int, help=f"ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID "
                   f"or {DEFAULT_DOMAIN_ID})")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--timeout", type=float, help="wall-clock limit [s]")
    p.add_argument("--log-dir", help="write each node's output to DIR/<node>.log")
    p.add_argument("--rt-priority", type=int, help="SCHED_FIFO priority of the sim's and the "
                   "controller's executor threads (default: realtime 20 where permitted, "
                   "lockstep 0; 0: off)")
    p.add_argument("--analyze", action="store_true",
                   help="then analyse the bag into plots and metrics (hopper analyze)")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    from hopper_sim.app import errors
    from hopper_sim.app.args import analyze_after, parse_sets
    from hopper_sim.app.errors import UsageError
    from hopper_sim.run.scenario import load
    # every check before a node starts
    sets = parse_sets(args.set)
    errors.duration(args.duration)
    errors.new_path(args.bag, "--bag")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise UsageError(f"--domain-id {args.domain_id}: ROS_DOMAIN_ID must be in [0, "
                         f"{MAX_DOMAIN_ID}]", "e.g. --domain-id 42")
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout {args.timeout:g}: must be a positive number of seconds",
                         "e.g. --timeout 120, or leave it out")
    if args.rt_priority is not None and not 0 <= args.rt_priority <= MAX_RT_PRIORITY:
        raise UsageError(f"--rt-priority {args.rt_priority}: SCHED_FIFO priorities are 1 to "
                         f"{MAX_RT_PRIORITY} (0: off)", "e.g. --rt-priority 20")
    if args.log_dir is not None:
        errors.output_dir(args.log_dir, "--log-dir")
    load(args.scenario, sets)   # a bad scenario or --set: its one line, no node started
    if args.log_dir is not None:
        Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    res = launch(args.scenario, args.bag, args.mode, sets, args.duration,
                 args.domain_id, args.storage, args.timeout, args.log_dir,
                 rt_priority=args.rt_priority)
    if res.code == 0 and args.analyze:
        return analyze_after(args.bag, quiet=False)
    return res.code
