"""The batch engine: many closed-loop hoppers in one compiled loop, reduced to hops.

``run_batch(scenarios) -> [PointResult]``: each scenario (its own parameters,
initial state and schedule) is one hopper; all of them are advanced by one
numba function, ``prange`` across blocks of up to ``BLOCK`` hoppers (every core
busy, at least one block per thread), a block tick by tick for all its hoppers at
once, so that their physics ticks are taken together
(``integrator.tick_many``: stage by stage, each stage one loop over the block's
hoppers, which the compiler vectorises; each hopper's tick is ``tick_in``'s bit
for bit).  Per tick and hopper it does what :func:`hopper_sim.run.runner.run`
does, with the same compiled functions and in the same order:

1. the sample row of the state (``integrator.record_row``),
2. schedule entries due at the row's time (``schedule.is_due``'s rule),
3. the sensed sample through the message conversions (``wire.row_sensed``),
4. the controller (``hopper_control.kernel.step_sensed``: the law HopperController
   wraps),
5. the physics tick (``integrator.tick_many`` for the block, i.e. ``tick_in`` for
   each, with the runner's clamp of the actuator target to the stroke).

No 1 kHz arrays come out: per hop the numbers of :func:`metrics.hops` (computed
as it computes them, numpy's pairwise summation included, so they are equal to
the last bit) and the sample rows at its touchdown and lift-off; the first
sample past the fall limits (:func:`metrics.find_fall`'s rule on the recorded
state, as ``Run.fall``); the setpoints; and why the integrator stopped, if it did.

Schedules may change controller, model and actuator parameters (all of
config/scenarios: Fig. 6 switches gravity on); a change of the integrator's
parameters mid-run (its rate, method, steps, tolerance, energy bound) is refused with
:class:`BatchError` before anything runs.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from hopper_control import kernel
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.dynamics import ITH1, ITH2, IW, IY0, pack_model
from hopper_sim.physics.sim import Simulator
from hopper_sim.run import wire
from hopper_sim.run.metrics import Fall, Hop
from hopper_sim.run.runner import SETPOINT_KINDS, initial_state
from hopper_sim.run.scenario import Scenario, split_overrides
from hopper_sim.run.schedule import is_due

_row_sensed = njit(cache=True, error_model="numpy")(wire.row_sensed)
_is_due = njit(cache=True, error_model="numpy")(is_due)
_MEM_THETA2_D = int(kernel.Mem.THETA2_D)


class BatchError(ValueError):
    """A scenario the batch engine cannot run (the message says which and why)."""


# --- per-hop output record (floats) ---------------------------------------------------
H_TD, H_LO, H_NEXT_TD, H_APEX_HIP, H_APEX_FOOT, H_TD_SPEED, H_MEAN_SPEED, H_TH2_MEAN, \
    H_TH2_MAXABS = range(9)
H_ROW_TD = 9                       #: R_SIZE entries: the sample row at touchdown
H_ROW_LO = H_ROW_TD + ig.R_SIZE    #: the sample row at lift-off
H_SIZE = H_ROW_LO + ig.R_SIZE

# --- per-point status record ----------------------------------------------------------
O_HOPS, O_STATUS, O_T_END, O_FALL_I, O_FALL_T, O_FALL_TH2, O_FALL_HIP, O_FALL_LAST_T, \
    O_OVERFLOW, O_TICKS = range(10)
O_SIZE = 10

_TICKS_PER_HOP = 200   #: first guess of the hop buffer: one hop per 200 ticks
_RERUN_CHUNK = 16      #: points with more hops than that rerun this many at a time

# --- schedule entries, flattened over all points -------------------------------------
E_T, E_SIM, E_THETA2_RESET, E_THETA2_D = range(4)
E_SIZE = 4


@dataclass
class PointResult:
    """One hopper of a batch: what a sweep keeps of a run."""

    hops: list[Hop]                          #: as metrics.hops gives them from the full run
    fall: Fall | None                        #: as Run.fall (metrics.find_fall) gives it
    setpoints: list[tuple[float, str, float]]  #: (t, kind, value), as Run.setpoints
    t_end: float                             #: time of the last sample [s] (until_fall: the fall's)
    diverged: str | None = None              #: why the integrator stopped early, or None
    #: per hop, the sample row (RECORD_COLUMNS; tau = the command answering it, as in
    #: Run.tau) at its touchdown and at its lift-off: shape (hops, 2, R_SIZE)
    event_rows: np.ndarray = field(default_factory=lambda: np.empty((0, 2, ig.R_SIZE)))
    ticks: int = 0                           #: samples computed (hopper-ticks)


# --- the compiled loop ----------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _pairwise_leaf(a, lo, n):
    """numpy's pairwise_sum for n <= 128: eight running sums, then the rest in order."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[lo + i]
        return r
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += a[lo + i]
        i += 1
    return r


_PW_BLOCK = 128     # numpy's PW_BLOCKSIZE
_PW_DEPTH = 64      # split levels: far beyond any array


@njit(cache=True, error_model="numpy")
def _pairwise_sum(a, lo, n):
    """numpy's pairwise summation of a[lo:lo+n] (np.add.reduce, hence np.mean), same order.

    numpy halves a block of more than 128 (the half a multiple of 8) and adds the two
    sums; that recursion is walked here with a stack (numba cannot cache a recursive
    function).
    """
    if n <= _PW_BLOCK:
        return _pairwise_leaf(a, lo, n)
    st_lo = np.empty(_PW_DEPTH, dtype=np.int64)
    st_n = np.empty(_PW_DEPTH, dtype=np.int64)
    st_stage = np.empty(_PW_DEPTH, dtype=np.int64)
    vals = np.empty(_PW_DEPTH + 1)
    nv = 0
    top = 0
    st_lo[0], st_n[0], st_stage[0] = lo, n, 0
    while top >= 0:
        b, m = st_lo[top], st_n[top]
        if m <= _PW_BLOCK:
            vals[nv] = _pairwise_leaf(a, b, m)
            nv += 1
            top -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        stage = st_stage[top]
        st_stage[top] = stage + 1
        if stage == 0:           # the first half
            top += 1
            st_lo[top], st_n[top], st_stage[top] = b, n2, 0
        elif stage == 1:         # the second half
            top += 1
            st_lo[top], st_n[top], st_stage[top] = b + n2, m - n2, 0
        else:                    # both done: first + second
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            top -= 1
    return vals[0]


# Per-point scalars of a block's loop (one row per point of the block): the locals
# of the runner's loop that outlive a tick.
S_I, S_N, S_NB, S_HAVE_TD, S_HAVE_LO, S_T_TD, S_T_LO, S_MAX_HIP, S_MAX_FOOT, S_HOPS, \
    S_FALL_I, S_PREV_C, S_PREV_T, S_NEXT_E = range(14)
S_SIZE = 14
#: points stepped together (integrator.tick_many): enough for the vector loops to pay,
#: few enough that the block's state stays in the core's caches
BLOCK = 64


@njit(cache=True, error_model="numpy", inline="always")
def _sample(j, q, Z, P, A, mem, prm, rows, st, buf_dx, buf_th, dt, fall_lim, e_off, E, EP, EA,
            Eprm, hops_out, status, applied):
    """Point j (row q of its block's arrays) at its sample rows[0, q]: the schedule
    entries due, the controller, the reductions of the sample (metrics.hops,
    metrics.find_fall); returns the command (tau, chi_cmd) the tick after it gets.  The
    runner's loop body, up to its physics tick (inlined into _block_loop, whose
    arrays carry no reference count, so its row views cost nothing)."""
    t = rows[0, q, ig.R_T]
    next_e = int(st[q, S_NEXT_E])
    end_e = e_off[j + 1]
    while next_e < end_e and _is_due(t, E[next_e, E_T], dt):
        if E[next_e, E_SIM] != 0.0:
            # Simulator.set_params: new model and actuator, the move re-planned
            P[q] = EP[next_e]
            A[q] = EA[next_e]
            plan = Z[q, ig.Z_PLAN:ig.Z_PLAN + 8]
            chi, dchi = ig.actuator_eval(plan, Z[q, ig.Z_T], A[q])
            ig.actuator_plan(plan, Z[q, ig.Z_T], chi, dchi, plan[7], A[q])
        prm[q] = Eprm[next_e]
        if E[next_e, E_THETA2_RESET] != 0.0:
            mem[q, _MEM_THETA2_D] = E[next_e, E_THETA2_D]
        applied[next_e] = t
        next_e += 1
    st[q, S_NEXT_E] = next_e
    row = rows[0, q]
    tau, chi_cmd = kernel.step_sensed(mem[q], prm[q], _row_sensed(row))
    # --- reductions of the sample (metrics.hops, metrics.find_fall) ---
    i = int(st[q, S_I])
    y0 = row[ig.R_Y + IY0]
    th2 = row[ig.R_Y + ITH2]
    hip = y0 + row[ig.R_Y + IW] * math.cos(row[ig.R_Y + ITH1])
    if st[q, S_FALL_I] < 0 and not (abs(th2) <= fall_lim[j, 0] and hip >= fall_lim[j, 1]):
        st[q, S_FALL_I] = i
        status[j, O_FALL_T] = t
        status[j, O_FALL_TH2] = th2
        status[j, O_FALL_HIP] = hip
        status[j, O_FALL_LAST_T] = st[q, S_PREV_T]
    c = row[ig.R_CONTACT]
    nb = int(st[q, S_NB])
    cap = hops_out.shape[1]
    if i > 0 and c != st[q, S_PREV_C]:
        if c != 0.0:                       # touchdown sample
            if st[q, S_HAVE_TD] != 0.0 and st[q, S_HAVE_LO] != 0.0:
                hops = int(st[q, S_HOPS])
                if hops < cap:
                    h = hops_out[j, hops]
                    h[H_TD] = st[q, S_T_TD]
                    h[H_LO] = st[q, S_T_LO]
                    h[H_NEXT_TD] = t
                    h[H_APEX_HIP] = st[q, S_MAX_HIP]
                    h[H_APEX_FOOT] = st[q, S_MAX_FOOT]
                    h[H_TD_SPEED] = buf_dx[q, 0]
                    h[H_MEAN_SPEED] = _pairwise_sum(buf_dx[q], 0, nb) / nb
                    h[H_TH2_MEAN] = _pairwise_sum(buf_th[q], 0, nb) / nb
                    m = 0.0
                    for k in range(nb):
                        a = abs(buf_th[q, k])
                        if a > m:
                            m = a
                    h[H_TH2_MAXABS] = m
                    h[H_ROW_TD:H_ROW_TD + ig.R_SIZE] = rows[1, q]
                    h[H_ROW_LO:H_ROW_LO + ig.R_SIZE] = rows[2, q]
                else:
                    status[j, O_OVERFLOW] = 1.0
                st[q, S_HOPS] = hops + 1
            st[q, S_HAVE_TD] = 1.0
            st[q, S_HAVE_LO] = 0.0
            st[q, S_T_TD] = t
            nb = 0
            rows[1, q] = row
            rows[1, q, ig.R_TAU] = tau
        elif st[q, S_HAVE_TD] != 0.0:         # lift-off sample of a stride
            st[q, S_HAVE_LO] = 1.0
            st[q, S_T_LO] = t
            st[q, S_MAX_HIP] = -math.inf
            st[q, S_MAX_FOOT] = -math.inf
            rows[2, q] = row
            rows[2, q, ig.R_TAU] = tau
    if st[q, S_HAVE_TD] != 0.0:
        buf_dx[q, nb] = row[ig.R_DX2]
        buf_th[q, nb] = th2
        nb += 1
        if st[q, S_HAVE_LO] != 0.0:
            if hip > st[q, S_MAX_HIP]:
                st[q, S_MAX_HIP] = hip
            if y0 > st[q, S_MAX_FOOT]:
                st[q, S_MAX_FOOT] = y0
    st[q, S_NB] = nb
    st[q, S_PREV_C] = c
    st[q, S_PREV_T] = t
    st[q, S_I] = i + 1
    return tau, min(max(chi_cmd, A[q, ig.A_MIN]), A[q, ig.A_MAX])   # as Simulator.step_record


@njit(cache=True, error_model="numpy")
def _run_block(b0, b1, Z0, P0, A0, cfg, mem0, prm0, n_ticks, fall_lim, e_off, E, EP, EA, Eprm,
               hops_out, status, applied, until_fall):
    """Points b0..b1-1 from their initial states, each for its n_ticks samples: the
    runner's loop, tick by tick for all of them at once, their physics ticks together
    (integrator.tick_many: each point's tick is tick_in's, bit for bit)."""
    nq = b1 - b0
    Z = Z0[b0:b1].copy()
    P = P0[b0:b1].copy()
    A = A0[b0:b1].copy()
    C = cfg[b0:b1].copy()
    mem = mem0[b0:b1].copy()
    prm = prm0[b0:b1].copy()
    rows = np.empty((3, nq, ig.R_SIZE))        # the sample, at touchdown, at lift-off
    st = np.zeros((nq, S_SIZE))
    # the stride since the last touchdown sample (np.mean needs its values, not a sum):
    # one entry per sample, the rows grown together when one is full
    buf_dx = np.empty((nq, 1024))
    buf_th = np.empty((nq, 1024))
    taus = np.zeros(nq)
    chis = np.zeros(nq)
    going = np.empty(nq, dtype=np.int64)     # points still running, block rows
    stepping = np.empty(nq, dtype=np.int64)  # of those, the ones with a tick to take
    ev_t = np.empty(ig.MAX_EVENTS)
    ev_k = np.empty(ig.MAX_EVENTS, dtype=np.int64)
    S = np.empty((ig.S_ROWS, 10))
    TS, KA, L, idx = ig.lanes_scratch(nq)
    # The loop sees these arrays through aliases without a reference count: every row
    # view (Z[q], mem[q], ...) and every call that takes an array would otherwise count
    # it atomically, twice (docs/performance.md, "Reference counts, raise paths and the stop").
    # They live until _block_loop returns: its arguments.
    _block_loop(b0, nq, _unowned(Z), _unowned(P), _unowned(A), _unowned(C), _unowned(mem),
                _unowned(prm), _unowned(rows), _unowned(st), buf_dx, buf_th, _unowned(taus),
                _unowned(chis), _unowned(going), _unowned(stepping), _unowned(ev_t),
                _unowned(ev_k), _unowned(S), _unowned(TS), _unowned(KA), _unowned(L),
                _unowned(idx), n_ticks, fall_lim, e_off, E, EP, EA, Eprm, hops_out, status,
                applied, until_fall)


@njit(cache=True, error_model="numpy")
def _block_loop(b0, nq, Z, P, A, C, mem, prm, rows, st, buf_dx, buf_th, taus, chis, going,
                stepping, ev_t, ev_k, S, TS, KA, L, idx, n_ticks, fall_lim, e_off, E, EP, EA,
                Eprm, hops_out, status, applied, until_fall):
    """_run_block's loop over ticks, on its arrays.  ``until_fall``: a point ends at
    its first fallen sample (run_batch)."""
    n_going = 0
    for q in range(nq):
        j = b0 + q
        st[q, S_N] = n_ticks[j]
        st[q, S_FALL_I] = -1.0
        st[q, S_PREV_T] = math.nan
        st[q, S_NEXT_E] = e_off[j]
        ig.record_row(Z[q], P[q], rows[0, q])
        status[j, O_STATUS] = ig.ST_OK
        if n_ticks[j] > 0:
            going[n_going] = q
            n_going += 1
        else:
            _close(j, st[q], status)
    while n_going > 0:
        n_step = 0
        for k in range(n_going):
            q = going[k]
            j = b0 + q
            if st[q, S_NB] == buf_dx.shape[1]:
                buf_dx = _grown(buf_dx)
                buf_th = _grown(buf_th)
            taus[q], chis[q] = _sample(j, q, Z, P, A, mem, prm, rows, st, buf_dx, buf_th,
                                       C[q, ig.C_DT], fall_lim, e_off, E, EP, EA, Eprm,
                                       hops_out, status, applied)
            if st[q, S_I] < st[q, S_N] and not (until_fall and st[q, S_FALL_I] >= 0.0):
                stepping[n_step] = q
                n_step += 1
            else:
                _close(j, st[q], status)
        ig.tick_many(Z, P, A, C, taus, chis, stepping, n_step, ev_t, ev_k, S, TS, KA, L, idx)
        n_going = 0
        for k in range(n_step):
            q = stepping[k]
            j = b0 + q
            if Z[q, ig.Z_STATUS] != ig.ST_OK:
                status[j, O_STATUS] = Z[q, ig.Z_STATUS]
                _close(j, st[q], status)
                continue
            ig.record_row(Z[q], P[q], rows[0, q])
            going[n_going] = q
            n_going += 1


@intrinsic
def _unowned(typingctx, arr):
    """An alias of ``arr`` (same data, shape, strides) with no meminfo: numba counts no
    references to it or its views (NRT_incref of a null meminfo returns at once).  The
    caller keeps ``arr`` alive for as long as the alias is used."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = make_array(sig.args[0])(context, builder, value=args[0])
        out = make_array(sig.return_type)(context, builder)
        populate_array(out, data=src.data, shape=src.shape, strides=src.strides,
                       itemsize=src.itemsize, meminfo=None)
        return out._getvalue()

    return arr(arr), codegen


@njit(cache=True, error_model="numpy")
def _grown(buf):
    out = np.empty((buf.shape[0], 2 * buf.shape[1]))
    out[:, :buf.shape[1]] = buf
    return out


@njit(cache=True, error_model="numpy")
def _close(j, st, status):
    status[j, O_HOPS] = st[S_HOPS]
    status[j, O_T_END] = st[S_PREV_T]
    status[j, O_FALL_I] = st[S_FALL_I]
    status[j, O_TICKS] = st[S_I]


@njit(cache=True, error_model="numpy", parallel=True)
def _run_parallel(Z0, P0, A0, cfg, mem0, prm0, n_ticks, fall_lim, e_off, E, EP, EA, Eprm,
                  hops_out, status, applied, size, until_fall):
    n = Z0.shape[0]
    for b in prange((n + size - 1) // size):
        _run_block(b * size, min(n, (b + 1) * size), Z0, P0, A0, cfg, mem0, prm0, n_ticks,
                   fall_lim, e_off, E, EP, EA, Eprm, hops_out, status, applied, until_fall)


@njit(cache=True, error_model="numpy", nogil=True)
def _run_serial(Z0, P0, A0, cfg, mem0, prm0, n_ticks, fall_lim, e_off, E, EP, EA, Eprm,
                hops_out, status, applied, size, until_fall):
    n = Z0.shape[0]
    for b in range((n + size - 1) // size):
        _run_block(b * size, min(n, (b + 1) * size), Z0, P0, A0, cfg, mem0, prm0, n_ticks,
                   fall_lim, e_off, E, EP, EA, Eprm, hops_out, status, applied, until_fall)


def block_size(n: int, threads: int) -> int:
    """Points per block: at most BLOCK, and at least one block per thread."""
    blocks = max(-(-n // BLOCK), min(n, threads))
    return max(1, -(-n // blocks))


# --- packing the scenarios ----------------------------------------------------------------
@dataclass
class _Packed:
    arrays: tuple
    setpoints: list[list[tuple[float, str, float]]]
    schedules: list[list[tuple[float, list[tuple[str, float]]]]]   # due time, setpoints


def _entries(sc: Scenario):
    """The schedule as the parameters in force after each entry (the runner's _apply)."""
    sim, ctl = sc.sim, sc.control
    out = []
    for e in sc.schedule:
        sim_o, ctl_o = split_overrides(e.changes)
        if sim_o:
            new_sim = sim.with_overrides(sim_o)
            if new_sim.integrator != sim.integrator:
                keys = ", ".join(k for k in sim_o if k.startswith("integrator."))
                raise BatchError(f"{sc.name}: the schedule entry at t = {e.t:g} s changes the "
                                 f"integrator ({keys}): the batch engine keeps one tick grid "
                                 f"per run (runner.run follows such a schedule)")
            sim = new_sim
        theta2_reset = False
        if ctl_o:
            ctl = ctl.replace(**ctl_o)
            theta2_reset = kernel.theta2_d_follows_param(ctl, "theta2_d" in ctl_o)   # as set()
        out.append((e, sim, ctl, bool(sim_o), theta2_reset, ctl_o))
    return out


def _pack(scenarios: Sequence[Scenario]) -> _Packed:
    n = len(scenarios)
    Z0 = np.empty((n, ig.Z_SIZE))
    P0 = np.empty((n, len(pack_model(scenarios[0].sim.model))))
    A0 = np.empty((n, ig.A_SIZE))
    cfg = np.empty((n, ig.C_SIZE))
    mem0 = np.empty((n, kernel.N_MEM))
    prm0 = np.empty((n, kernel.N_PRM))
    n_ticks = np.empty(n, dtype=np.int64)
    fall_lim = np.empty((n, 2))
    e_off = np.zeros(n + 1, dtype=np.int64)
    E, EP, EA, Eprm = [], [], [], []
    setpoints, schedules = [], []
    for j, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise BatchError(f"point {j}: expected a Scenario, got {type(sc).__name__}")
        sim = Simulator(sc.sim)
        sim.reset(initial_state(sim, sc.initial))
        Z0[j] = sim._Z
        P0[j] = sim._P
        A0[j] = sim._A
        ip = sc.sim.integrator
        cfg[j] = sim._C
        kernel.reset_mem(mem0[j], sc.control, sc.sim.model, sc.sim.actuator)
        prm0[j] = kernel.pack_params(sc.control, sc.sim.model, sc.sim.actuator)
        n_ticks[j] = int(round(sc.duration * ip.rate_hz))
        fall_lim[j] = (sc.control.fall_theta2, sc.control.fall_hip)
        setpoints.append([(sim.t, kind, float(getattr(sc.control, kind)))
                          for kind in SETPOINT_KINDS.values()])
        sched = []
        for e, esim, ectl, has_sim, th2_reset, ctl_o in _entries(sc):
            E.append((e.t, 1.0 if has_sim else 0.0, 1.0 if th2_reset else 0.0, ectl.theta2_d))
            EP.append(pack_model(esim.model))
            a = esim.actuator
            EA.append((a.chi_min, a.chi_max, a.accel, a.tau_max))
            Eprm.append(kernel.pack_params(ectl, esim.model, esim.actuator))
            sched.append((e.t, [(kind, float(ctl_o[key.split(".", 1)[1]]))
                                for key, kind in SETPOINT_KINDS.items()
                                if key.split(".", 1)[1] in ctl_o]))
        schedules.append(sched)
        e_off[j + 1] = len(E)
    as2d = lambda rows, width: (np.array(rows, dtype=np.float64).reshape(-1, width)
                                if rows else np.empty((0, width)))
    arrays = (Z0, P0, A0, cfg, mem0, prm0, n_ticks, fall_lim, e_off, as2d(E, E_SIZE),
              as2d(EP, P0.shape[1]), as2d(EA, ig.A_SIZE), as2d(Eprm, kernel.N_PRM))
    return _Packed(arrays, setpoints, schedules)


def _due_sample(t0: float, dt: float, i: int, n: int, stamp: float) -> tuple[float, int]:
    """The time and index of the first of samples i..n-1 at which an entry stamped
    ``stamp`` is due (schedule.is_due), or (nan, n): sample i is at t0 + i dt, as the
    integrator counts it (``_tick_end``), so the time is the one the run would give."""
    i = max(i, int((stamp - t0) / dt) - 1)    # below the first due sample: 2 t >= 2 s - dt
    while i < n:
        t = ig._tick_end.py_func(t0, float(i - 1), dt)
        if is_due(t, stamp, dt):
            return t, i
        i += 1
    return math.nan, n


def _results(scenarios, packed: _Packed, hops_out, status, applied,
             until_fall: bool = False) -> list[PointResult]:
    out = []
    for j, sc in enumerate(scenarios):
        st = status[j]
        nh = min(int(st[O_HOPS]), hops_out.shape[1])   # fewer: overflowed, run again
        hh = hops_out[j, :nh]
        hops = [Hop(t_touchdown=float(h[H_TD]), t_liftoff=float(h[H_LO]),
                    t_next_touchdown=float(h[H_NEXT_TD]), stance_time=float(h[H_LO] - h[H_TD]),
                    flight_time=float(h[H_NEXT_TD] - h[H_LO]), apex_hip=float(h[H_APEX_HIP]),
                    apex_foot=float(h[H_APEX_FOOT]), touchdown_speed=float(h[H_TD_SPEED]),
                    mean_speed=float(h[H_MEAN_SPEED]), theta2_mean=float(h[H_TH2_MEAN]),
                    theta2_maxabs=float(h[H_TH2_MAXABS]))
                for h in hh]
        fall = None
        if st[O_FALL_I] >= 0:
            th2, hip = float(st[O_FALL_TH2]), float(st[O_FALL_HIP])
            fall = Fall(t=float(st[O_FALL_T]),
                        cause="theta2" if not abs(th2) <= sc.control.fall_theta2 else "hip",
                        index=int(st[O_FALL_I]), theta2=th2, hip_y=hip,
                        last_good_t=float(st[O_FALL_LAST_T]))
        t_end = float(st[O_T_END])
        code = int(st[O_STATUS])
        sp = list(packed.setpoints[j])
        e0 = int(packed.arrays[8][j])
        # a point ended at its fall (until_fall): the entries after it, at the samples
        # the whole run would have applied them (the setpoints are the run's, whole)
        i_next = int(st[O_TICKS]) if until_fall and fall is not None and code == ig.ST_OK \
            else None
        for k, (stamp, changes) in enumerate(packed.schedules[j]):
            t = applied[e0 + k]
            if math.isnan(t) and i_next is not None:
                t, i_next = _due_sample(packed.arrays[0][j, ig.Z_T0],
                                        packed.arrays[3][j, ig.C_DT], i_next,
                                        int(packed.arrays[6][j]), stamp)
            if math.isnan(t):                 # not reached (the run diverged first)
                break
            sp.extend((float(t), kind, v) for kind, v in changes)
        diverged = None if code == ig.ST_OK else \
            f"{ig.STATUS_NAMES[code]} after t = {t_end:.6f} s"
        rows = np.ascontiguousarray(hh[:, H_ROW_TD:H_SIZE]).reshape(nh, 2, ig.R_SIZE)
        out.append(PointResult(hops, fall, sp, t_end, diverged, rows, int(st[O_TICKS])))
    return out


def _run(scenarios: list[Scenario], parallel: bool, cap: int | None,
         until_fall: bool = False) -> list[PointResult]:
    packed = _pack(scenarios)
    n_ticks = packed.arrays[6]
    if cap is None:
        # room for one hop per 0.2 s (this model's hops last ~0.6 s); the rare point
        # with more runs again with the certain bound (a hop takes two samples at least)
        cap = int(n_ticks.max() // _TICKS_PER_HOP + 16)
    hops_out = np.empty((len(scenarios), cap, H_SIZE))
    status = np.zeros((len(scenarios), O_SIZE))
    applied = np.full(len(packed.arrays[9]), np.nan)
    if parallel and len(scenarios) > 1:
        _run_parallel(*packed.arrays, hops_out, status, applied,
                      block_size(len(scenarios), numba.get_num_threads()), until_fall)
    else:
        _run_serial(*packed.arrays, hops_out, status, applied, block_size(len(scenarios), 1),
                    until_fall)
    results = _results(scenarios, packed, hops_out, status, applied, until_fall)
    over = np.flatnonzero(status[:, O_OVERFLOW] != 0.0)
    for k in range(0, len(over), _RERUN_CHUNK):      # in chunks: memory stays bounded
        chunk = over[k:k + _RERUN_CHUNK]
        again = _run([scenarios[j] for j in chunk], parallel,
                     int(n_ticks[chunk].max() // 2 + 2), until_fall)
        for j, r in zip(chunk, again):
            results[j] = r
    return results


def warm_up(parallel: bool = True) -> float:
    """Compile the engine's entry points, or load them from numba's cache (``cache=True``:
    ``__pycache__``), on two points of two ticks; returns the seconds it took.  A first
    run in a checkout compiles for minutes: a host times its work after this.
    ``parallel``: also the prange loop run_batch takes for several points."""
    import time

    from hopper_sim.run.scenario import load
    t0 = time.perf_counter()
    sc = load("fig2")
    sc.duration = 2.0 / sc.sim.integrator.rate_hz
    run_batch([sc], parallel=False)
    if parallel:
        run_batch([sc, sc])
    return time.perf_counter() - t0


def run_batch(scenarios: Sequence[Scenario], parallel: bool = True,
              until_fall: bool = False) -> list[PointResult]:
    """Run every scenario closed loop (controller kernel + physics tick), one result each.

    ``until_fall`` True ends a point at its first fallen sample (``fall``): its fall
    and setpoints are those of the whole run (the setpoints due later at the samples
    the run would have applied them), its hops the run's up to the fall
    (``metrics.hops_until``), ``t_end`` and ``ticks`` its fall's.
    What a fallen hopper does after is not the paper's model of anything (the body
    may pass through the ground, which only the foot touches) and costs more than
    hopping (its tumbling is event after event), and a sweep's row reads nothing
    after the fall; a point that would have diverged after its fall is then a fall.

    ``parallel`` False runs the points one after another on the calling thread,
    without the GIL (for hosts that bring their own parallelism, e.g. the threads of
    a Dask worker: numba's default thread pool must not be entered from two threads
    of one process at once).  A point whose integrator
    diverges ends there with ``diverged`` set; it never raises.  BatchError: a
    scenario the engine cannot run (a schedule that changes the integrator).
    """
    scenarios = list(scenarios)
    return _run(scenarios, parallel, None, until_fall) if scenarios else []
