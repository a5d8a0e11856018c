"""``hopper sweep`` on Dask, with real processes: a ``dask scheduler`` and two ``dask
worker`` processes on 127.0.0.1 (``--nthreads 1 --no-dashboard``, free ports), and
``--workers N`` (a LocalCluster).

Checked: the table through the cluster is exactly the table of the in-process run
(the same rows, bit for bit: the same code on the same inputs); a worker killed
with SIGKILL mid-sweep leaves every point in the table exactly once.  Every process
started here is ended in the fixtures' ``finally``, test passed or not.  Marked
``ros`` like the other multi-process tests (out of the fast command), and ``dask``.
"""
from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_helpers import stop_group

from hopper_sim.app.cli import main

pytestmark = [pytest.mark.ros, pytest.mark.dask]

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"
#: Fig. 6 with the printed K1 = 0.05 (falls at t ~ 3.3 s) and the scenario's 0.25
#: (stable), 40 s each: ~0.1 s of work a stable point in the batch engine.  At 4 s
#: (~10 ms a point) the six one-point chunks of the killing test all came back
#: between two looks at the table, and the kill came after the sweep.
SPEC = """\
sweep:
  scenario: fig6
  duration: 40.0
  grid:
    control.K1: [0.05, 0.25]
    control.K3: [0.05, 0.1, 0.15]
"""
POINTS = 6
START_TIMEOUT_S = 60.0
SWEEP_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    return env


def _stop(procs: list[subprocess.Popen]) -> None:
    """Last started first (workers before their scheduler, which they would wait
    for): SIGTERM, then SIGKILL if it is still there after STOP_TIMEOUT_S."""
    for p in procs[::-1]:
        stop_group(p, STOP_TIMEOUT_S, signal.SIGTERM)


class Cluster:
    """A scheduler and two single-threaded workers (no nanny: the worker is the
    process, so SIGKILL ends it for good)."""

    def __init__(self, log_dir: Path):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.log_dir = log_dir

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        p = subprocess.Popen([str(DASK), *args], stdout=log, stderr=subprocess.STDOUT,
                             env=_env(), start_new_session=True, cwd=self.log_dir)
        log.close()
        self.procs.append(p)
        return p

    def start(self) -> None:
        self._start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port",
                                  str(self.port), "--no-dashboard"])
        self.workers = [self._start(f"worker{i}", [
            "worker", self.address, "--nthreads", "1", "--no-dashboard", "--no-nanny",
            "--host", "127.0.0.1", "--name", f"w{i}"]) for i in range(2)]
        from distributed import Client
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}"
                         for p in sorted(self.log_dir.glob("*.log")))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One cluster for the module (its start is most of the cost); the killing test
    comes last."""
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        c.start()
        yield c
    finally:
        _stop(c.procs)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    d = tmp_path_factory.mktemp("local")
    spec = d / "spec.yaml"
    spec.write_text(SPEC)
    assert main(["sweep", str(spec), "--out", str(d / "out")]) == 0
    return spec, (d / "out" / "results.csv").read_text()


def _lines(table: str) -> tuple[str, list[str]]:
    lines = table.splitlines()
    return lines[0], sorted(lines[1:])


def _check_same(table: str, reference: str) -> None:
    head, rows = _lines(table)
    ref_head, ref_rows = _lines(reference)
    assert head == ref_head
    ids = [r.split(",", 1)[0] for r in rows]
    assert len(ids) == len(set(ids)) == POINTS, ids       # every point exactly once
    assert rows == ref_rows


def test_scheduler_table_is_the_local_table(cluster, local, tmp_path):
    spec, reference = local
    out = tmp_path / "dask"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", cluster.address,
                 "--chunk", "2"]) == 0, cluster.logs()
    _check_same((out / "results.csv").read_text(), reference)
    statuses = {r["status"] for r in csv.DictReader(open(out / "results.csv"))}
    assert statuses == {"ok", "fell"}        # the sweep holds both kinds of point


def test_local_cluster_table_is_the_local_table(local, tmp_path):
    spec, reference = local
    out = tmp_path / "lc"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2"]) == 0
    _check_same((out / "results.csv").read_text(), reference)


def test_killed_worker_every_point_once(cluster, local, tmp_path):
    spec, reference = local
    out = tmp_path / "killed"
    table = out / "results.csv"
    log = open(tmp_path / "sweep.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hopper_sim.app.cli", "sweep", str(spec), "--out", str(out),
         "--scheduler", cluster.address, "--chunk", "1"],
        stdout=log, stderr=subprocess.STDOUT, env=_env(), start_new_session=True)
    log.close()
    try:
        # kill worker 0 once the first rows are in (the sweep under way, both
        # workers holding chunks: two in flight per worker thread)
        deadline = time.monotonic() + SWEEP_TIMEOUT_S
        rows_at_kill = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if table.exists():
                rows_at_kill = max(0, len(table.read_text().splitlines()) - 1)
                if rows_at_kill >= 1:
                    break
            time.sleep(0.005)
        assert proc.poll() is None, (tmp_path / "sweep.log").read_text()
        os.kill(cluster.workers[0].pid, signal.SIGKILL)
        cluster.workers[0].wait(10)
        print(f"worker killed with {rows_at_kill} of {POINTS} rows in")
        assert rows_at_kill < POINTS          # killed mid-sweep
        rc = proc.wait(max(1.0, deadline - time.monotonic()))
    finally:
        _stop([proc])
    assert rc == 0, (tmp_path / "sweep.log").read_text() + cluster.logs()
    _check_same(table.read_text(), reference)
