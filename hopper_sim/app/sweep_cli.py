"""``hopper sweep``: a grid of scenario runs, in-process or on a Dask cluster.

    hopper sweep SPEC.yaml --out DIR [--workers N | --scheduler tcp://HOST:PORT]
                 [--resume] [--chunk K]

The spec, the grid, the rows and the table are :mod:`hopper_sim.run.sweep`; the
plots :mod:`hopper_sim.analysis.sweep_plots`.  Here: the executors.  Without
``--workers``/``--scheduler`` the chunks run in this process; ``--workers N`` starts
a local Dask cluster of N single-threaded worker processes; ``--scheduler ADDR``
uses a running one (every worker needs hopper_sim importable and the scenario file
at the same path).  Chunks go out through a bounded window (a few per worker
thread) and their rows are written as they come back (``as_completed``), so memory
stays bounded whatever the grid's size.  Without ``--chunk``, a chunk is sized from
the measured cost of a point so that it takes ~``TARGET_CHUNK_S``: Dask's own
advice is tasks of 100 ms or more, its scheduling overhead being ~1 ms a task
(README "Sweeps" has the figures measured here).

Exit status: 0 when every point has a row (falls and divergences included), 2 for
a bad spec or output directory, 1 if the cluster lost a chunk for good (the rows
written so far stay; ``--resume`` continues).
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

from hopper_sim.run import sweep

#: the wall time a chunk should take: well above Dask's ~100 ms task advice, short
#: enough that the bar moves and a lost worker costs little
TARGET_CHUNK_S = 1.0
#: the first chunks, before any point has been timed
FIRST_CHUNK = 1
MAX_CHUNK = 10_000
#: in-flight chunks per worker thread: one running, one queued behind it
WINDOW_PER_THREAD = 2
#: keep at least this many chunks per worker thread in the whole sweep (load balance)
CHUNKS_PER_THREAD = 4
#: how long --scheduler waits for the scheduler to answer
CONNECT_TIMEOUT = "20s"


class ChunkSizer:
    """Points per chunk: fixed (``--chunk``), or from the measured seconds per point."""

    def __init__(self, fixed: int | None, total: int):
        self.fixed = fixed
        #: the points of the whole sweep (this run's): the cap on a Dask chunk
        self.total = total
        self.per_point: float | None = None
        #: Dask's worker threads (run_dask sets it): chunks small enough that each gets
        #: CHUNKS_PER_THREAD of the whole sweep, all of one size to the end.  Sized from
        #: the points remaining, they shrank towards the end to one or two points each,
        #: which the batch engine (it steps a chunk's points together) runs at half the
        #: rate a point: 2 workers on 320 points, 43 chunks, 2,993-3,058 hopper-s/s;
        #: from the whole sweep, 13 chunks, 3,430-3,705 (python bench/bench_sweep.py
        #: --duration 20 --grid 10 32, 2026-12-24).  None: one process runs the chunks in
        #: turn, each on every core (the batch engine's prange), so a chunk of 2 points
        #: at the end of a sweep would leave a core idle, and only the time per chunk
        #: counts.
        self.threads: int | None = None

    def record(self, points: int, seconds: float) -> None:
        if points:
            s = seconds / points
            # a running mean weighted towards recent chunks (the cost varies over a
            # grid), except that a cheaper chunk is believed at once: a worker's first
            # chunk also loads the compiled kernels (~1 s), which must not keep the
            # chunks small -- the batch engine wants many points a chunk
            if self.per_point is None or s < self.per_point:
                self.per_point = s
            else:
                self.per_point = 0.5 * (self.per_point + s)

    def next_size(self) -> int:
        if self.fixed:
            return self.fixed
        if self.per_point is None:
            return FIRST_CHUNK
        k = round(TARGET_CHUNK_S / max(self.per_point, 1e-6))
        if self.threads:
            k = min(k, self.total // (CHUNKS_PER_THREAD * self.threads))
        return int(max(1, min(k, MAX_CHUNK)))


def chunks(points: Iterator[sweep.Point], sizer: ChunkSizer) -> Iterator[list[sweep.Point]]:
    while True:
        chunk = []
        for p in points:
            chunk.append(p)
            if len(chunk) >= sizer.next_size():
                break
        if not chunk:
            return
        yield chunk


def run_inline(job: sweep.Job, parts: Iterator[list[sweep.Point]],
               on_rows: Callable[[list[dict], float], None], sizer: ChunkSizer) -> None:
    for chunk in parts:
        rows, secs = sweep.evaluate_chunk_timed(job, chunk)
        sizer.record(len(rows), secs)
        on_rows(rows, secs)


def run_dask(client, job: sweep.Job, parts: Iterator[list[sweep.Point]],
             on_rows: Callable[[list[dict], float], None], sizer: ChunkSizer) -> None:
    """Chunks through a bounded window of futures, rows back as they complete.

    A worker lost mid-chunk: the scheduler runs the chunk again elsewhere and its
    future completes once, so every point still gets exactly one row."""
    from distributed import as_completed
    ac = as_completed()
    in_flight = 0

    def window() -> int:
        threads = sum(client.nthreads().values()) or 1
        sizer.threads = threads
        return WINDOW_PER_THREAD * threads

    def fill() -> None:
        nonlocal in_flight
        want = window()
        while in_flight < want:
            chunk = next(parts, None)
            if chunk is None:
                return
            ac.add(client.submit(sweep.evaluate_chunk_timed, job, chunk, pure=False))
            in_flight += 1

    fill()
    for fut in ac:
        in_flight -= 1
        rows, secs = fut.result()
        fut.release()
        sizer.record(len(rows), secs)
        on_rows(rows, secs)
        fill()


def _client(args):
    import logging

    from distributed import Client, LocalCluster
    if args.scheduler:
        return Client(args.scheduler, timeout=CONNECT_TIMEOUT), None
    # on this machine only; no dashboard, and the scheduler's HTTP routes (health,
    # metrics) on a free port rather than 8787, which another cluster may hold
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def check_out(spec: sweep.Spec, out: Path, resume: bool) -> None:
    """Refuse a DIR that holds a table (without --resume) or another spec's results;
    changes nothing."""
    copy = out / sweep.SPEC_COPY
    if resume and copy.exists():
        old = sweep.parse_spec(copy.read_text(), spec.path)
        if old.fingerprint() != spec.fingerprint():
            raise sweep.SweepError(f"{out}: made by another spec (scenario, duration, "
                                   f"stability or grid differ): use another --out")
    elif not resume and (out / sweep.TABLE_NAME).exists():
        raise sweep.SweepError(f"{out / sweep.TABLE_NAME} exists: pass --resume to "
                               f"complete it, or another --out")


def cmd_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm
    if args.workers is not None and args.workers < 1:
        print("hopper sweep: --workers must be >= 1", file=sys.stderr)
        return 2
    if args.chunk is not None and args.chunk < 1:
        print("hopper sweep: --chunk must be >= 1", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        spec = sweep.load_spec(args.spec)
        check_out(spec, out, args.resume)
    except (sweep.SweepError, OSError) as exc:
        print(f"hopper sweep: {exc}", file=sys.stderr)
        return 2
    client = cluster = None
    if args.scheduler or args.workers:
        # before DIR is touched: an unreachable scheduler leaves nothing behind
        try:
            client, cluster = _client(args)
        except (OSError, ValueError) as exc:   # no scheduler there, a malformed address
            print(f"hopper sweep: cannot reach a Dask scheduler at {args.scheduler}: {exc}"
                  if args.scheduler else f"hopper sweep: cannot start {args.workers} "
                  f"local Dask workers: {exc}", file=sys.stderr)
            return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / sweep.SPEC_COPY).write_text(spec.text)
        table = sweep.ResultsTable(out / sweep.TABLE_NAME, spec.columns(), args.resume)
    except (sweep.SweepError, OSError) as exc:
        print(f"hopper sweep: {exc}", file=sys.stderr)
        _close(client, cluster)
        return 2
    done = len(table.done)
    todo = spec.size - done
    counts: Counter = Counter()
    sizer = ChunkSizer(args.chunk, todo)
    where = (f"scheduler {args.scheduler}" if args.scheduler else
             f"{args.workers} local Dask workers" if args.workers else "this process")
    print(f"sweep of {Path(spec.job.scenario).stem}: {spec.size} points "
          f"({' x '.join(str(len(a.values)) for a in spec.axes)}), {done} already in "
          f"{table.path}, {todo} to run on {where}", flush=True)
    bar = None
    busy = 0.0

    def on_rows(rows: list[dict], secs: float) -> None:
        nonlocal busy
        table.append(rows)
        counts.update(r["status"] for r in rows)
        busy += secs
        bar.update(len(rows))
        bar.set_postfix(fell=counts["fell"], diverged=counts["diverged"], refresh=False)

    t0 = time.perf_counter()    # the clock if the warm-up itself is interrupted
    parts = chunks(sweep.pending(spec, table.done), sizer)
    rc = 0
    try:
        if todo:
            _warm_up(client)
        # the sweep's clock and the bar's (its rate, its ETA): once the engine is ready.
        # tqdm disables itself when stderr is not a terminal (disable=None)
        t0 = time.perf_counter()
        bar = tqdm(total=spec.size, initial=done, unit="pt", disable=None, smoothing=0.1,
                   dynamic_ncols=True)
        if client is not None:
            run_dask(client, spec.job, parts, on_rows, sizer)
        else:
            run_inline(spec.job, parts, on_rows, sizer)
    except KeyboardInterrupt:
        print(f"\nhopper sweep: interrupted; the rows so far are in {table.path} "
              "(--resume completes it)", file=sys.stderr)
        rc = 130
    except Exception as exc:   # a lost chunk ends the run, not the table
        print(f"\nhopper sweep: {type(exc).__name__}: {exc}; the rows so far are in "
              f"{table.path} (--resume completes it)", file=sys.stderr)
        rc = 1
    finally:
        if bar is not None:
            bar.close()
        table.close()
        _close(client, cluster)
    wall = time.perf_counter() - t0
    ran = sum(counts.values())
    hopper_s = ran * (spec.job.duration or _duration(spec))
    print(f"{ran} points in {wall:.1f} s ({ran / wall if wall > 0 else 0:.1f} points/s, "
          f"{hopper_s / wall if wall > 0 else 0:.0f} hopper-s/s; {busy:.1f} s in "
          f"chunks): " + ", ".join(f"{counts[s]} {s}" for s in sweep.STATUSES))
    if rc:
        return rc
    from hopper_sim.analysis.sweep_plots import make_report
    files = make_report(spec, out)
    print(f"wrote {table.path}, {len(files) - 1} plots and {out / 'index.html'}")
    return 0


def _warm_up(client) -> None:
    """The batch engine compiled, or loaded from numba's cache, before the sweep's clock
    starts: here, or on every worker (a task each, so that a worker's event loop keeps
    its heartbeats while it compiles).  The first run in a checkout compiles for ~2
    minutes (load it from the cache: ~1 s), which the bar's ETA, the chunk sizer and the
    summary's rate would otherwise take for the sweep's pace."""
    from hopper_sim.run import batch
    where = "here" if client is None else f"on {len(client.scheduler_info()['workers'])} workers"
    print(f"preparing the batch engine {where} (the first run in a checkout compiles it, "
          f"~2 min) ...", end=" ", flush=True)
    t0 = time.perf_counter()
    if client is None:
        batch.warm_up(parallel=True)
    else:
        client.gather([client.submit(batch.warm_up, False, workers=[w], allow_other_workers=False,
                                     pure=False) for w in client.scheduler_info()["workers"]])
    print(f"ready in {time.perf_counter() - t0:.1f} s", flush=True)


def _close(client, cluster) -> None:
    if client is not None:
        client.close()
    if cluster is not None:
        cluster.close()


def _duration(spec: sweep.Spec) -> float:
    from hopper_sim.run.scenario import load
    return load(spec.job.scenario).duration


def add_subcommands(sub) -> None:
    s = sub.add_parser("sweep", help="a grid of runs (gains, speeds, ...): a table, heat "
                       "maps and an index page; in-process or on a Dask cluster")
    s.add_argument("spec", help="sweep spec (YAML; hopper_sim/run/sweep.py has the format)")
    s.add_argument("--out", required=True, help="output directory")
    where = s.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="start a local Dask cluster of N worker processes")
    where.add_argument("--scheduler", metavar="ADDR",
                       help="use a running Dask scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--resume", action="store_true",
                   help="complete a partial DIR: run only the points not in its table")
    s.add_argument("--chunk", type=int, metavar="K",
                   help=f"points per task (default: sized to ~{TARGET_CHUNK_S:g} s a task)")
    s.set_defaults(func=cmd_sweep)

