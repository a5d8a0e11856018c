"""Benchmark ``hopper sweep``'s executors: Dask's per-chunk overhead, and the sweep
throughput in-process and on a local Dask cluster of 1 and 2 workers.

Run: python bench/bench_sweep.py [--duration 5] [--tasks 200] [--grid K1 SPEED]

Prints (1) the cost of an empty chunk through a 1-worker LocalCluster: one at a
time (round trip) and many in flight (the scheduler's throughput), (2) a fig10 grid
(K1 x speed, 40 points) in this process, on 1 and on 2 workers (clusters started and
warmed before the clock starts), as points/s and hopper-seconds per wall-second,
and (3) what those predict for N workers.  Figures only: nothing is asserted.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hopper_sim.app import sweep_cli
from hopper_sim.run import sweep

SPEC = """\
sweep:
  scenario: fig10
  duration: {duration}
  grid:
    control.K1: {{start: 0.1, stop: 0.3, num: {num_k1}}}
    control.speed: {{start: 0.25, stop: 2.0, num: {num_speed}}}
"""


def overhead(client, job, n: int) -> tuple[float, float, dict[str, float]]:
    """Seconds per empty chunk: (one at a time, n in flight, CPU seconds per chunk in
    the client, the scheduler and the worker while n were in flight).  The CPU figures
    are what a chunk costs on an idle machine; the wall figures include waiting for
    a core on a busy one."""
    from distributed import as_completed
    client.submit(sweep.evaluate_chunk_timed, job, [], pure=False).result()   # warm
    t0 = time.perf_counter()
    for _ in range(n):
        client.submit(sweep.evaluate_chunk_timed, job, [], pure=False).result()
    serial = (time.perf_counter() - t0) / n

    def cpus():
        return {"client": time.process_time(),
                "scheduler": client.run_on_scheduler(time.process_time),
                "worker": sum(client.run(time.process_time).values())}
    c0 = cpus()
    t0 = time.perf_counter()
    futs = [client.submit(sweep.evaluate_chunk_timed, job, [], pure=False) for _ in range(n)]
    for f in as_completed(futs):
        f.result()
    piped = (time.perf_counter() - t0) / n
    c1 = cpus()
    return serial, piped, {k: (c1[k] - c0[k]) / n for k in c0}


def _cpu(client) -> float:
    """CPU seconds used so far by this process, or by all of the client's workers."""
    if client is None:
        return time.process_time()
    return sum(client.run(time.process_time).values())


def sweep_once(spec: sweep.Spec, client=None) -> tuple[float, float, int, float]:
    """(wall s, seconds inside chunks, chunks, CPU s of the evaluating processes)."""
    stats = {"busy": 0.0, "chunks": 0, "rows": 0}

    def on_rows(rows, secs):
        stats["busy"] += secs
        stats["chunks"] += 1
        stats["rows"] += len(rows)

    sizer = sweep_cli.ChunkSizer(None, spec.size)
    parts = sweep_cli.chunks(sweep.pending(spec, set()), sizer)
    c0 = _cpu(client)
    t0 = time.perf_counter()
    if client is None:
        sweep_cli.run_inline(spec.job, parts, on_rows, sizer)
    else:
        sweep_cli.run_dask(client, spec.job, parts, on_rows, sizer)
    wall = time.perf_counter() - t0
    cpu = _cpu(client) - c0
    assert stats["rows"] == spec.size
    return wall, stats["busy"], stats["chunks"], cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="seconds per point")
    ap.add_argument("--tasks", type=int, default=200, help="empty chunks for the overhead")
    ap.add_argument("--grid", type=int, nargs=2, default=(5, 8), metavar=("K1", "SPEED"),
                    help="values of K1 and of the speed (default 5 8: 40 points)")
    args = ap.parse_args()
    from distributed import Client, LocalCluster
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "spec.yaml"
        p.write_text(SPEC.format(duration=args.duration, num_k1=args.grid[0],
                                 num_speed=args.grid[1]))
        spec = sweep.load_spec(p)
    hs = spec.size * args.duration
    print(f"grid: fig10, {spec.size} points x {args.duration:g} s = {hs:g} hopper-s")
    sweep.evaluate_chunk(spec.job, list(sweep.grid(spec))[:1])     # compiled kernels loaded
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine)")
    wall, busy, n, cpu = sweep_once(spec)
    print(f"in-process: {wall:.2f} s, {spec.size / wall:.1f} points/s, {hs / wall:.0f} "
          f"hopper-s/s ({n} chunks; {cpu:.2f} CPU-s: {hs / cpu:.0f} hopper-s per CPU-s)")
    results = {}
    for workers in (1, 2):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR)
        client = Client(cluster)
        try:
            # every worker imports hopper_sim and loads the kernels before the clock
            client.run(lambda: sweep.evaluate_chunk(spec.job, list(sweep.grid(spec))[:1]))
            if workers == 1:
                serial, piped, cpu_per = overhead(client, spec.job, args.tasks)
                print(f"per-chunk overhead (1 worker, empty chunks): {serial * 1e3:.2f} ms "
                      f"round trip one at a time, {piped * 1e3:.2f} ms each with "
                      f"{args.tasks} in flight ({1 / piped:.0f} chunks/s); CPU per chunk: "
                      + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in cpu_per.items()))
            wall, busy, n, cpu = sweep_once(spec, client)
            results[workers] = spec.size / wall
            print(f"{workers} worker{'s' if workers > 1 else ''}: {wall:.2f} s, "
                  f"{spec.size / wall:.1f} points/s, {hs / wall:.0f} hopper-s/s ({n} chunks, "
                  f"{busy / n:.2f} s of work a chunk, {busy / wall:.2f} workers busy; "
                  f"{cpu:.2f} CPU-s in the workers: {hs / cpu:.0f} hopper-s per CPU-s)")
        finally:
            client.close()
            cluster.close()
    sched = cpu_per["scheduler"]
    print(f"prediction: N workers ~ N x {results[1]:.1f} points/s (one worker here) while "
          f"the scheduler keeps up: at {sweep_cli.TARGET_CHUNK_S:g} s chunks and "
          f"{sched * 1e3:.2f} ms of scheduler CPU a chunk, ~"
          f"{sweep_cli.TARGET_CHUNK_S / sched:.0f} busy workers saturate it "
          f"(2-worker speed-up measured here: {results[2] / results[1]:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
