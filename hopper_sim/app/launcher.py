"""``hopper launch [SCENARIO]``: the node suite as separate processes, no ros2 launch.

Starts the node suite of hopper_sim.app.system (record, controller, sim and
teleop in script mode, with the parameters ros2 launch gives them too) as
``python -m hopper_sim.app.cli <node> --ros-args ...``, each in its own process
group.  With a scenario, the sim starts paused; teleop releases it once every
link is matched, so the bag holds the run from t = 0.  In lockstep, teleop runs
with ``sync:=true``: the run is deterministic and reproduces ``hopper run`` tick
for tick.  When sim and teleop have finished, the controller gets SIGINT, then the
recorder once the controller has gone (its drain waits for the recorder's acks), each
(then SIGTERM, then SIGKILL after timeouts); a node that fails, or a run that
overruns ``--timeout``, stops them all and the exit code is 1.  Children are
stopped however the launcher ends (SIGINT/SIGTERM handled; on SIGKILL the kernel
sends them SIGTERM: PDEATHSIG).

Without a scenario the run is open-ended (realtime): the sim hops in place until
Ctrl-C; steer it with ``ros2 topic pub``, or ``hopper teleop`` (the keyboard) in
another terminal.  ``--interactive`` runs that keyboard teleop here, in the
foreground: its quit key (q) ends the run.

``--namespace NS`` puts every node in NS (topics /NS/odom, ...); a namespace in
which a node of the suite already runs on the domain is refused before anything
starts.  Two suites in two namespaces share a domain.

Domain: ``--domain-id``, else $ROS_DOMAIN_ID, else 42 -- an isolated default for
demos and tests -- with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set.  The
launcher prints the domain and the ``export`` line that joins it from another
shell.  (The launch file sets neither: it runs in the user's environment.)

In realtime, the sim's and the controller's threads (executor and DDS) run at a
real-time priority, SCHED_RR (``--rt-priority``, default 20 where permitted; why
not FIFO: ``spin.set_rt_priority``): on 2 cores that shortens the tick period's
p99 and, with the DDS threads included, the round trip's (``hopper bench --ros``
measures both).  Not by default in lockstep, where nothing is paced: there
``--rt-priority`` puts every node at that priority, the recorder and teleop too
(the chain alone, trading the CPU as fast as it can, starved the recorder), and
lockstep runs ~1.5x as fast (``hopper bench --ros``).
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
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from subprocess import Popen
from typing import Any

import yaml

from hopper_sim.app import system
from hopper_sim.model import conventions as cv

DEFAULT_DOMAIN_ID = 42
#: what another shell needs to reach the nodes
JOIN_VARS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
#: the largest ROS_DOMAIN_ID (ROS 2 "Domain ID" docs: 0-232; above, the DDS ports overflow)
MAX_DOMAIN_ID = 232
#: sched_get_priority_max(SCHED_RR) on Linux
MAX_RT_PRIORITY = 99


@dataclass
class Child:
    name: str
    proc: Popen
    code: int | None = None
    cpu_s: float = 0.0
    started: float = field(default_factory=time.monotonic)
    wall_s: float = 0.0
    #: in a process group of its own (signalled as a group); the foreground keyboard
    #: teleop is not: it stays in the terminal's group to read the keyboard
    own_group: bool = True
    #: it outlived SIGINT and SIGTERM: what its threads were doing (hung_report)
    hung: str = ""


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


def launch_args(sc_file: Path | None, pf: Path, sc, bag: str, mode: str, storage: str,
                stats_file: str, rt_priority: int = 0, namespace: str = "",
                duration: float = 0.0) -> system.LaunchArgs:
    """The suite's arguments for a resolved scenario (None: an open-ended run;
    ``$HOPPER_SIM_TIME_NODES``: a comma-separated list of nodes to give use_sim_time,
    for comparisons)."""
    sim_time = tuple(n for n in os.environ.get("HOPPER_SIM_TIME_NODES", "").split(",") if n)
    return system.LaunchArgs(scenario=str(sc_file) if sc_file else "", mode=mode, bag=bag,
                             storage=storage, params_file=str(pf),
                             duration=float(sc.duration) if sc is not None else duration,
                             rt_priority=rt_priority, stats_file=stats_file,
                             namespace=namespace, sim_time_nodes=sim_time)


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


def node_command(spec: system.NodeSpec, python: str = sys.executable) -> list[str]:
    """argv of one node: its namespace and remaps, params file, then parameters."""
    cmd = [python, "-m", "hopper_sim.app.cli", spec.executable, "--ros-args"]
    if spec.namespace != "/":
        cmd += ["-r", f"__ns:={spec.namespace}"]
    for src, dst in spec.remappings:
        cmd += ["-r", f"{src}:={dst}"]
    if spec.params_file:
        cmd += ["--params-file", spec.params_file]
    for name, value in spec.params.items():
        cmd += ["-p", f"{name}:={ros_arg(value)}"]
    return cmd


def node_commands(args: system.LaunchArgs,
                  python: str = sys.executable) -> dict[str, list[str]]:
    """name -> argv of each node of the suite, in start order."""
    return {spec.name: node_command(spec, python) for spec in system.nodes(args)}


def default_rt_priority(priority: int = 20) -> int:
    """SCHED_RR priority for the sim's and controller's threads if we may use it, else 0."""
    import resource
    try:
        soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    except (AttributeError, OSError):
        return 0
    allowed = os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority
    return priority if allowed else 0


def ros_env(domain_id: int | None) -> dict[str, str]:
    """The environment of the suite's processes: the caller's, with an isolated domain
    and the suite's Fast DDS profile (config/fastdds.xml) where the caller has not
    chosen them (README "hopper launch")."""
    env = dict(os.environ)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN_ID))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    profile = Path(system.dds_profile_file())
    if not any(env.get(v) for v in system.DDS_PROFILE_CHOSEN) and \
            not Path(system.DDS_CWD_PROFILE).exists() and profile.is_file():
        env[system.DDS_PROFILE_VAR] = str(profile)
    return env


def join_hint(env: Mapping[str, str]) -> str:
    """The shell line that puts another terminal on the nodes' domain."""
    return ("export " + " ".join(f"{k}={env[k]}" for k in JOIN_VARS if k in env))


class NamespaceTaken(ValueError):
    """A node of the suite already runs in the namespace, on the domain."""


def check_namespace(env: Mapping[str, str], namespace: str, names,
                    window: float | None = None) -> None:
    """Raise NamespaceTaken if a node called one of ``names`` runs in ``namespace``
    on the domain of ``env`` (hopper_sim.ros.graph, in a process of its own)."""
    cmd = [sys.executable, "-m", "hopper_sim.ros.graph", namespace]
    if window is not None:
        cmd.append(str(window))
    try:
        out = subprocess.run(cmd, env=dict(env), capture_output=True, text=True, timeout=60,
                             preexec_fn=_pdeathsig)
    except subprocess.TimeoutExpired:
        raise RuntimeError("the namespace probe (hopper_sim.ros.graph) did not finish in "
                           "60 s") from None
    if out.returncode != 0:
        raise RuntimeError(f"the namespace probe failed (exit {out.returncode}): "
                           f"{out.stderr.strip()[-500:]}")
    taken = sorted(set(out.stdout.split()) & set(names))
    if taken:
        where = "the root namespace" if namespace == "/" else f"namespace {namespace}"
        raise NamespaceTaken(
            f"{where} is taken on ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID')}: "
            f"{', '.join(namespace.rstrip('/') + '/' + n for n in taken)} already "
            "running; stop it, or give another --namespace (or --domain-id)")


def stop(children: dict[str, Child], names, sigint_wait: float = 10.0,
         sigterm_wait: float = 3.0, log_dir: str | None = None) -> None:
    """SIGINT, then SIGTERM, then SIGKILL (each to the child's process group); a child
    that outlives SIGTERM gets a ``hung_report`` first."""
    for sig, wait in ((signal.SIGINT, sigint_wait), (signal.SIGTERM, sigterm_wait),
                      (signal.SIGKILL, 5.0)):
        alive = [children[n] for n in names if n in children and children[n].code is None]
        if not alive:
            return
        for ch in alive:
            if sig == signal.SIGKILL:
                ch.hung = hung_report(ch.proc.pid, Path(log_dir) / f"{ch.name}.hung.txt"
                                      if log_dir else None)
            try:
                (os.killpg if ch.own_group else os.kill)(ch.proc.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(ch.code is None for ch in alive):
            reap(children)
            time.sleep(0.02)


def hung_report(pid: int, stacks: Path | None = None) -> str:
    """One line on a process deaf to SIGINT and SIGTERM: its threads, the running ones
    (a spin) first, each with its CPU time and kernel wait channel; with ``stacks``
    and gdb on PATH, every thread's native stack goes to that file.

    A Python node that ignores both signals is stuck in native code (its handlers
    run between bytecodes): this says where, which a log of the node cannot.
    """
    tick = os.sysconf("SC_CLK_TCK")
    threads = []
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError as exc:
        return f"no /proc/{pid}: {exc}"
    for tid in tids:
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            wchan = Path(f"/proc/{pid}/task/{tid}/wchan").read_text().strip() or "-"
        except OSError:       # the thread has just ended
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        state, cpu = fields[0], (int(fields[11]) + int(fields[12])) / tick
        threads.append((state != "R", -cpu, f"{comm}[{tid}] {state} {cpu:.1f} s {wchan}", tid))
    threads.sort()
    gdb = shutil.which("gdb")
    frames: dict[str, str] = {}
    where = ""
    if stacks is not None and gdb:
        try:
            out = subprocess.run([gdb, "-p", str(pid), "-batch", "-ex",
                                  "thread apply all bt 25"], capture_output=True, text=True,
                                 timeout=30)
            stacks.write_text(out.stdout + out.stderr)
            frames = _innermost_frames(out.stdout)
            where = f"; stacks: {stacks}"
        except (OSError, subprocess.SubprocessError) as exc:
            where = f"; gdb: {exc}"
    running = sum(not blocked for blocked, *_ in threads)
    told = [text + (f" in {frames[tid]}" if not blocked and tid in frames else "")
            for blocked, _, text, tid in threads[:6]]
    return f"{len(threads)} threads, {running} running: " + "; ".join(told) + where


def _innermost_frames(gdb_out: str, depth: int = 4) -> dict[str, str]:
    """tid -> its innermost ``depth`` function names (gdb's ``thread apply all bt``)."""
    out: dict[str, list[str]] = {}
    tid = None
    for line in gdb_out.splitlines():
        m = re.match(r"Thread \d+ \(Thread 0x[0-9a-f]+ \(LWP (\d+)\)", line)
        if m:
            tid = m.group(1)
            out[tid] = []
            continue
        m = re.match(r"#\d+\s+(?:0x[0-9a-f]+ in )?([^\s(]+)", line)
        if m and tid is not None and len(out[tid]) < depth:
            out[tid].append(m.group(1))
    return {t: " < ".join(f) for t, f in out.items() if f}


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


def launch(scenario: str | None, bag: str = "", mode: str | None = None,
           sets: dict[str, Any] | None = None, duration: float | None = None,
           domain_id: int | None = None, storage: str = "mcap", timeout: float | None = None,
           log_dir: str | None = None, extra_args: dict[str, list[str]] | None = None,
           quiet: bool = False, grace: float = 0.5, rt_priority: int | None = None,
           namespace: str = "", interactive: bool = False,
           check_names: bool = True) -> LaunchResult:
    """Run one scenario (or, with none, an open-ended run) through the node suite;
    never leaves a child behind.  ``mode`` None: lockstep with a scenario, realtime
    without."""
    scripted = bool(scenario)
    mode = mode or ("lockstep" if scripted else "realtime")
    if mode not in system.MODES:
        raise ValueError(f"mode must be lockstep or realtime, got {mode!r}")
    if interactive and scripted:
        raise ValueError("--interactive drives the hopper from the keyboard: give no "
                         "scenario (the scenario's schedule is a script of its own)")
    if sets and not scripted:
        raise ValueError("--set needs a scenario (without one the nodes read the params "
                         "file as it is)")
    if bag and Path(bag).exists():
        raise ValueError(f"{bag} exists; the bag must be a new directory")
    ns = cv.normalize_namespace(namespace)
    say = (lambda *a: None) if quiet else (lambda *a: print("hopper launch:", *a, flush=True))
    work = Path(tempfile.mkdtemp(prefix="hopper_launch_"))
    try:
        if scripted:
            sc_file, pf, sc = resolved_scenario(scenario, dict(sets or {}), duration, work)
        else:
            sc_file, pf, sc = None, Path(system.default_params_file()), None
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    stats_file = str(work / "sim_stats.json")
    if rt_priority is None:  # lockstep: opt-in (every node at it: system.nodes)
        rt_priority = int(os.environ.get(
            "HOPPER_RT_PRIORITY", default_rt_priority() if mode == "realtime" else 0))
    args = launch_args(sc_file, pf, sc, str(Path(bag).resolve()) if bag else "", mode, storage,
                       stats_file, rt_priority, namespace, float(duration or 0.0))
    specs = system.nodes(args)
    if interactive:
        specs.append(system.keyboard_teleop(args))
    nice = {spec.name: spec.nice for spec in specs}
    cmds = {spec.name: node_command(spec) for spec in specs}
    for name, extra in (extra_args or {}).items():
        cmds[name] += extra
    env = ros_env(domain_id)
    if check_names:
        try:
            check_namespace(env, ns, [spec.name for spec in specs])
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
    if timeout is None and sc is not None:
        timeout = max(60.0, 3.0 * sc.duration + 60.0)
    if interactive and log_dir is None:   # the terminal is the keyboard teleop's
        log_dir = tempfile.mkdtemp(prefix="hopper_logs_")
    if log_dir:
        try:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            raise ValueError(f"--log-dir {log_dir}: {exc}") from None
    children: dict[str, Child] = {}
    code, message = 1, ""
    sim_done = None

    def interrupted(signum, _frame):
        raise _Interrupted(signal.Signals(signum).name)

    old = {s: signal.signal(s, interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        what = (f"{sc.name} ({sc.duration:g} s, {mode})" if sc is not None else
                f"open-ended run ({mode}, hopping in place"
                + (f", {duration:g} s" if duration else ", until Ctrl-C") + ")")
        say(f"{what}" + (f" -> {bag}" if bag else "")
            + (f", namespace {ns}" if ns != "/" else ""))
        say(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}; to join from another shell: "
            f"{join_hint(env)}")
        if not scripted:
            where = "" if ns == "/" else ns.rstrip("/") + "/"
            say(f"steer: ros2 topic pub --once {where or '/'}cmd_vel "
                "geometry_msgs/msg/TwistStamped '{twist: {linear: {x: 0.5}}}', or the "
                "keyboard: hopper teleop" + (f" --ros-args -r __ns:={ns}" if ns != "/" else ""))
        if log_dir:
            say(f"node logs: {log_dir}/<node>.log")
        for name in cmds:
            foreground = interactive and name == "teleop"
            out = open(Path(log_dir) / f"{name}.log", "w") if log_dir and not foreground \
                else None
            proc = Popen(cmds[name], env=env, stdout=out, stderr=out,
                         stdin=None if foreground else subprocess.DEVNULL,
                         preexec_fn=_pdeathsig_only if foreground else _child_setup(nice[name]))
            children[name] = Child(name, proc, own_group=not foreground)
            if out:
                out.close()
        ends = "teleop" if scripted or interactive else None
        while True:
            reap(children)
            failed = [ch for ch in children.values() if ch.code not in (None, 0)]
            if failed:
                message = ", ".join(f"{ch.name} exited with {ch.code}" for ch in failed)
                break
            sim = children["sim"]
            if sim.code == 0 and (ends is None or children[ends].code == 0):
                code, message = 0, "scenario finished" if scripted else "sim finished"
                break
            if ends is not None and not scripted and children[ends].code == 0:
                code, message = 0, "keyboard teleop quit"
                break
            if sim.code == 0 and sim_done is None:
                sim_done = time.monotonic()
            if ends and sim_done is not None and time.monotonic() - sim_done > 5.0:
                # the sim has run the whole scenario; teleop missed its last /clock
                stop(children, (ends,))
                code, message = 0, "scenario finished (teleop stopped after the sim)"
                break
            early = [n for n in ("record", "controller") if n in children
                     and children[n].code == 0]
            if early:
                message = "a node quit early: " + ", ".join(early)
                break
            if timeout is not None and time.monotonic() - t0 > timeout:
                message = f"timeout after {timeout:g} s"
                break
            time.sleep(0.05)
        if code == 0:
            time.sleep(grace)  # let the last messages reach the recorder
    except _Interrupted as exc:
        # an open-ended run ends this way by design; a scenario cut short does not
        code, message = (130, f"interrupted ({exc})") if scripted else \
            (0, f"stopped ({exc})")
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        try:
            # the recorder last: the others' drains wait for its acks, and a sample
            # still being repaired (two suites on two cores: 651 commands held back
            # at a run's end) arrives only while it listens
            stop(children, ("teleop", "sim", "controller"), log_dir=log_dir)
            stop(children, ("record",), log_dir=log_dir)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
    if code == 0 and any(ch.code != 0 for ch in children.values()):
        # a node stopped by our SIGINT exits 0; one that did not is a failure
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
        if ch.hung:
            say(f"  {ch.name:<10} deaf to SIGINT and SIGTERM: {ch.hung}")
    say(f"{message} in {wall:.1f} s" + (f"; {stats.get('states')} states, "
                                        f"{stats.get('rtf', 0):.2f}x real time" if stats else ""))
    return LaunchResult(code, message, children, stats, wall)


def _pdeathsig_only() -> None:
    """In the foreground child: SIGTERM when the launcher dies, and nothing else (it
    stays in the terminal's process group, or it could not read the keyboard)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def add_parser(sub) -> None:
    p = sub.add_parser("launch", help="run a scenario through the ROS 2 nodes (separate "
                       "processes), or, with none, an open-ended run to steer",
                       description=__doc__,
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default="",
                   help="scenario name (fig10) or file (none: hop in place until Ctrl-C)")
    p.add_argument("--bag", default="", help="output rosbag2 directory (must not exist; "
                   "none: no recorder)")
    p.add_argument("--mode", choices=system.MODES,
                   help="default: lockstep with a scenario, realtime without")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[])
    p.add_argument("--duration", type=float, help="override the scenario duration [s] "
                   "(no scenario: stop after this sim time)")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="ROS namespace of every node (topics /NS/odom, ...); refused if a "
                   "node of the suite already runs there")
    p.add_argument("--interactive", action="store_true",
                   help="no scenario: run the keyboard teleop in this terminal (q quits)")
    p.add_argument("--domain-id", type=int, help=f"ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID "
                   f"or {DEFAULT_DOMAIN_ID})")
    p.add_argument("--storage", choices=system.STORAGES, default="mcap")
    p.add_argument("--timeout", type=float, help="wall-clock limit [s]")
    p.add_argument("--log-dir", help="write each node's output to DIR/<node>.log")
    p.add_argument("--rt-priority", type=int, help="SCHED_RR (real-time) priority of the sim's and the "
                   "controller's threads, in lockstep of every node's (default: realtime 20 "
                   "where permitted, lockstep 0; 0: off)")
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
    if args.bag:
        errors.new_path(args.bag, "--bag")
    elif args.analyze:
        raise UsageError("--analyze needs --bag", "e.g. --bag runs/mine --analyze")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise UsageError(f"--domain-id {args.domain_id}: ROS_DOMAIN_ID must be in [0, "
                         f"{MAX_DOMAIN_ID}]", "e.g. --domain-id 42")
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout {args.timeout:g}: must be a positive number of seconds",
                         "e.g. --timeout 120, or leave it out")
    if args.rt_priority is not None and not 0 <= args.rt_priority <= MAX_RT_PRIORITY:
        raise UsageError(f"--rt-priority {args.rt_priority}: SCHED_RR priorities are 1 to "
                         f"{MAX_RT_PRIORITY} (0: off)", "e.g. --rt-priority 20")
    try:
        cv.normalize_namespace(args.namespace)
    except ValueError as exc:
        raise UsageError(f"--namespace: {exc}", "e.g. --namespace hopper1") from None
    if args.interactive and args.scenario:
        raise UsageError("--interactive drives the hopper from the keyboard: give no "
                         "scenario", "hopper launch --interactive")
    if sets and not args.scenario:
        raise UsageError("--set needs a scenario (without one the nodes read the params "
                         "file as it is)", "e.g. hopper launch fig10 --set control.K1=0.3")
    if args.log_dir is not None:
        errors.output_dir(args.log_dir, "--log-dir")
    if args.scenario:
        load(args.scenario, sets)   # a bad scenario or --set: its one line, no node started
    if args.log_dir is not None:
        Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    try:
        res = launch(args.scenario, args.bag, args.mode, sets, args.duration,
                     args.domain_id, args.storage, args.timeout, args.log_dir,
                     rt_priority=args.rt_priority, namespace=args.namespace,
                     interactive=args.interactive)
    except NamespaceTaken as exc:
        raise UsageError(str(exc)) from None
    if res.code == 0 and args.analyze:
        return analyze_after(args.bag, quiet=False)
    return res.code
