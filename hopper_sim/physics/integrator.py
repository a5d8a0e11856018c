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
stop), no adaptive control, no wall clock.  Every kernel is compiled with numpy's
error model: a division by zero gives inf or nan, which the blow-up check reports
(ST_NONFINITE), and no raise path keeps numba from pruning reference counts.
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
    energy_parts_of,
    ground_force,
    leg_force,
    model_tuple,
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


@njit(cache=True, error_model="numpy")
def actuator_eval(plan, t, A):
    """chi, chi' on the planned two-arc trajectory (eq. 2), held inside the stroke."""
    return actuator_eval_of(plan[0], plan[1], plan[2], plan[3], plan[4], plan[5], plan[6],
                            plan[7], t, A[A_MIN], A[A_MAX])


@njit(cache=True, error_model="numpy", inline="always")
def actuator_eval_of(t0, p0, v0, a1, t1, a2, t2, target, t, chi_min, chi_max):
    """:func:`actuator_eval` from the plan's entries as scalars (loops over many hoppers)."""
    if t >= t2:
        p = target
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
    if p < chi_min:
        return chi_min, 0.0
    if p > chi_max:
        return chi_max, 0.0
    return p, v


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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


# Butcher's 7-stage method of order 6 (J. C. Butcher, 1964, rational coefficients; its
# order is checked by step halving in test_physics): c = (0, 1/3, 2/3, 1/3, 1/2, 1/2, 1),
# b = (11/120, 0, 27/40, 27/40, -4/15, -4/15, 11/120).  One element of each stage's
# argument and of the result, shared by the step of one hopper (_rk6) and of many
# (_combine_many), so that both make the same operations in the same order.
@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg1(y, h, k0):
    return y + h * (k0 / 3.0)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg2(y, h, k1):
    return y + h * (2.0 / 3.0 * k1)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg3(y, h, k0, k1, k2):
    return y + h * (k0 / 12.0 + k1 / 3.0 - k2 / 12.0)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg4(y, h, k0, k1, k2, k3):
    return y + h * (-k0 / 16.0 + 9.0 / 8.0 * k1 - 3.0 / 16.0 * k2 - 3.0 / 8.0 * k3)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg5(y, h, k1, k2, k3, k4):
    return y + h * (9.0 / 8.0 * k1 - 3.0 / 8.0 * k2 - 3.0 / 4.0 * k3 + 0.5 * k4)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_arg6(y, h, k0, k1, k2, k3, k5):
    return y + h * (9.0 / 44.0 * k0 - 9.0 / 11.0 * k1 + 63.0 / 44.0 * k2 + 18.0 / 11.0 * k3
                    - 16.0 / 11.0 * k5)


@njit(cache=True, error_model="numpy", inline="always")
def _rk6_end(y, h, k0, k2, k3, k4, k5, k6):
    return y + h * (11.0 / 120.0 * (k0 + k6) + 27.0 / 40.0 * (k2 + k3) - 4.0 / 15.0 * (k4 + k5))


@njit(cache=True, error_model="numpy")
def _rk6(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp):
    """One step of Butcher's rk6 (above) into ``out``; K: (7, 10) stages."""
    _deriv(y, t, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 0)
    for i in range(10):
        tmp[i] = _rk6_arg1(y[i], h, K[0, i])
    _deriv(tmp, t + h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 1)
    for i in range(10):
        tmp[i] = _rk6_arg2(y[i], h, K[1, i])
    _deriv(tmp, t + 2.0 * h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 2)
    for i in range(10):
        tmp[i] = _rk6_arg3(y[i], h, K[0, i], K[1, i], K[2, i])
    _deriv(tmp, t + h / 3.0, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 3)
    for i in range(10):
        tmp[i] = _rk6_arg4(y[i], h, K[0, i], K[1, i], K[2, i], K[3, i])
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 4)
    for i in range(10):
        tmp[i] = _rk6_arg5(y[i], h, K[1, i], K[2, i], K[3, i], K[4, i])
    _deriv(tmp, t + 0.5 * h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 5)
    for i in range(10):
        tmp[i] = _rk6_arg6(y[i], h, K[0, i], K[1, i], K[2, i], K[3, i], K[5, i])
    _deriv(tmp, t + h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, K, 6)
    for i in range(10):
        out[i] = _rk6_end(y[i], h, K[0, i], K[2, i], K[3, i], K[4, i], K[5, i], K[6, i])


@njit(cache=True, error_model="numpy")
def _step(order, y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp):
    """One Runge-Kutta step of the configured order (4 or 6)."""
    if order == 6:
        _rk6(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp)
    else:
        _rk4(y, t, h, contact, spring, x_td, tau, fpx, fpy, plan, A, P, out, K, tmp)


@njit(cache=True, error_model="numpy")
def _guards(y, t, contact, spring, plan, A, P):
    """(ground, leg) guard values; a value > 0 means that guard has been crossed."""
    chi, _ = actuator_eval(plan, t, A)
    return _guards_of(y[IY0], y[IW], chi, contact, spring, P[P_K0])


@njit(cache=True, error_model="numpy", inline="always")
def _guards_of(y0, w, chi, contact, spring, k0):
    """:func:`_guards` from the foot height, leg length and actuator as scalars."""
    g_ground = y0 if contact else -y0
    s = k0 - w + chi
    g_leg = -s if spring else s
    return g_ground, g_leg


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def _finish(Z, tau, A, P, max_energy):
    """Refresh derived outputs (chi, forces, energy) and the status at Z's time."""
    chi, dchi, F_K, Fx, Fy, e, status = _finish_of(
        Z[Z_Y], Z[Z_Y + 1], Z[Z_Y + 2], Z[Z_Y + 3], Z[Z_Y + 4], Z[Z_Y + 5], Z[Z_Y + 6],
        Z[Z_Y + 7], Z[Z_Y + 8], Z[Z_Y + 9], Z[Z_T], Z[Z_CONTACT] != 0.0,
        Z[Z_SPRING] != 0.0, Z[Z_XTD], Z[Z_PLAN], Z[Z_PLAN + 1], Z[Z_PLAN + 2],
        Z[Z_PLAN + 3], Z[Z_PLAN + 4], Z[Z_PLAN + 5], Z[Z_PLAN + 6], Z[Z_PLAN + 7], A[A_MIN],
        A[A_MAX], P, max_energy)
    Z[Z_CHI] = chi
    Z[Z_DCHI] = dchi
    Z[Z_FK] = F_K
    Z[Z_FX] = Fx
    Z[Z_FY] = Fy
    Z[Z_TAU] = tau
    Z[Z_ENERGY] = e
    if status != ST_OK:
        Z[Z_STATUS] = status


@njit(cache=True, error_model="numpy", inline="always")
def _finish_of(x0, y0, th1, th2, w, dx0, dy0, d1, d2, dw, t, contact, spring, x_td, t0, p0,
               v0, a1, t1, a2, t2, target, chi_min, chi_max, P, max_energy):
    """:func:`_finish` from scalars: (chi, chi', F_K, Fx, Fy, energy, status), the status
    ST_OK, or ST_NONFINITE / ST_ENERGY when the state is not finite / beyond the bound.
    The forces alone: the accelerations' mass solve is not needed for them."""
    chi, dchi = actuator_eval_of(t0, p0, v0, a1, t1, a2, t2, target, t, chi_min, chi_max)
    F_K = leg_force(w, dw, chi, dchi, spring, P)
    Fx, Fy = ground_force(x0, y0, dx0, dy0, x_td, contact, P)
    ke, pg, pl, pgr = energy_parts_of(x0, y0, th1, th2, w, dx0, dy0, d1, d2, dw, chi, contact,
                                      x_td, P)
    e = ke + pg + pl + pgr
    ok = (math.isfinite(e) and math.isfinite(x0) and math.isfinite(y0)
          and math.isfinite(th1) and math.isfinite(th2) and math.isfinite(w)
          and math.isfinite(dx0) and math.isfinite(dy0) and math.isfinite(d1)
          and math.isfinite(d2) and math.isfinite(dw))
    status = ST_OK
    if not ok:
        status = ST_NONFINITE
    elif abs(e) > max_energy:
        status = ST_ENERGY
    return chi, dchi, F_K, Fx, Fy, e, status


@njit(cache=True, error_model="numpy")
def tick(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k):
    """Advance Z by one tick of length C[C_DT] under constant inputs; returns the event
    count.

    On a blow-up Z[Z_STATUS] is set and Z is left at the last good state.
    """
    return tick_in(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k, np.empty((S_ROWS, 10)))


#: rows of tick_in's scratch: the state, the step's end, the event search's trial,
#: a stage's argument, the stages (rk6: seven)
S_ROWS = 11


@njit(cache=True, error_model="numpy", inline="always")
def _saturated(tau, tau_max):
    """The hip motor saturates (actuator.tau_max): no finite command can pump the model
    to a blow-up, whoever sends it."""
    if tau > tau_max:
        return tau_max
    if tau < -tau_max:
        return -tau_max
    return tau


@njit(cache=True, error_model="numpy", inline="always")
def _tick_end(t0, ticks, dt):
    """The end of the tick after ``ticks`` of them from t0 (counted, not summed: no drift)."""
    return t0 + (ticks + 1.0) * dt


@njit(cache=True, error_model="numpy", inline="always")
def _next_step(t, t_end, h, dt):
    """tick_in's next step from t: h, or the rest of the tick when less than h (or
    within 1e-9 dt of it: land exactly on the tick boundary)."""
    step = min(h, t_end - t)
    if t_end - t - step < 1e-9 * dt:
        step = t_end - t
    return step


@njit(cache=True, error_model="numpy", inline="always")
def _steps_in_tick(t, t_end, h, dt):
    """How many steps tick_in takes from t to t_end with steps h (no event, no knot);
    0 if more than MANY_MAX_STEPS."""
    n = 0
    while t_end - t > 1e-9 * dt:
        if n == MANY_MAX_STEPS:
            return 0
        t += _next_step(t, t_end, h, dt)
        n += 1
    return n


@njit(cache=True, error_model="numpy")
def tick_in(Z, P, A, C, tau, chi_cmd, fpx, fpy, ev_t, ev_k, S):
    """:func:`tick` with its scratch ``S`` (S_ROWS x 10) given: loops that tick many
    times allocate it once, not per tick."""
    if Z[Z_STATUS] != ST_OK:
        return 0
    tau = _saturated(tau, A[A_TAU])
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
    t_end = _tick_end(Z[Z_T0], Z[Z_TICKS], dt)
    h_spring = dt / C[C_SUBSTEPS]
    h_stop = h_spring / C[C_STOP_REFINE]
    ynew = S[1]
    ytmp = S[2]
    tmp = S[3]
    K = S[4:]
    nev = 0
    while t_end - t > 1e-9 * dt:
        step = _next_step(t, t_end, h_spring if spring else h_stop, dt)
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


@njit(cache=True, error_model="numpy", inline="always")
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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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



# --- many hoppers at once ---------------------------------------------------------------
# Rows of tick_many's lane table L (one column per hopper stepped together).
L_T, L_H, L_XTD, L_TAU, L_CONTACT, L_SPRING = range(6)
L_PLAN = 6                   # 8 rows: the actuator plan
L_CHI_MIN = L_PLAN + 8
L_CHI_MAX = L_CHI_MIN + 1
L_CHI = L_CHI_MAX + 1        # chi and chi' at the stage's time
L_DCHI = L_CHI + 1
L_T_END = L_DCHI + 1         # the tick's end
L_DT = L_T_END + 1
L_H_BASE = L_DT + 1          # the step length on the lane's phase (spring or stop)
L_FAILED = L_H_BASE + 1      # a guard crossed after some step: tick_in takes the tick
L_ROWS = L_FAILED + 1
#: at most this many steps in a tick are taken together (the stop's stop_refine)
MANY_MAX_STEPS = 64


@njit(cache=True, error_model="numpy")
def lanes_scratch(n):
    """(TS, KA, L, idx): stage states (8 x 10 x n: TS[0] the step's start, TS[7] its
    end), stage accelerations (7 x 5 x n), the lane table, lane indices."""
    return (np.empty((8, 10, n)), np.empty((7, 5, n)), np.empty((L_ROWS, n)),
            np.empty(n, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def _stage_inputs(L, s, q0, q1):
    """The stage times of stage s (as _rk6 computes them) and the actuator there."""
    for q in range(q0, q1):
        t = L[L_T, q]
        h = L[L_H, q]
        if s == 0:
            ts = t
        elif s == 1 or s == 3:
            ts = t + h / 3.0
        elif s == 2:
            ts = t + 2.0 * h / 3.0
        elif s == 6:
            ts = t + h
        else:
            ts = t + 0.5 * h
        chi, dchi = actuator_eval_of(L[L_PLAN, q], L[L_PLAN + 1, q], L[L_PLAN + 2, q],
                                     L[L_PLAN + 3, q], L[L_PLAN + 4, q], L[L_PLAN + 5, q],
                                     L[L_PLAN + 6, q], L[L_PLAN + 7, q], ts,
                                     L[L_CHI_MIN, q], L[L_CHI_MAX, q])
        L[L_CHI, q] = chi
        L[L_DCHI, q] = dchi


@njit(cache=True, error_model="numpy")
def _stage_many(X, KA, L, q0, q1, Pt):
    """KA = accelerations at the stage states X (10 x lanes), lanes q0..q1-1, one model
    (the tuple Pt): _deriv's evaluation in one loop over hoppers, which LLVM vectorises
    as it does dynamics.accelerations_many (the actuator is evaluated before, in a loop
    of its own: its branches in this one kept it scalar)."""
    for q in range(q0, q1):
        a0, a1, a2, a3, a4, _, _, _ = accelerations_of(
            X[0, q], X[1, q], X[2, q], X[3, q], X[4, q], X[5, q], X[6, q], X[7, q], X[8, q],
            X[9, q], L[L_CHI, q], L[L_DCHI, q], L[L_CONTACT, q] != 0.0, L[L_SPRING, q] != 0.0,
            L[L_XTD, q], L[L_TAU, q], 0.0, 0.0, Pt)
        KA[0, q] = a0
        KA[1, q] = a1
        KA[2, q] = a2
        KA[3, q] = a3
        KA[4, q] = a4


@njit(cache=True, error_model="numpy")
def _combine_many(TS, KA, s, L, q0, q1):
    """TS[s + 1] = the argument of stage s + 1 (the step's result after stage 6): the
    tableau's functions element by element, lanes innermost.  K[s, i] of _rk6 is the
    stage state's velocity for a coordinate (i < 5), its acceleration for a velocity.
    Written out per stage and per half of the state, indexing the arrays directly:
    row views made in the loops (seven per element) cost more than the arithmetic."""
    o = s + 1
    if s == 0:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg1(TS[0, i, q], L[L_H, q], TS[0, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg1(TS[0, 5 + i, q], L[L_H, q], KA[0, i, q])
    elif s == 1:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg2(TS[0, i, q], L[L_H, q], TS[1, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg2(TS[0, 5 + i, q], L[L_H, q], KA[1, i, q])
    elif s == 2:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg3(TS[0, i, q], L[L_H, q], TS[0, 5 + i, q], TS[1, 5 + i, q],
                                        TS[2, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg3(TS[0, 5 + i, q], L[L_H, q], KA[0, i, q], KA[1, i, q], KA[2, i, q])
    elif s == 3:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg4(TS[0, i, q], L[L_H, q], TS[0, 5 + i, q], TS[1, 5 + i, q],
                                        TS[2, 5 + i, q], TS[3, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg4(TS[0, 5 + i, q], L[L_H, q], KA[0, i, q], KA[1, i, q],
                                            KA[2, i, q], KA[3, i, q])
    elif s == 4:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg5(TS[0, i, q], L[L_H, q], TS[1, 5 + i, q], TS[2, 5 + i, q],
                                        TS[3, 5 + i, q], TS[4, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg5(TS[0, 5 + i, q], L[L_H, q], KA[1, i, q], KA[2, i, q],
                                            KA[3, i, q], KA[4, i, q])
    elif s == 5:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_arg6(TS[0, i, q], L[L_H, q], TS[0, 5 + i, q], TS[1, 5 + i, q],
                                        TS[2, 5 + i, q], TS[3, 5 + i, q], TS[5, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_arg6(TS[0, 5 + i, q], L[L_H, q], KA[0, i, q], KA[1, i, q],
                                            KA[2, i, q], KA[3, i, q], KA[5, i, q])
    elif s == 6:
        for i in range(5):
            for q in range(q0, q1):
                TS[o, i, q] = _rk6_end(TS[0, i, q], L[L_H, q], TS[0, 5 + i, q], TS[2, 5 + i, q],
                                       TS[3, 5 + i, q], TS[4, 5 + i, q], TS[5, 5 + i, q], TS[6, 5 + i, q])
        for i in range(5):
            for q in range(q0, q1):
                TS[o, 5 + i, q] = _rk6_end(TS[0, 5 + i, q], L[L_H, q], KA[0, i, q], KA[2, i, q],
                                           KA[3, i, q], KA[4, i, q], KA[5, i, q], KA[6, i, q])


@njit(cache=True, error_model="numpy")
def _steps_many(TS, KA, L, q0, q1, n, Pt):
    """Lanes q0..q1-1 through n steps each (tick_in's steps: _next_step from L_T to
    L_T_END by L_H_BASE), the seven stages of each a loop over the lanes.  After each
    step the guards (tick_in's, at the step's end): a lane with one crossed is marked
    L_FAILED.  Leaves TS[7] at the last step's end and L_T at the tick's end."""
    for k in range(n):
        if k > 0:
            for i in range(10):
                for q in range(q0, q1):
                    TS[0, i, q] = TS[7, i, q]
        for q in range(q0, q1):
            L[L_H, q] = _next_step(L[L_T, q], L[L_T_END, q], L[L_H_BASE, q], L[L_DT, q])
        for s in range(7):
            _stage_inputs(L, s, q0, q1)
            _stage_many(TS[s], KA[s], L, q0, q1, Pt)
            _combine_many(TS, KA, s, L, q0, q1)
        for q in range(q0, q1):
            # L[L_CHI] is left at the step's end (stage 6): the guards' actuator
            g_ground, g_leg = _guards_of(TS[7, IY0, q], TS[7, IW, q], L[L_CHI, q],
                                         L[L_CONTACT, q] != 0.0, L[L_SPRING, q] != 0.0,
                                         Pt[P_K0])
            if g_ground > 0.0 or g_leg > 0.0:
                L[L_FAILED, q] = 1.0
            L[L_T, q] += L[L_H, q]


@njit(cache=True, error_model="numpy")
def tick_many(Zs, Ps, As, Cs, taus, chis, lanes, n_lanes, ev_t, ev_k, S, TS, KA, L, idx):
    """:func:`tick_in` for hoppers ``lanes[:n_lanes]`` (rows of Zs, Ps, As, Cs; commands
    taus, chis by row; no push), each left exactly as tick_in leaves it.

    Hoppers whose tick is rk6 steps with no actuator knot inside it, with the model
    of the first such hopper, are stepped together (structure of arrays: stage by
    stage, each a loop over hoppers that LLVM vectorises), in two groups: one step
    on the leg spring, and the first such hopper's number of steps (more than one:
    on the stop, stop_refine shorter steps).  If the guards after a step show an
    event, or the state is not finite, the tick is made again by tick_in from its
    start, which locates the event.  Every other hopper (rk4, an actuator knot, a
    number of steps of neither group, a blow-up already) goes through tick_in
    directly.  The same kernels, tableau and steps, in the same order: the numbers
    are tick_in's, bit for bit (test_physics).  ``S`` is tick_in's scratch; TS, KA,
    L, idx: lanes_scratch's.  Returns how many hoppers were stepped together.
    """
    lo = 0                # the one-step group fills the lanes from 0 up,
    hi = n_lanes          # the many-step group from n_lanes down
    n_many = 0
    j0 = -1
    for q in range(n_lanes):
        j = lanes[q]
        # elements of the rows, not row views: a view costs an atomic reference count
        if Zs[j, Z_STATUS] != ST_OK:
            continue
        tau = _saturated(taus[j], As[j, A_TAU])
        chi_cmd = chis[j]
        t = Zs[j, Z_T]
        if chi_cmd != Zs[j, Z_PLAN + 7]:     # as tick_in; tick_in then finds it planned
            plan = Zs[j, Z_PLAN:Z_PLAN + 8]
            chi, dchi = actuator_eval(plan, t, As[j])
            actuator_plan(plan, t, chi, dchi, chi_cmd, As[j])
        dt = Cs[j, C_DT]
        t_end = _tick_end(Zs[j, Z_T0], Zs[j, Z_TICKS], dt)
        h_spring = dt / Cs[j, C_SUBSTEPS]
        h = h_spring if Zs[j, Z_SPRING] != 0.0 else h_spring / Cs[j, C_STOP_REFINE]
        n = _steps_in_tick(t, t_end, h, dt) if int(Cs[j, C_ORDER]) == 6 else 0
        if n > 1 and n_many > 0 and n != n_many:
            n = 0
        for k in (4, 6):
            knot = Zs[j, Z_PLAN + k]
            if t + 1e-9 * dt < knot < t_end - 1e-9 * dt:
                n = 0
        if n > 0 and j0 >= 0:      # stepped together: the model of the first such hopper
            for i in range(N_PARAMS):
                if Ps[j, i] != Ps[j0, i]:
                    n = 0
        if n == 0:
            tick_in(Zs[j], Ps[j], As[j], Cs[j], taus[j], chi_cmd, 0.0, 0.0, ev_t, ev_k, S)
            continue
        if j0 < 0:
            j0 = j
        if n > 1 and n_many == 0:      # the group's steps: the first such hopper taken
            n_many = n
        if n == 1:
            m = lo
            lo += 1
        else:
            hi -= 1
            m = hi
        idx[m] = j
        for i in range(10):
            TS[0, i, m] = Zs[j, Z_Y + i]
        L[L_T, m] = t
        L[L_T_END, m] = t_end
        L[L_H_BASE, m] = h
        L[L_DT, m] = dt
        L[L_FAILED, m] = 0.0
        L[L_XTD, m] = Zs[j, Z_XTD]
        L[L_TAU, m] = tau
        L[L_CONTACT, m] = Zs[j, Z_CONTACT]
        L[L_SPRING, m] = Zs[j, Z_SPRING]
        for i in range(8):
            L[L_PLAN + i, m] = Zs[j, Z_PLAN + i]
        L[L_CHI_MIN, m] = As[j, A_MIN]
        L[L_CHI_MAX, m] = As[j, A_MAX]
    if j0 < 0:
        return 0
    Pt = model_tuple(Ps[j0])
    if lo > 0:
        _steps_many(TS, KA, L, 0, lo, 1, Pt)
    if hi < n_lanes:
        _steps_many(TS, KA, L, hi, n_lanes, n_many, Pt)
    done = 0
    for q in range(n_lanes):
        if lo <= q < hi:
            continue
        j = idx[q]
        ok = L[L_FAILED, q] == 0.0
        for i in range(10):
            ok = ok and math.isfinite(TS[7, i, q])
        if not ok:
            tick_in(Zs[j], Ps[j], As[j], Cs[j], taus[j], chis[j], 0.0, 0.0, ev_t, ev_k, S)
            continue
        for i in range(10):
            Zs[j, Z_Y + i] = TS[7, i, q]
        t_end = L[L_T_END, q]
        Zs[j, Z_T] = t_end
        Zs[j, Z_TICKS] += 1.0
        # _finish, by element (no row views)
        chi, dchi, F_K, Fx, Fy, e, status = _finish_of(
            TS[7, 0, q], TS[7, 1, q], TS[7, 2, q], TS[7, 3, q], TS[7, 4, q], TS[7, 5, q],
            TS[7, 6, q], TS[7, 7, q], TS[7, 8, q], TS[7, 9, q], t_end, L[L_CONTACT, q] != 0.0,
            L[L_SPRING, q] != 0.0, L[L_XTD, q], L[L_PLAN, q], L[L_PLAN + 1, q],
            L[L_PLAN + 2, q], L[L_PLAN + 3, q], L[L_PLAN + 4, q], L[L_PLAN + 5, q],
            L[L_PLAN + 6, q], L[L_PLAN + 7, q], L[L_CHI_MIN, q], L[L_CHI_MAX, q], Pt,
            Cs[j, C_EMAX])
        Zs[j, Z_CHI] = chi
        Zs[j, Z_DCHI] = dchi
        Zs[j, Z_FK] = F_K
        Zs[j, Z_FX] = Fx
        Zs[j, Z_FY] = Fy
        Zs[j, Z_TAU] = L[L_TAU, q]
        Zs[j, Z_ENERGY] = e
        if status != ST_OK:
            Zs[j, Z_STATUS] = status
        done += 1
    return done


__all__ = ["tick", "run_ticks", "record_row", "actuator_eval", "actuator_plan",
           "EVENT_NAMES", "STATUS_NAMES", "P_G", "P_M1", "P_M2", "P_R1"]
