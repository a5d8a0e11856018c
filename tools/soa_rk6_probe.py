"""Prototype measurement: one Butcher rk6 step of many hoppers stepped together
(structure of arrays) against the integrator's own step, one hopper at a time.

The next step for ``hopper bench --batch``'s 10,000 hopper-s/s (README, "Batch
engine"): the dynamics vectorise across hoppers (``dynamics.accelerations_many``);
this measures what a whole Runge-Kutta step gains when its stage combinations are
lane loops too.  The evaluation is the package's; the stage weights are
``integrator._rk6``'s, written as lane loops here, and the result is checked
against it.  Flags fixed per hopper, actuator at rest, no events: a probe, not an
engine.

    python tools/soa_rk6_probe.py [N ...]       (hoppers per call; default 16 64 256)
"""
import sys
import time

import numpy as np
from numba import njit

from hopper_sim.model.params import ModelParams
from hopper_sim.physics import dynamics as dyn
from hopper_sim.physics import integrator as ig

#: integrator._rk6's stage weights a_sj (row s: the weights of stages 0..s-1) and b_j
A = ((1 / 3,), (0.0, 2 / 3), (1 / 12, 1 / 3, -1 / 12), (-1 / 16, 9 / 8, -3 / 16, -3 / 8),
     (0.0, 9 / 8, -3 / 8, -3 / 4, 0.5), (9 / 44, -9 / 11, 63 / 44, 18 / 11, 0.0, -16 / 11))
B = (11 / 120, 0.0, 27 / 40, 27 / 40, -4 / 15, -4 / 15, 11 / 120)
W = np.zeros((7, 7))
for s, row in enumerate(A):
    W[s, :len(row)] = row
W[6] = B


@njit(error_model="numpy")
def combine(Y, S, K, out, h, w, m):
    """out = Y + h * sum_{i<m} w_i k_i, row by row, each row one lane loop (the weights as
    scalars and the stage count as a test per term, so that each loop vectorises)."""
    w0, w1, w2, w3, w4, w5, w6 = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    n = Y.shape[1]
    for c in range(5):
        for j in range(n):
            acc = w0 * S[0, 5 + c, j]
            if m > 1:
                acc += w1 * S[1, 5 + c, j]
            if m > 2:
                acc += w2 * S[2, 5 + c, j]
            if m > 3:
                acc += w3 * S[3, 5 + c, j]
            if m > 4:
                acc += w4 * S[4, 5 + c, j]
            if m > 5:
                acc += w5 * S[5, 5 + c, j]
            if m > 6:
                acc += w6 * S[6, 5 + c, j]
            out[c, j] = Y[c, j] + h * acc
    for c in range(5):
        for j in range(n):
            acc = w0 * K[0, c, j]
            if m > 1:
                acc += w1 * K[1, c, j]
            if m > 2:
                acc += w2 * K[2, c, j]
            if m > 3:
                acc += w3 * K[3, c, j]
            if m > 4:
                acc += w4 * K[4, c, j]
            if m > 5:
                acc += w5 * K[5, c, j]
            if m > 6:
                acc += w6 * K[6, c, j]
            out[5 + c, j] = Y[5 + c, j] + h * acc


@njit(error_model="numpy")
def step_many(Y, U, P, h, W, S, K, steps):
    """``steps`` rk6 steps of every column of Y; S (8 x 10 x n): the step's start, the
    stage states, its end; K (7 x 5 x n) the stages' accelerations (a stage's velocity
    rate is its state's velocity)."""
    n = Y.shape[1]
    for _ in range(steps):
        for c in range(10):
            for j in range(n):
                S[0, c, j] = Y[c, j]
        for s in range(7):
            dyn.accelerations_many(S[s], U, P, K[s])
            combine(S[0], S, K, S[s + 1], h, W[s], s + 1)
        for c in range(10):
            for j in range(n):
                Y[c, j] = S[7, c, j]


@njit
def step_one_at_a_time(Y, U, P, h, Aa, steps):
    n = Y.shape[1]
    K = np.empty((7, 10))
    tmp = np.empty(10)
    y = np.empty(10)
    out = np.empty(10)
    plan = np.zeros(8)
    for j in range(n):
        for c in range(10):
            y[c] = Y[c, j]
        plan[1] = U[dyn.U_CHI, j]       # at rest at chi from t = 0 on
        plan[4] = plan[6] = -1.0
        plan[7] = U[dyn.U_CHI, j]
        for _ in range(steps):
            ig._rk6(y, 0.0, h, U[dyn.U_CONTACT, j] != 0.0, U[dyn.U_SPRING, j] != 0.0,
                    U[dyn.U_XTD, j], U[dyn.U_TAU, j], U[dyn.U_FPX, j], U[dyn.U_FPY, j],
                    plan, Aa, P, out, K, tmp)
            for c in range(10):
                y[c] = out[c]
        for c in range(10):
            Y[c, j] = y[c]


def main(sizes: list[int]) -> None:
    P = dyn.pack_model(ModelParams())
    Aa = np.zeros(ig.A_SIZE)
    Aa[ig.A_MIN], Aa[ig.A_MAX], Aa[ig.A_ACC], Aa[ig.A_TAU] = -1.0, 1.0, 1e3, 1e9
    for n in sizes:
        rng = np.random.default_rng(1)
        Y0 = rng.normal(0.0, 0.3, (10, n))
        Y0[dyn.IY0] = rng.uniform(-0.01, 0.2, n)
        Y0[dyn.IW] = rng.uniform(0.4, 0.6, n)
        U = np.zeros((dyn.N_U, n))
        U[dyn.U_CHI] = rng.uniform(0.0, 0.05, n)
        U[dyn.U_CONTACT] = Y0[dyn.IY0] < 0.0
        U[dyn.U_SPRING] = rng.random(n) < 0.7
        U[dyn.U_XTD] = Y0[dyn.IX0]
        U[dyn.U_TAU] = rng.normal(0.0, 10.0, n)
        S, K = np.empty((8, 10, n)), np.empty((7, dyn.N_OUT, n))
        a, b = Y0.copy(), Y0.copy()
        step_many(a, U, P, 1e-3, W, S, K, 10)
        step_one_at_a_time(b, U, P, 1e-3, Aa, 10)
        diff = np.max(np.abs(a - b) / (1.0 + np.abs(b)))
        steps = max(1, 400_000 // n)
        best = {}
        for _ in range(3):
            for name, f, extra in (("many", step_many, (W, S, K)), ("one", step_one_at_a_time, (Aa,))):
                y = Y0.copy()
                t0 = time.perf_counter()
                f(y, U, P, 1e-5, *extra, steps)
                best[name] = min(best.get(name, 1e9), time.perf_counter() - t0)
        many, one = (1e9 * best[k] / (steps * n) for k in ("many", "one"))
        print(f"{n} hoppers: rk6 step {many:.0f} ns per hopper stepped together, {one:.0f} ns "
              f"one at a time (integrator._rk6): {one / many:.1f}x; after 10 steps of 1 ms "
              f"the two differ by {diff:.0e} (relative)")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [16, 64, 256])
