"""Hybrid integration: fixed-step Runge-Kutta inside smooth phases, events located exactly.

One *tick* (1 ms by default) advances the state under constant inputs (hip
torque, actuator target, push force: a zero-order hold, as a digital controller
applies them).  Inside a tick, ``substeps`` Runge-Kutta steps are taken, and
``stop_refine`` times as many while the leg is on its mechanical stop; when a step
ends with a guard violated, the crossing is located by the Illinois method on the
step length to ``event_tol`` seconds, the step is cut there (on the far side of the
guard), the reset is applied, and integration continues.

The method (``integrator.method``) is Butcher's 7-stage method of order 6 (rk6,
the default) or the classical RK4.  Why order 6, and why the stop gets shorter
steps: the stop (K_L2 = 1e5 N/m between leg and body, 0.8 kg effective: 354
rad/s, against the ground's 112) is the model's fastest mode, and nearly all of
the truncation error of a hopping run is made in the tens of milliseconds after
each lift-off while the leg rings on it (``hopper bench --batch`` prints the apex
errors of each setting).  On an undamped oscillator rk6's amplitude grows by about
(omega h)^8 / 1512 a step where RK4's decays by (omega h)^6 / 72: 1e-9 a step for
the stop at the default steps, far below the stop's own damping (B_L2: 3.5 % a step).

Guards and resets come in named pairs:

=================  ==========================  ===================================
event              guard (crossed when)        reset
=================  ==========================  ===================================
TOUCHDOWN          y0 < 0 in flight            contact on, x_td = x0 (Sec. II)
LIFT-OFF           y0 > 0 in contact           contact off
SPRING->STOP       s = k0 - w + chi < 0        leg force law: stop (eq. 45)
STOP->SPRING       s > 0 on the stop           leg force law: spring
=================  ==========================  ===================================

Everything is deterministic: fixed steps (one length on the spring, one on the
stop), no adaptive control, no wall clock.
The packed core vector ``Z`` (layout below) is private to this module and
``hopper_sim.physics.sim``; users see :class:`hopper_sim.model.state.State`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hopper_sim.physics.dynamics import (
    ITH1,
    ITH2,
    IW,
    IX0,
    IY0,
    N_PARAMS,
    P_G,
    P_K0,
    P_KG,
    P_M1,
    P_M2,
    P_R1,
    P_R2,
    accelerations_of,
    energy_parts,
    ground_force,
    leg_force,
    sincos,
)

# --- layout of the packed core vector Z ---------------------------------------
Z_Y = 0          # 10 entries: q (5), q' (5)
Z_T = 10
Z_CONTACT = 11
Z_SPRING = 12
Z_XTD = 13
Z_PLAN = 14      # 8 entries: t0, p0, v0, a1, t1, a2, t2, target
Z_CHI = 22
Z_DCHI = 23
Z_FK = 24
Z_FX = 25
Z_FY = 26
Z_TAU = 27
Z_STATUS = 28
Z_ENERGY = 29
Z_ERESET = 30    # energy left in the horizontal ground spring at lift-offs, summed [J]
Z_T0 = 31        # time of the reset state; t = t0 + ticks * dt, not a running sum
Z_TICKS = 32     # ticks since reset
Z_SIZE = 33

# integrator configuration vector (IntegratorParams, packed by Simulator)
C_DT, C_SUBSTEPS, C_STOP_REFINE, C_ORDER, C_TOL, C_EMAX = range(6)
C_SIZE = 6
#: integrator.method -> the order the kernels dispatch on
ORDERS = {"rk4": 4, "rk6": 6}


def pack_config(ip) -> np.ndarray:
    """IntegratorParams -> the configuration vector C the kernels read."""
    return np.array([ip.dt, ip.substeps, ip.stop_refine, ORDERS[ip.method], ip.event_tol,
                     ip.max_energy], dtype=np.float64)


# actuator parameter vector
A_MIN, A_MAX, A_ACC, A_TAU = range(4)   # actuator limits: stroke, |chi''|, |tau|
A_SIZE = 4

# event kinds
EV_TOUCHDOWN, EV_LIFTOFF, EV_SPRING_TO_STOP, EV_STOP_TO_SPRING = 1, 2, 3, 4
EVENT_NAMES = {EV_TOUCHDOWN: "touchdown", EV_LIFTOFF: "lift-off",
               EV_SPRING_TO_STOP: "spring->stop", EV_STOP_TO_SPRING: "stop->spring"}
MAX_EVENTS = 32

# status codes
ST_OK, ST_NONFINITE, ST_ENERGY, ST_EVENTS = 0, 1, 2, 3
STATUS_NAMES = {ST_OK: "ok", ST_NONFINITE: "non-finite state",
                ST_ENERGY: "energy beyond bound", ST_EVENTS: "too many events in one tick"}

# recording columns written per tick by run_ticks (see hopper_sim.physics.sim.RECORD_COLUMNS)
R_T = 0
R_Y = 1          # 10 entries
R_CHI, R_DCHI, R_X2, R_Y2, R_DX2, R_DY2, R_TAU, R_FK, R_FX, R_FY, R_CONTACT = range(11, 22)
R_SIZE = 22


@njit(cache=True)
def actuator_eval(plan, t, A):
    """chi, chi' on the planned two-arc trajectory (eq. 2), held inside the stroke."""
    t0 = plan[0]
    p0 = plan[1]
    v0 = plan[2]
    a1 = plan[3]
    t1 = plan[4]
    a2 = plan[5]
    t2 = plan[6]
    if t >= t2:
        p = plan[7]
        v = 0.0
    elif t <= t1:
        d = t - t0
        p = p0 + v0 * d + 0.5 * a1 * d * d
        v = v0 + a1 * d
    else:
        d1 = t1 - t0
        p1 = p0 + v0 * d1 + 0.5 * a1 * d1 * d1
        v1 = v0 + a1 * d1
        d = t - t1
        p = p1 + v1 * d + 0.5 * a2 * d * d
        v = v1 + a2 * d
    if p < A[A_MIN]:
        return A[A_MIN], 0.0
    if p > A[A_MAX]:
        return A[A_MAX], 0.0
    return p, v


@njit(cache=True)
def actuator_plan(plan, t, p, v, target, A):
    """Time-optimal bounded-acceleration move from (p, v) at t to rest at target."""
    a = A[A_ACC]
    target = min(max(target, A[A_MIN]), A[A_MAX])
    dp = target - p
    x = dp - v * abs(v) / (2.0 * a)
    if x > 0.0:
        s = 1.0
    elif x < 0.0:
        s = -1.0
    elif v != 0.0:
        s = -1.0 if v > 0.0 else 1.0
    else:
        s = 1.0
    vp2 = s * a * dp + 0.5 * v * v
    vp = s * math.sqrt(vp2) if vp2 > 0.0 else 0.0
    t1 = t + max((vp - v) / (s * a), 0.0)
    plan[0] = t
    plan[1] = p
    plan[2] = v
    plan[3] = s * a
    plan[4] = t1
    plan[5] = -s * a
    plan[6] = t1 + abs(vp) / a
    plan[7] = target


@njit(cache=True)
def _deriv(v, t, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, k):
    """y' at state ``v`` and time t into row k of the stage array K.

    Elements, not slices: a slice is an array view numba reference-counts, and the
    three of them an evaluation took cost a quarter of its time.
    """
    chi, dchi = actuator_eval(plan, t, A)
    a0, a1, a2, a3, a4, _, _, _ = accelerations_of(
        v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], chi, dchi, contact,
        spring, x_td, tau, fpx, fpy, P)
    for i in range(5):
        K[k, i] = v[5 + i]
    K[k, 5] = a0
    K[k, 6] = a1
    K[k, 7] = a2
    K[k, 8] = a3
    K[k, 9] = a4


@njit(cache=True)
def _rk4(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp):
    """One classical RK4 step of length h into ``out``; K: (>= 4, 10) stages, tmp: (10,)."""
    _deriv(y, t, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 0)
    for i in range(10):
        tmp[i] = y[i] + 0.5 * h * K[0, i]
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 1)
    for i in range(10):
        tmp[i] = y[i] + 0.5 * h * K[1, i]
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 2)
    for i in range(10):
        tmp[i] = y[i] + h * K[2, i]
    _deriv(tmp, t + h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 3)
    for i in range(10):
        out[i] = y[i] + h / 6.0 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])


@njit(cache=True)
def _rk6(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp):
    """One step of Butcher's 7-stage method of order 6 into ``out``; K: (7, 10) stages.

    The tableau (J. C. Butcher, 1964, with rational coefficients; its order is
    checked by step halving in test_physics):
    c = (0, 1/3, 2/3, 1/3, 1/2, 1/2, 1), b = (11/120, 0, 27/40, 27/40, -4/15, -4/15,
    11/120).
    """
    _deriv(y, t, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 0)
    for i in range(10):
        tmp[i] = y[i] + h * (K[0, i] / 3.0)
    _deriv(tmp, t + h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 1)
    for i in range(10):
        tmp[i] = y[i] + h * (2.0 / 3.0 * K[1, i])
    _deriv(tmp, t + 2.0 * h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 2)
    for i in range(10):
        tmp[i] = y[i] + h * (K[0, i] / 12.0 + K[1, i] / 3.0 - K[2, i] / 12.0)
    _deriv(tmp, t + h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 3)
    for i in range(10):
        tmp[i] = y[i] + h * (-K[0, i] / 16.0 + 9.0 / 8.0 * K[1, i] - 3.0 / 16.0 * K[2, i]
                             - 3.0 / 8.0 * K[3, i])
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 4)
    for i in range(10):
        tmp[i] = y[i] + h * (9.0 / 8.0 * K[1, i] - 3.0 / 8.0 * K[2, i] - 3.0 / 4.0 * K[3, i]
                             + 0.5 * K[4, i])
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 5)
    for i in range(10):
        tmp[i] = y[i] + h * (9.0 / 44.0 * K[0, i] - 9.0 / 11.0 * K[1, i] + 63.0 / 44.0 * K[2, i]
                             + 18.0 / 11.0 * K[3, i] - 16.0 / 11.0 * K[5, i])
    _deriv(tmp, t + h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 6)
    for i in range(10):
        out[i] = y[i] + h * (11.0 / 120.0 * (K[0, i] + K[6, i]) + 27.0 / 40.0 * (K[2, i] + K[3, i])
                             - 4.0 / 15.0 * (K[4, i] + K[5, i]))


@njit(cache=True)
def _step(order, y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp):
    """One Runge-Kutta step of the configured order (4 or 6)."""
    if order == 6:
        _rk6(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp)
    else:
        _rk4(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp)


@njit(cache=True)
def _guards(y, t, contact, spring, plan, A, P):
    """(ground, leg) guard values; a value > 0 means that guard has been crossed."""
    g_ground = y[IY0] if contact else -y[IY0]
    chi, _ = actuator_eval(plan, t, A)
    s = P[P_K0] - y[IW] + chi
    g_leg = -s if spring else s
    return g_ground, g_leg


@njit(cache=True)
def _locate(order, y, t, h, which, fb, contact, spring, x_td, tau, fpx, fpy, plan, A, P, tol,
            ytmp, K, tmp):
    """Smallest step in (0, h] after which guard ``which`` (0 ground, 1 leg) is crossed;
    ``fb`` is that guard's value after the whole step h (the caller has taken it)."""
    a = 0.0
    b = h
    g0 = _guards(y, t, contact, spring, plan, A, P)
    fa = g0[which]
    side = 0
    for _ in range(100):
        if b - a <= tol:
            break
        if fb != fa:
            c = b - fb * (b - a) / (fb - fa)
        else:
            c = 0.5 * (a + b)
        if not (a < c < b):
            c = 0.5 * (a + b)
        _step(order, y, t, c, contact, spring, x_td, tau, fpx, fpy, plan, A, P, ytmp, K, tmp)
        fc = _guards(ytmp, t + c, contact, spring, plan, A, P)[which]
        if fc > 0.0:
            b = c
            fb = fc
            if side == 1:
                fa *= 0.5  # Illinois: keep the stale end from stalling convergence
            side = 1
        else:
            a = c
            fa = fc
            if side == -1:
                fb *= 0.5
            side = -1
    return b


@njit(cache=True)
def _finish(Z, tau, A, P, max_energy):
    """Refresh derived outputs (chi, forces, energy) and the status at Z's time."""
    y = Z[Z_Y:Z_Y + 10]
    t = Z[Z_T]
    plan = Z[Z_PLAN:Z_PLAN + 8]
    contact = Z[Z_CONTACT] != 0.0
    spring = Z[Z_SPRING] != 0.0
    chi, dchi = actuator_eval(plan, t, A)
    # the forces alone: the accelerations' mass solve is not needed for them
    F_K = leg_force(y[IW], y[5 + IW], chi, dchi, spring, P)
    Fx, Fy = ground_force(y[IX0], y[IY0], y[5 + IX0], y[5 + IY0], Z[Z_XTD], contact, P)
    Z[Z_CHI] = chi
    Z[Z_DCHI] = dchi
    Z[Z_FK] = F_K
    Z[Z_FX] = Fx
    Z[Z_FY] = Fy
    Z[Z_TAU] = tau
    ke, pg, pl, pgr = energy_parts(y[:5], y[5:], chi, contact, Z[Z_XTD], P)
    e = ke + pg + pl + pgr
    Z[Z_ENERGY] = e
    ok = math.isfinite(e)
    for i in range(10):
        ok = ok and math.isfinite(y[i])
    if not ok:
        Z[Z_STATUS] = ST_NONFINITE
    elif abs(e) > max_energy:
        Z[Z_STATUS] = ST_ENERGY


@njit(cache=True)
def tick(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k):
    """Advance Z by one tick of length C[C_DT] under constant inputs; returns the event
    count.

    On a blow-up Z[Z_STATUS] is set and Z is left at the last good state.
    """
    return tick_in(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k, np.empty((S_ROWS, 10)))


#: rows of tick_in's scratch: the state, the step's end, the event search's trial,
#: a stage's argument, the stages (rk6: seven)
S_ROWS = 11


@njit(cache=True)
def tick_in(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k, S):
    """:func:`tick` with its scratch ``S`` (S_ROWS x 10) given: loops that tick many
    times allocate it once, not per tick."""
    if Z[Z_STATUS] != ST_OK:
        return 0
    # the hip motor saturates (actuator.tau_max): no finite command can pump the model
    # to a blow-up, whoever sends it
    if tau > A[A_TAU]:
        tau = A[A_TAU]
    elif tau < -A[A_TAU]:
        tau = -A[A_TAU]
    plan = Z[Z_PLAN:Z_PLAN + 8]
    if chi_cmd != plan[7]:
        chi, dchi = actuator_eval(plan, Z[Z_T], A)
        actuator_plan(plan, Z[Z_T], chi, dchi, chi_cmd, A)
    y = S[0]
    y[:] = Z[Z_Y:Z_Y + 10]
    t = Z[Z_T]
    contact = Z[Z_CONTACT] != 0.0
    spring = Z[Z_SPRING] != 0.0
    x_td = Z[Z_XTD]
    dt = C[C_DT]
    tol = C[C_TOL]
    order = int(C[C_ORDER])
    t_end = Z[Z_T0] + (Z[Z_TICKS] + 1.0) * dt
    h_spring = dt / C[C_SUBSTEPS]
    h_stop = h_spring / C[C_STOP_REFINE]
    ynew = S[1]
    ytmp = S[2]
    tmp = S[3]
    K = S[4:]
    nev = 0
    while t_end - t > 1e-9 * dt:
        step = min(h_spring if spring else h_stop, t_end - t)
        if t_end - t - step < 1e-9 * dt:
            step = t_end - t  # land exactly on the tick boundary
        # end steps where the actuator's acceleration jumps (eq. 2's arcs meet), so
        # that each step sees a smooth chi(t) and keeps its order
        for k in (4, 6):
            if t + 1e-9 * dt < plan[k] < t + step - 1e-9 * dt:
                step = plan[k] - t
        _step(order, y, t, step, contact, spring, x_td, tau, fpx, fpy, plan, A, P, ynew, K,
              tmp)
        gg, gl = _guards(ynew, t + step, contact, spring, plan, A, P)
        if gg > 0.0 or gl > 0.0:
            cut = step
            if gg > 0.0:
                cut = min(cut, _locate(order, y, t, step, 0, gg, contact, spring, x_td, tau,
                                       fpx, fpy, plan, A, P, tol, ytmp, K, tmp))
            if gl > 0.0:
                cut = min(cut, _locate(order, y, t, step, 1, gl, contact, spring, x_td, tau,
                                       fpx, fpy, plan, A, P, tol, ytmp, K, tmp))
            _step(order, y, t, cut, contact, spring, x_td, tau, fpx, fpy, plan, A, P, ynew, K,
                  tmp)
            step = cut
            gg, gl = _guards(ynew, t + step, contact, spring, plan, A, P)
            if nev + 2 > ev_t.shape[0]:
                Z[Z_STATUS] = ST_EVENTS
                return nev
            if gg > 0.0:
                contact = not contact
                ev_t[nev] = t + step
                if contact:
                    x_td = ynew[IX0]
                    ev_k[nev] = EV_TOUCHDOWN
                else:
                    # The model drops the horizontal ground spring at lift-off (its rest
                    # point is reset at the next touchdown): book its energy as a loss.
                    dx = ynew[IX0] - x_td
                    Z[Z_ERESET] += 0.5 * P[P_KG] * (dx * dx + ynew[IY0] * ynew[IY0])
                    ev_k[nev] = EV_LIFTOFF
                nev += 1
            if gl > 0.0:
                spring = not spring
                ev_t[nev] = t + step
                ev_k[nev] = EV_STOP_TO_SPRING if spring else EV_SPRING_TO_STOP
                nev += 1
        for i in range(10):
            y[i] = ynew[i]
        t += step
        bad = False
        for i in range(10):
            if not math.isfinite(y[i]):
                bad = True
        if bad:
            Z[Z_STATUS] = ST_NONFINITE
            return nev
    Z[Z_Y:Z_Y + 10] = y
    Z[Z_T] = t_end
    Z[Z_TICKS] += 1.0
    Z[Z_CONTACT] = 1.0 if contact else 0.0
    Z[Z_SPRING] = 1.0 if spring else 0.0
    Z[Z_XTD] = x_td
    _finish(Z, tau, A, P, C[C_EMAX])
    return nev


@njit(cache=True)
def record_row(Z, P, row):
    """Fill one recording row (R_* layout) from Z: time, coordinates, body CG, forces."""
    y = Z[Z_Y:Z_Y + 10]
    row[R_T] = Z[Z_T]
    for i in range(10):
        row[R_Y + i] = y[i]
    th1 = y[ITH1]
    th2 = y[ITH2]
    w = y[IW]
    s1, c1 = sincos(th1)
    s2, c2 = sincos(th2)
    r2 = P[P_R2]
    d1 = y[5 + ITH1]
    d2 = y[5 + ITH2]
    dw = y[5 + IW]
    row[R_CHI] = Z[Z_CHI]
    row[R_DCHI] = Z[Z_DCHI]
    row[R_X2] = y[IX0] + w * s1 + r2 * s2
    row[R_Y2] = y[IY0] + w * c1 + r2 * c2
    row[R_DX2] = y[5 + IX0] + dw * s1 + w * c1 * d1 + r2 * c2 * d2
    row[R_DY2] = y[5 + IY0] + dw * c1 - w * s1 * d1 - r2 * s2 * d2
    row[R_TAU] = Z[Z_TAU]
    row[R_FK] = Z[Z_FK]
    row[R_FX] = Z[Z_FX]
    row[R_FY] = Z[Z_FY]
    row[R_CONTACT] = Z[Z_CONTACT]


# --- packed workspace: one array per call keeps numba's dispatch cheap ----------
# (numba unboxes every array argument on every call; the runner calls once per tick)
W_Z = 0
W_P = Z_SIZE
W_A = W_P + N_PARAMS
W_CFG = W_A + A_SIZE     # the integrator configuration C (C_SIZE entries)
W_EVT = W_CFG + C_SIZE   # MAX_EVENTS event times
W_EVK = W_EVT + MAX_EVENTS   # MAX_EVENTS event kinds (as floats)
W_SIZE = W_EVK + MAX_EVENTS


@njit(cache=True)
def tick_packed(W, tau, chi_cmd, rec, i):
    """tick + record_row into rec[i] with everything in the workspace W.

    Returns the event count n, or -(n + 1) if the tick failed (Z_STATUS not OK,
    nothing recorded): the caller learns both from one integer.
    """
    Z = W[W_Z:W_Z + Z_SIZE]
    P = W[W_P:W_P + N_PARAMS]
    A = W[W_A:W_A + A_SIZE]
    ev_t = W[W_EVT:W_EVT + MAX_EVENTS]
    ev_k = np.empty(MAX_EVENTS, dtype=np.int64)
    chi_cmd = min(max(chi_cmd, A[A_MIN]), A[A_MAX])
    n = tick(Z, P, A, W[W_CFG:W_CFG + C_SIZE], tau, chi_cmd, 0.0, 0.0, ev_t, ev_k)
    for k in range(n):
        W[W_EVK + k] = ev_k[k]
    if Z[Z_STATUS] != ST_OK:
        return -(n + 1)
    record_row(Z, P, rec[i])
    return n


@njit(cache=True)
def run_ticks(Z, P, A, C, taus, chis, rec):
    """Open loop: apply taus[k], chis[k] for tick k, fill rec[k]; returns ticks done."""
    ev_t = np.empty(MAX_EVENTS)
    ev_k = np.empty(MAX_EVENTS, dtype=np.int64)
    S = np.empty((S_ROWS, 10))
    n = taus.shape[0]
    for k in range(n):
        tick_in(Z, P, A, C, taus[k], chis[k], 0.0, 0.0, ev_t, ev_k, S)
        if Z[Z_STATUS] != ST_OK:
            return k
        record_row(Z, P, rec[k])
    return n


__all__ = ["tick", "run_ticks", "record_row", "actuator_eval", "actuator_plan",
           "EVENT_NAMES", "STATUS_NAMES", "P_G", "P_M1", "P_M2", "P_R1"]
