"""Shared by the DDS tests: a ROS_DOMAIN_ID per test, node processes and an in-test node.

Every test has its own ROS_DOMAIN_ID (110 + 20 * xdist worker + test number, or
the next one no other process holds a lock file for: two pytest sessions on
one machine do not meet) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and stops
every process it starts (the ``procs`` fixture: SIGINT, SIGTERM, SIGKILL in a
``finally``; children also get SIGTERM if the test process dies, PDEATHSIG).
Use: ``from ros_helpers import domain, spin_until, ros_env, procs, ros_node``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from proc_helpers import stop_group  # noqa: F401  (re-exported for the ROS tests)

from hopper_sim.app import launcher, system

ROOT = Path(__file__).resolve().parents[1]

_DOMAIN_LOCKS: dict[int, object] = {}

#: the environment of a node a test freezes with SIGSTOP: Fast DDS over UDPv4 on the
#: loopback only, no shared memory (test/data/fastdds_udp_localhost.xml; SYSTEM_DEFAULT,
#: since rmw_fastrtps's LOCALHOST range adds shared memory itself).  Frozen over shared
#: memory, a process can block its writers (its receive thread holding its port's lock:
#: test_safety_ros) or, past the transport's 1 s watchdog, lose a writer's stream to it
#: for good (bench/bench_shm_stall.py); a full socket only drops datagrams, which the
#: reliable protocol sends again.
UDP_ONLY_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
                system.DDS_PROFILE_VAR: str(ROOT / "test" / "data" / "fastdds_udp_localhost.xml")}


def domain(n: int) -> int:
    """A ROS_DOMAIN_ID of this test alone: 110 + 20 * xdist worker + n, or the next free one.

    Free means: no other process (another pytest session, another worker) holds
    the lock file of that id; the lock is kept until this test process ends.
    """
    import fcntl
    import tempfile
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    start = 110 + 20 * int("".join(ch for ch in worker if ch.isdigit()) or 0) + n
    for k in range(120):
        dom = 110 + (start - 110 + k) % 120
        if dom in _DOMAIN_LOCKS:
            continue
        f = open(Path(tempfile.gettempdir()) / f"hopper_test_ros_domain_{dom}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _DOMAIN_LOCKS[dom] = f
        return dom
    raise RuntimeError("no free ROS_DOMAIN_ID in 110..229")


@pytest.fixture(autouse=True)
def ros_env(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # the nodes on the suite's Fast DDS profile (launcher.ros_env), not a profile of the
    # shell's; a test that wants another gives it to a node (test_safety_ros)
    for var in system.DDS_PROFILE_CHOSEN:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


@pytest.fixture
def procs():
    """Start nodes as processes (own process groups); all are stopped at the end."""
    children: dict[str, launcher.Child] = {}

    def start(name: str, args: list[str], dom: int, log: Path,
              env: dict[str, str] | None = None, key: str | None = None) -> launcher.Child:
        env = {**launcher.ros_env(dom), **(env or {})}
        out = open(log, "w")
        p = subprocess.Popen([sys.executable, "-m", "hopper_sim.app.cli", name, "--ros-args", *args],
                             env=env, stdout=out, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, preexec_fn=launcher._pdeathsig)
        out.close()
        key = key or name   # two processes of one node (a second recorder): two keys
        children[key] = launcher.Child(key, p)
        return children[key]

    try:
        yield start
    finally:
        launcher.stop(children, list(children), sigint_wait=5.0, sigterm_wait=2.0)


@pytest.fixture
def ros_node(monkeypatch):
    """An rclpy node in the test process, on a given domain; shut down afterwards."""
    made = []

    def make(dom: int, name: str = "probe"):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        node = rclpy.create_node(name, context=ctx)
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor(context=ctx)  # SingleThreadedExecutor: ~0.4 ms per message
        ex.add_node(node)
        made.append((ctx, node, ex))
        return node, ex

    try:
        yield make
    finally:
        for ctx, node, ex in made:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)


def log_tail(path: Path, n: int = 2500) -> str:
    """A node's log for a failure message: from its first traceback, else its end."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return "(no log)"
    i = text.find("Traceback")
    return text[i:i + n] if i >= 0 else text[-n:]


def spin_until(ex, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        ex.spin_once(timeout_sec=0.05)
    return cond()


class ReaderSide:
    """The reader's side of each match, as the nodes report it on /diagnostics.

    A writer sends to a reader it has matched, and the reader drops what comes from a
    writer it has not matched yet: a publisher's ``get_subscription_count()`` is only
    the writer's side.  Every hopper node reports ``publishers <topic>`` (its
    subscriptions' own count) in its status ``hopper_sim: NODE``; a test that publishes
    once and expects a node to have taken it waits for that (a fixed grace after the
    writer's count lost a CI run's first /cmd_vel in the recorder).
    """

    def __init__(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from hopper_sim.model import conventions as cv
        self.node = node
        self.seen: dict[str, dict[str, str]] = {}
        self.sub = node.create_subscription(
            DiagnosticArray, cv.TOPIC_DIAGNOSTICS, self._on_diag,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.seen[st.name] = {kv.key: kv.value for kv in st.values}

    def count(self, node_name: str, topic: str) -> int:
        """The latest ``publishers TOPIC`` of ``hopper_sim: NODE_NAME`` (0 before any)."""
        return int(self.seen.get(f"hopper_sim: {node_name}", {}).get(f"publishers {topic}", 0))

    def has(self, want: dict[str, dict[str, int]]) -> bool:
        """Every node named reports at least the given publishers on each topic."""
        return all(self.count(name, topic) >= n
                   for name, topics in want.items() for topic, n in topics.items())

    def missing(self, want: dict[str, dict[str, int]]) -> dict:
        return {(name, topic): self.count(name, topic)
                for name, topics in want.items() for topic, n in topics.items()
                if self.count(name, topic) < n}

    def close(self) -> None:
        self.node.destroy_subscription(self.sub)
