"""``hopper bench``: speed and accuracy of the cores (figures printed, never asserted).

1. closed loop (controller + physics) on fig5 (80 s of hopping) and fig11;
2. the physics core alone, replaying fig5's recorded commands open loop, both
   from Python one tick at a time and in the compiled batch loop;
3. its accuracy: apex heights of the closed loop against the same run with 64
   steps per tick (``REFERENCE``), the default and the other settings of
   ``SETTINGS``;
4. the controller's cost per call;
5. ``hopper run`` end to end, writing the full 1 kHz bag.

``hopper bench --batch``: the batch engine (``hopper_sim.run.batch``) on a Method 2
grid (fig10 and fig11 over K1 and the speed), in hopper-seconds per wall second,
against the single closed loop on the same points, and its accuracy (hip apexes
against the same grid with 64 steps per tick), the default's and that of the
other ``SETTINGS`` with their throughput; and one evaluation of the dynamics for 64
hoppers in one loop (``dynamics.accelerations_many``, vectorised) against one at a
time, and the physics of 64 hoppers stepped together (``integrator.tick_many``)
against one at a time.
"""
from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hopper_sim.run.rundata import Run


def _apexes(run: Run) -> np.ndarray:
    """Hip apex of every flight that ends in a touchdown [m]."""
    hip, c = run.hip_y, run.contact.astype(np.int8)
    lo = np.flatnonzero(np.diff(c) < 0) + 1
    td = np.flatnonzero(np.diff(c) > 0) + 1
    out = []
    for i in lo:
        nxt = td[td > i]
        if len(nxt):
            out.append(hip[i:nxt[0]].max())
    return np.array(out)


def _replay(sim, init, taus: list, chis: list, rec: np.ndarray) -> float:
    """The physics core replaying commands one tick per Python call, with the closed
    loop's own call (step_record: one numba dispatch per tick); seconds of wall time."""
    sim.reset(init)
    step = sim.step_record
    t0 = time.perf_counter()
    for k in range(len(taus) - 1):
        step(taus[k], chis[k], rec, k + 1)
    return time.perf_counter() - t0


def _closed_vs_core(sc, pairs: int = 7) -> None:
    """fig11 closed loop against the physics core replaying its commands one tick per
    Python call (step_record, the closed loop's own call).  Measured in interleaved
    pairs, because this machine's speed drifts by tens of % within a minute: the
    median of the paired ratios is the figure, the best run gives the speed."""
    from hopper_sim.physics.sim import RECORD_COLUMNS, Simulator
    from hopper_sim.run import runner
    r = runner.run(sc)
    taus, chis = r.cmd_tau.tolist(), r.cmd_chi.tolist()
    sim = Simulator(sc.sim)
    init = runner.initial_state(sim, sc.initial)
    rec = np.empty((r.n, len(RECORD_COLUMNS)))
    closed, opened = [], []
    for _ in range(pairs):
        closed.append(runner.run(sc).wall_s)
        opened.append(_replay(sim, init, taus, chis, rec))
    n = len(taus)
    ratio = float(np.median(np.array(closed) / np.array(opened)))
    print(f"closed loop {sc.name} {sc.duration:g} s (best of {pairs}): {min(closed):.3f} s wall, "
          f"{sc.duration / min(closed):.0f}x real time, {min(closed) / n * 1e6:.2f} us/tick")
    print(f"  physics core replaying it one tick per call: {min(opened) / n * 1e6:.2f} us/tick, "
          f"{sc.duration / min(opened):.0f}x; closed loop / core: {ratio:.2f}x the time "
          f"per tick (median of {pairs} pairs; target <= 2x)")


#: the accuracy reference: 64 steps per tick of the default method (128 on the stop)
REFERENCE = {"integrator.substeps": 64}
#: integrator settings compared with the default, each (label, overrides): the
#: default before rk6 (2026-12-24), and the RK4 setting that met 1e-6 m then
SETTINGS = (("rk4, 2 steps per tick (the default until 2026-12-24)",
             {"integrator.method": "rk4", "integrator.substeps": 2, "integrator.stop_refine": 1}),
            ("rk4, 4 steps per tick",
             {"integrator.method": "rk4", "integrator.substeps": 4, "integrator.stop_refine": 1}))


def _setting(sc) -> str:
    ip = sc.sim.integrator
    return f"{ip.method}, {ip.substeps} per tick, stop_refine {ip.stop_refine}"


def _grid(over: dict | None = None) -> list:
    """The Method 2 grid: fig10 (20 s, speed step at 1 s) x K1 x speed, fig11 (40 s,
    0 -> 1 -> 2 -> 0 m/s) x K1; ``over``: integrator overrides."""
    from hopper_sim.run.scenario import ScheduleEntry, load
    over = over or {}
    out = []
    for k1 in (0.15, 0.2, 0.25, 0.3):
        for v in (0.25, 0.5, 0.75, 1.0, 1.5, 2.0):
            sc = load("fig10", {**over, "control.K1": k1})
            sc.schedule = [ScheduleEntry(1.0, {"control.speed": v})]
            out.append(sc)
        out.append(load("fig11", {**over, "control.K1": k1}))
    return out


def _simd_line(n: int = 64, reps: int = 20_000) -> str:
    """One right-hand-side evaluation of ``n`` hoppers through
    ``dynamics.accelerations_many`` (one loop, vectorised across hoppers) against the
    same kernel one hopper at a time, both compiled, in ns per hopper-evaluation."""
    from numba import njit

    from hopper_sim.model.params import ModelParams
    from hopper_sim.physics import dynamics as dyn

    @njit(error_model="numpy")
    def many(Y, U, P, out, reps):
        for _ in range(reps):
            dyn.accelerations_many(Y, U, P, out)

    @njit(error_model="numpy")
    def one_at_a_time(Y, U, P, out, reps):
        for _ in range(reps):
            for j in range(Y.shape[1]):
                a = dyn.accelerations_of(
                    Y[0, j], Y[1, j], Y[2, j], Y[3, j], Y[4, j], Y[5, j], Y[6, j], Y[7, j],
                    Y[8, j], Y[9, j], U[0, j], U[1, j], U[2, j] != 0.0, U[3, j] != 0.0,
                    U[4, j], U[5, j], U[6, j], U[7, j], P)
                for k in range(dyn.N_OUT):
                    out[k, j] = a[k]     # q'' (the forces follow in a)
                if not math.isfinite(a[4]):   # stop at a blow-up: an exit keeps it scalar
                    return j
        return -1

    rng = np.random.default_rng(0)
    Y = rng.normal(0.0, 0.3, (10, n))
    Y[dyn.IY0] = 0.1          # in flight, on the spring: every hopper in one phase, so
    Y[dyn.IW] = 0.5           # one at a time is not slowed by branches it mispredicts
    U = np.zeros((dyn.N_U, n))
    U[dyn.U_SPRING] = 1.0
    U[dyn.U_TAU] = rng.normal(0.0, 10.0, n)
    P = dyn.pack_model(ModelParams())
    out = np.empty((dyn.N_OUT, n))
    times = {}
    for f in (many, one_at_a_time):
        f(Y, U, P, out, 1)
        times[f.__name__] = min(_timed(lambda f=f: f(Y, U, P, out, reps)) for _ in range(3))
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        flags = []
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2 seen"
    per = {k: 1e9 * t / (reps * n) for k, t in times.items()}
    return (f"  dynamics for {n} hoppers in one loop (accelerations_many, structure of "
            f"arrays, {isa}): {per['many']:.1f} ns per hopper-evaluation against "
            f"{per['one_at_a_time']:.1f} ns one at a time: "
            f"{per['one_at_a_time'] / per['many']:.1f}x (integrator.tick_many steps a "
            f"block's hoppers this way)")


def _stepped_line(n: int = 64) -> str:
    """The physics alone, open loop: the commands of four recorded runs replayed for
    ``n`` hoppers (the runs repeated), through ``integrator.tick_many`` (the block
    stepped together) against ``tick_in`` one hopper at a time; checks both end equal."""
    from numba import njit

    from hopper_sim.physics import integrator as ig
    from hopper_sim.physics.sim import Simulator
    from hopper_sim.run import runner
    from hopper_sim.run.scenario import load

    runs, sims = [], []
    for name in ("fig10", "fig11", "fig5", "fig13"):
        sc = load(name)
        runs.append(runner.run(sc))
        sim = Simulator(sc.sim)
        sim.reset(runner.initial_state(sim, sc.initial))
        sims.append(sim)
    ticks = min(r.n for r in runs) - 1
    pick = [k % len(runs) for k in range(n)]
    Z0 = np.array([sims[k]._Z for k in pick])
    Ps = np.array([sims[k]._P for k in pick])
    As = np.array([sims[k]._A for k in pick])
    Cs = np.array([sims[k]._C for k in pick])
    taus = np.array([runs[k].cmd_tau[:ticks] for k in pick]).T.copy()
    chis = np.array([np.clip(runs[k].cmd_chi[:ticks], As[j][ig.A_MIN], As[j][ig.A_MAX])
                     for j, k in enumerate(pick)]).T.copy()

    @njit
    def one_at_a_time(Zs, Ps, As, Cs, taus, chis):
        ev_t = np.empty(ig.MAX_EVENTS)
        ev_k = np.empty(ig.MAX_EVENTS, dtype=np.int64)
        S = np.empty((ig.S_ROWS, 10))
        for j in range(Zs.shape[0]):
            for i in range(taus.shape[0]):
                ig.tick_in(Zs[j], Ps[j], As[j], Cs[j], taus[i, j], chis[i, j], 0.0, 0.0, ev_t,
                           ev_k, S)
        return 0

    @njit
    def together(Zs, Ps, As, Cs, taus, chis):
        ev_t = np.empty(ig.MAX_EVENTS)
        ev_k = np.empty(ig.MAX_EVENTS, dtype=np.int64)
        S = np.empty((ig.S_ROWS, 10))
        TS, KA, L, idx = ig.lanes_scratch(Zs.shape[0])
        lanes = np.arange(Zs.shape[0])
        done = 0
        for i in range(taus.shape[0]):
            done += ig.tick_many(Zs, Ps, As, Cs, taus[i], chis[i], lanes, Zs.shape[0], ev_t,
                                 ev_k, S, TS, KA, L, idx)
        return done

    best, ends, done = {}, {}, 0
    for f in (one_at_a_time, together):
        f(Z0.copy(), Ps, As, Cs, taus[:10], chis[:10])
    for _ in range(3):
        for f in (one_at_a_time, together):
            Z = Z0.copy()
            t0 = time.perf_counter()
            d = f(Z, Ps, As, Cs, taus, chis)
            wall = time.perf_counter() - t0
            best[f.__name__] = min(best.get(f.__name__, math.inf), wall)
            ends[f.__name__] = Z
            done = max(done, d)
    one, many = (1e6 * best[k] / (n * ticks) for k in ("one_at_a_time", "together"))
    same = np.array_equal(ends["one_at_a_time"], ends["together"], equal_nan=True)
    return (f"  physics alone, {n} hoppers replaying four runs' commands: {many:.2f} us per "
            f"hopper-tick stepped together (integrator.tick_many, {100 * done / (n * ticks):.0f} % "
            f"of hopper-ticks in the vector loops) against {one:.2f} us one at a time "
            f"(tick_in): {one / many:.2f}x; end states {'equal' if same else 'DIFFERENT'}")


def batch_main(repeats: int = 3) -> int:
    """``hopper bench --batch``: figures printed, never asserted."""
    import os

    import numba

    from hopper_sim.physics.sim import Simulator
    from hopper_sim.run import runner
    from hopper_sim.run.batch import run_batch
    from hopper_sim.run.metrics import hops_until
    from hopper_sim.run.scenario import load

    t0 = time.perf_counter()
    run_batch([load("fig2")])
    run_batch([load("fig2"), load("fig2")])
    runner.run(load("fig2"))
    print(f"hopper bench --batch ({os.cpu_count()} cores, {numba.get_num_threads()} numba "
          f"threads, threading layer {numba.threading_layer()})")
    print(f"warm-up (compile, or load numba's cache): {time.perf_counter() - t0:.1f} s")
    grid = _grid()
    hop_s = sum(sc.duration for sc in grid)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        points = run_batch(grid)
        walls.append(time.perf_counter() - t0)
    ticks = sum(p.ticks for p in points)
    best = min(walls)
    batch_rate = ticks * grid[0].sim.integrator.dt / best
    print(f"batch ({_setting(grid[0])}): {len(grid)} hoppers, {hop_s:g} hopper-s, best of "
          f"{repeats}: {best:.2f} s "
          f"wall -> {batch_rate:,.0f} hopper-s/s (target 10,000); "
          f"{best * numba.get_num_threads() / ticks * 1e6:.2f} us per hopper-tick per thread")
    serial = min(_timed(lambda: run_batch(grid, parallel=False)) for _ in range(2))
    print(f"  the same on one thread (parallel=False): {ticks * 1e-3 / serial:,.0f} hopper-s/s; "
          f"threads speed-up {serial / best:.2f}x")
    # the single closed loop (runner.run: Python loop, one kernel call per tick each for
    # controller and physics), on a few of the same points
    sample = grid[::max(1, len(grid) // 4)]
    single = min(_timed(lambda: [runner.run(sc) for sc in sample]) for _ in range(2))
    single_rate = sum(sc.duration for sc in sample) / single
    print(f"single closed loop (runner.run, {len(sample)} of the points): "
          f"{single_rate:,.0f} hopper-s/s; batch / single: {batch_rate / single_rate:.1f}x")
    # where the time goes: the physics core alone replaying one point's commands
    # (compiled open loop) against the batch running that point on one thread, in
    # interleaved pairs (this machine's speed drifts within a minute)
    sc0 = grid[len(grid) // 2]
    r = runner.run(sc0)
    sim = Simulator(sc0.sim)
    init = runner.initial_state(sim, sc0.initial)

    def core() -> None:
        sim.reset(init)
        sim.run_open_loop(r.cmd_tau, r.cmd_chi)
    pairs = [(_timed(core), _timed(lambda: run_batch([sc0], parallel=False)))
             for _ in range(7)]
    ratio = float(np.median([b / c for c, b in pairs]))
    per_core = min(c for c, _ in pairs) / r.n * 1e6
    print(f"  physics core alone (compiled open loop of {sc0.name}'s commands): {per_core:.2f} "
          f"us/tick; batch closed loop of the same point / core: {ratio:.2f}x the time "
          f"(median of 7 interleaved pairs)")
    print(_simd_line(), flush=True)
    print(_stepped_line(), flush=True)
    print(_until_fall_line(), flush=True)
    # accuracy: hip apexes of every hop against the same grid at 64 steps per tick; the
    # default's, and the other settings' with their throughput
    ref = run_batch(_grid(REFERENCE))
    for label, over in (("default", None), *SETTINGS):
        g = grid if over is None else _grid(over)
        pts = points if over is None else run_batch(g)
        errs, after_fall = [], 0
        for p, q in zip(pts, ref):
            # the gait up to the earlier fall of the two (the sweep's rule): after it a
            # passive hip lets the body tumble, chaotically, and the two runs part by
            # metres (fig11 at K1 0.3: 47 hops against 55, 1e-2 m)
            end = min((r.fall.t for r in (p, q) if r.fall is not None), default=math.inf)
            hp, hq = hops_until(p.hops, end), hops_until(q.hops, end)
            after_fall += len(p.hops) - len(hp)
            m = min(len(hp), len(hq))
            errs += [abs(a.apex_hip - b.apex_hip) for a, b in zip(hp[:m], hq[:m])]
        same_falls = sum((p.fall is None) == (q.fall is None) for p, q in zip(pts, ref))
        extra = ""
        if over is not None:
            w = min(_timed(lambda g=g: run_batch(g)) for _ in range(repeats))
            extra = (f"; batch {ticks * 1e-3 / w:,.0f} hopper-s/s, the default "
                     f"{w / best:.2f}x as fast")
        print(f"accuracy, {label} ({_setting(g[0])}) vs 64 per tick "
              f"({len(errs)} hops; {after_fall} after a fall "
              f"left out): max apex error "
              f"{max(errs):.1e} m, median {np.median(errs):.0e} m (target <= 1e-6 m); "
              f"fall/no fall as with 64 on {same_falls} of {len(pts)} points{extra}")
    return 0


def _until_fall_line(rounds: int = 3) -> str:
    """A sweep's points end at their fall (run_batch until_fall, as hopper sweep runs
    them): K1 grids of Methods 1 and 3, where most points fall, whole runs against runs
    to the fall, in interleaved rounds."""
    from hopper_sim.run.batch import run_batch
    from hopper_sim.run.scenario import load
    grid = [load(name, {"control.K1": round(0.025 * k, 3)})
            for name in ("fig6", "fig13") for k in range(17)]
    whole, ended = [], []
    for _ in range(rounds):
        whole.append(_timed(lambda: run_batch(grid)))
        ended.append(_timed(lambda: run_batch(grid, until_fall=True)))
    pts = run_batch(grid)
    fell = sum(p.fall is not None for p in pts)
    after = sum(sc.duration - p.fall.t for sc, p in zip(grid, pts) if p.fall is not None)
    total = sum(sc.duration for sc in grid)
    return (f"  a sweep's points end at their fall (hopper sweep; run_batch until_fall): fig6 "
            f"and fig13 x K1 0-0.4, {len(grid)} points, {fell} fall, {after / total:.0%} of the "
            f"sim time after a fall: {min(whole):.2f} s whole, {min(ended):.2f} s to the fall "
            f"({min(whole) / min(ended):.2f}x; best of {rounds} interleaved)")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(duration: float = 80.0, ros: bool = False, batch: bool = False) -> int:
    if batch:
        return batch_main()
    if ros:
        try:
            from hopper_sim.app.bench_ros import main as ros_main
        except ImportError as exc:
            print(f"hopper bench --ros: the ROS node suite is not available ({exc})")
            return 2
        return ros_main()
    from hopper_control.controller import HopperController
    from hopper_control.sensing import Sensed
    from hopper_sim.physics.sim import Simulator
    from hopper_sim.run import runner
    from hopper_sim.run.scenario import load
    from hopper_sim.run.wire import sensed_from_row

    print("hopper bench (one core, single hopper)")
    sc = load("fig5")
    sc.duration = duration
    runner.run(load("fig2"))  # compile/load the numba kernels outside the timings
    res = runner.run(sc)
    print(f"closed loop fig5 {duration:g} s: {res.wall_s:.3f} s wall, "
          f"{duration / res.wall_s:.0f}x real time, {res.wall_s / res.n * 1e6:.2f} us/tick")
    _closed_vs_core(load("fig11"))

    taus, chis = res.cmd_tau, res.cmd_chi
    init = runner.initial_state(Simulator(sc.sim), sc.initial)

    def open_loop() -> tuple[np.ndarray, float]:
        sim = Simulator(sc.sim)
        sim.reset(init)
        t0 = time.perf_counter()
        rec = sim.run_open_loop(taus, chis)
        return rec, time.perf_counter() - t0

    open_loop()
    rec, wall = min((open_loop() for _ in range(3)), key=lambda x: x[1])
    print(f"physics core, batch ({_setting(sc)}): {wall:.3f} s wall, "
          f"{duration / wall:.0f}x real time, {wall / len(taus) * 1e6:.2f} us/tick")

    sim = Simulator(sc.sim)
    tau_l, chi_l = taus.tolist(), chis.tolist()   # Python floats, as the runner passes
    rec1 = np.empty((len(tau_l), rec.shape[1]))
    wall_py = min(_replay(sim, init, tau_l, chi_l, rec1) for _ in range(3))
    print(f"physics core, one tick per Python call: {wall_py:.3f} s wall, "
          f"{duration / wall_py:.0f}x real time, {wall_py / len(taus) * 1e6:.2f} us/tick")
    # Accuracy: the same closed loop (same controller) with a 64x finer step.  An
    # open-loop replay of recorded commands is no accuracy test: a command timed for
    # one trajectory meets the other a fraction of a millisecond off its event.
    ref = _apexes(runner.run(load("fig5", REFERENCE)))
    for label, over in (("default", {}), *SETTINGS):
        r2 = runner.run(load("fig5", over))
        a2 = _apexes(r2)
        m = min(len(a2), len(ref))
        err = np.abs(a2[:m] - ref[:m])
        print(f"accuracy, {label} ({_setting(r2.scenario)}) vs 64 per tick (closed loop fig5, "
              f"{m} hops): max apex error {err.max():.2e} m, median {np.median(err):.1e} m, "
              f"closed loop {r2.scenario.duration / r2.wall_s:.0f}x real time")

    ctl = HopperController(sc.control, sc.sim.model, sc.sim.actuator)
    sensed = [sensed_from_row(row.tolist(), Sensed()) for row in runner.record_rows(res)[:20000]]
    t0 = time.perf_counter()
    for s in sensed:
        ctl.update(s)
    per_call = (time.perf_counter() - t0) / len(sensed) * 1e6
    print(f"controller: {per_call:.2f} us per update() call")

    from hopper_sim.run.bag import write_recording
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = runner.run(sc)
        n = write_recording(Path(tmp) / "bag", r)
        wall_e2e = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in (Path(tmp) / "bag").rglob("*") if f.is_file())
    print(f"hopper run fig5 end to end with the 1 kHz bag: {wall_e2e:.2f} s wall, "
          f"{duration / wall_e2e:.0f}x real time ({n} messages, {size / 1e6:.0f} MB)")
    return 0
