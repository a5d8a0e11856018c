"""Equations of motion of the planar one-legged hopper (paper Sec. II, Appendix I).

Generalised coordinates ``q = (x0, y0, theta1, theta2, w)``: foot position, leg
and body angles from the vertical (positive leaning towards +x), foot-to-hip
distance.  Positions (Fig. 1)::

    leg CG   x1 = x0 + r1 sin(theta1)                 y1 = y0 + r1 cos(theta1)
    body CG  x2 = x0 + w sin(theta1) + r2 sin(theta2) y2 = y0 + w cos(theta1) + r2 cos(theta2)

Relation to the paper
---------------------
Eqs. (30)-(33) are the second derivatives of these positions; our velocity-product
terms ``a_vp`` below are exactly their theta-dot^2 and w-dot theta-dot parts.
Eqs. (34)-(39) are Newton-Euler for the two bodies with the hip forces F_T (along
the leg, here F_K: the spring) and F_N (perpendicular).  The paper eliminates
F_N, F_T to reach (40)-(44); we instead project the same Newton-Euler equations
onto the generalised coordinates (d'Alembert / Kane):

    M(q) q'' = Q + sum_i m_i J_i^T (g_vec - Jdot_i q')

with ``J_i`` the Jacobian of CG i, ``M = sum m_i J_i^T J_i + diag(0, 0, I1, I2, 0)``
and generalised forces ``Q = (Fx, Fy, -tau, tau, F_K)``: the ground force acts at
the foot, the hip torque +tau on the body and -tau on the leg (eqs. 36, 39), the
leg force along w.  F_N is a constraint force and drops out.  This is the same
system as (40)-(44) (their OCR is garbled; ``tools/derive_eom.py`` derives it with
sympy from the Lagrangian and ``test/test_eom_derivation.py`` checks this code
against it at random states).  M is symmetric positive definite for M1, M2, I1, I2 > 0, and its
foot block is (M1 + M2) I: eliminating x0, y0 leaves a 3x3 system
(:func:`solve_mass`), which replaces the paper's elimination.

Force laws
----------
* Leg (eq. 45): compression ``s = k0 - w + chi``; spring ``F_K = K_L s`` for s > 0,
  otherwise the stop ``F_K = K_L2 s - B_L2 (w' - chi')``.  The paper damps with
  w' alone; we damp the stop's own closing rate (w' - chi'), which is the same
  when chi is at rest and avoids a spurious 125 N drag while the actuator moves
  the leg in flight.
* Ground (eqs. 46, 47, the latter with its typo mended): for y0 < 0,
  ``Fx = -K_G (x0 - x_td) - B_G x0'``, ``Fy = -K_G y0 - B_G y0'``; zero otherwise.
  ``x_td`` is reset to the foot's x at every touchdown.
* Push: an external force (fpx, fpy) on the body CG (disturbance tests).

The phase flags (``contact``, ``spring``) are inputs, not tested signs: the
integrator switches them only at located events, so each RK step sees one smooth
vector field.  All kernels are numba-compiled; this is the one implementation.
"""
from __future__ import annotations

import math

import llvmlite.binding
import numpy as np
from numba import njit

from hopper_sim.model.params import ModelParams

# LLVM vectorises a loop over hoppers (accelerations_many, integrator.tick_many) 8
# doubles wide and two vectors an iteration (AVX-512), and leaves the remainder scalar:
# a block of fewer than 16 hoppers never reached the vector body (the physics of 8 or
# 14 hoppers stepped together cost 0.54-0.58 us a hopper-tick, 16 cost 0.34).  The
# remainder is vectorised 4 wide too (8 or 14: 0.37; 16: 0.28; 64: 0.22 against 0.23).
# The numbers are the same: each hopper's operations are the same IEEE operations in
# the same order (no fastmath), only more of them at once.  A global LLVM option:
# every later compilation in the process gets it (it only vectorises more).
llvmlite.binding.set_option("", "-epilogue-vectorization-force-VF=4")

# Packed parameter vector (numba kernels take plain float arrays).
P_M1, P_M2, P_I1, P_I2, P_R1, P_R2, P_K0, P_KL, P_KL2, P_BL2, P_KG, P_BG, P_G = range(13)
N_PARAMS = 13
# State vector y = (q, q') inside the integrator only.
IX0, IY0, ITH1, ITH2, IW = range(5)
N_Q = 5


def pack_model(m: ModelParams) -> np.ndarray:
    """ModelParams -> the float vector the kernels read."""
    return np.array([m.M1, m.M2, m.I1, m.I2, m.r1, m.r2, m.k0, m.K_L, m.K_L2, m.B_L2,
                     m.K_G, m.B_G, m.g], dtype=np.float64)


# fdlibm's kernels (k_sin.c, k_cos.c): sin x = x + x^3 S(x^2), cos x = 1 - x^2/2 + x^4 C(x^2)
# on [-pi/4, pi/4], and its Cody-Waite split of pi/2 (pio2_1 has 33 significant bits, so
# n * _PIO2_1 is exact for |n| < 2^20)
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1, _PIO2_1T = 1.57079632673412561417e+00, 6.07710050650619224932e-11
#: |x| beyond which :func:`sincos` loses accuracy (2^19 pi/2 rad): far past any state the
#: energy bound lets through
SINCOS_RANGE = 2.0 ** 19 * math.pi / 2


@njit(cache=True, error_model="numpy", inline="always")
def sincos(x):
    """(sin x, cos x), NaN for inf or NaN: within one ulp of 1.0 of libm's (and two ulps of
    the value where it is >= 1e-3) on |x| <= 1e4 rad, as tested; the reduction holds to
    SINCOS_RANGE.

    Arithmetic only, no call: libm's sin and cos are calls, which stop LLVM from
    vectorising a loop over many hoppers' states (llvmlite's wheel has no SVML), and a
    rigid-body evaluation takes four of them.  Range reduction to [-pi/4, pi/4] by the
    nearest multiple n of pi/2, then the polynomial kernels, then the quadrant n mod 4
    by selects (float arithmetic throughout, so no float-to-int conversion of inf).
    """
    n = np.rint(x * _TWO_OVER_PI)
    r = (x - n * _PIO2_1) - n * _PIO2_1T
    z = r * r
    sr = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cr = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q = n - 4.0 * math.floor(0.25 * n)        # quadrant: 0, 1, 2 or 3
    odd = q == 1.0 or q == 3.0
    s = cr if odd else sr
    c = sr if odd else cr
    if q >= 2.0:
        s = -s
    if q == 1.0 or q == 2.0:
        c = -c
    return s, c


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def leg_force(w, dw, chi, dchi, spring, P):
    """Axial leg force F_K (eq. 45), positive pushing foot and hip apart."""
    s = P[P_K0] - w + chi
    if spring:
        return P[P_KL] * s
    return P[P_KL2] * s - P[P_BL2] * (dw - dchi)


@njit(cache=True, error_model="numpy", inline="always")
def ground_force(x0, y0, dx0, dy0, x_td, contact, P):
    """Ground reaction on the foot (eqs. 46-47), zero in flight."""
    if not contact:
        return 0.0, 0.0
    return (-P[P_KG] * (x0 - x_td) - P[P_BG] * dx0,
            -P[P_KG] * y0 - P[P_BG] * dy0)


@njit(cache=True, error_model="numpy", inline="always")
def mass_entries(th1, th2, w, P):
    """Upper triangle of the 5x5 generalised mass matrix M(q), row by row (15 values).

    The kernels take the coordinates as scalars, not as slices of the state: a slice
    is an array view that numba reference-counts, and three of them per evaluation
    cost a quarter of an RK stage.
    """
    M1 = P[P_M1]
    M2 = P[P_M2]
    r1 = P[P_R1]
    r2 = P[P_R2]
    s1, c1 = sincos(th1)
    s2, c2 = sincos(th2)
    mrw = M1 * r1 + M2 * w
    return (M1 + M2, 0.0, mrw * c1, M2 * r2 * c2, M2 * s1,
            M1 + M2, -mrw * s1, -M2 * r2 * s2, M2 * c1,
            P[P_I1] + M1 * r1 * r1 + M2 * w * w, M2 * w * r2 * (c1 * c2 + s1 * s2), 0.0,
            P[P_I2] + M2 * r2 * r2, M2 * r2 * (s1 * c2 - c1 * s2),
            M2)


@njit(cache=True, error_model="numpy", inline="always")
def rhs_entries(th1, th2, w, d1, d2, dw, Fx, Fy, tau, F_K, fpx, fpy, P):
    """b = Q + sum_i m_i J_i^T (g_vec - Jdot_i q'): right-hand side of M q'' = b."""
    M1 = P[P_M1]
    M2 = P[P_M2]
    r1 = P[P_R1]
    r2 = P[P_R2]
    g = P[P_G]
    s1, c1 = sincos(th1)
    s2, c2 = sincos(th2)
    # Leg CG: m (g - a_vp), a_vp = (-r1 s1 d1^2, -r1 c1 d1^2)   [eqs. 30, 31]
    b1x = M1 * r1 * s1 * d1 * d1
    b1y = -M1 * g + M1 * r1 * c1 * d1 * d1
    # Body CG velocity-product acceleration                     [eqs. 32, 33]
    a2x = 2.0 * dw * d1 * c1 - w * d1 * d1 * s1 - r2 * d2 * d2 * s2
    a2y = -2.0 * dw * d1 * s1 - w * d1 * d1 * c1 - r2 * d2 * d2 * c2
    b2x = -M2 * a2x + fpx
    b2y = -M2 * g - M2 * a2y + fpy
    # J1^T b1 + J2^T b2 + Q
    return (b1x + b2x + Fx,
            b1y + b2y + Fy,
            r1 * c1 * b1x - r1 * s1 * b1y + w * c1 * b2x - w * s1 * b2y - tau,
            r2 * c2 * b2x - r2 * s2 * b2y + tau,
            s1 * b2x + c1 * b2y + F_K)


@njit(cache=True, error_model="numpy")
def mass_matrix(q, P, M):
    """Fill the 5x5 generalised mass matrix M(q) in place (tests, tools)."""
    e = mass_entries(q[ITH1], q[ITH2], q[IW], P)
    k = 0
    for i in range(5):
        for j in range(i, 5):
            M[i, j] = e[k]
            M[j, i] = e[k]
            k += 1


@njit(cache=True, error_model="numpy")
def generalized_rhs(q, qd, Fx, Fy, tau, F_K, fpx, fpy, P, b):
    """Fill b of M q'' = b in place (tests, tools)."""
    e = rhs_entries(q[ITH1], q[ITH2], q[IW], qd[ITH1], qd[ITH2], qd[IW], Fx, Fy, tau, F_K,
                    fpx, fpy, P)
    for i in range(5):
        b[i] = e[i]


@njit(cache=True, error_model="numpy", inline="always")
def solve_mass(m00, m02, m03, m04, m12, m13, m14, m22, m23, m24, m33, m34, m44,
               b0, b1, b2, b3, b4):
    """x = M^-1 b for the hopper's M (upper triangle, without the zeros M01 and M11 = M00).

    The foot coordinates' block of M is (M1 + M2) I (their rows of ``mass_entries``),
    so x0, y0 are eliminated in closed form: with B the 2x3 block coupling them to
    (theta1, theta2, w) and C the 3x3 block of those, S = C - B^T B / (M1 + M2) (the
    Schur complement: SPD, the effective inertia of the three with the foot free) and
    S x_b = b_b - B^T b_a / (M1 + M2), solved by S's adjugate: one division and no
    square root, where the 5x5 Cholesky this replaced took five square roots and
    fifteen divisions, each waiting on the one before (most of an evaluation's time).
    A singular S yields inf/NaN, which the blow-up check reports.
    """
    k = 1.0 / m00
    s22 = m22 - k * (m02 * m02 + m12 * m12)
    s23 = m23 - k * (m02 * m03 + m12 * m13)
    s24 = m24 - k * (m02 * m04 + m12 * m14)
    s33 = m33 - k * (m03 * m03 + m13 * m13)
    s34 = m34 - k * (m03 * m04 + m13 * m14)
    s44 = m44 - k * (m04 * m04 + m14 * m14)
    r2 = b2 - k * (m02 * b0 + m12 * b1)
    r3 = b3 - k * (m03 * b0 + m13 * b1)
    r4 = b4 - k * (m04 * b0 + m14 * b1)
    # cofactors of the symmetric S (its adjugate is symmetric too)
    c22 = s33 * s44 - s34 * s34
    c23 = s24 * s34 - s23 * s44
    c24 = s23 * s34 - s24 * s33
    c33 = s22 * s44 - s24 * s24
    c34 = s23 * s24 - s22 * s34
    c44 = s22 * s33 - s23 * s23
    inv_det = 1.0 / (s22 * c22 + s23 * c23 + s24 * c24)
    x2 = (c22 * r2 + c23 * r3 + c24 * r4) * inv_det
    x3 = (c23 * r2 + c33 * r3 + c34 * r4) * inv_det
    x4 = (c24 * r2 + c34 * r3 + c44 * r4) * inv_det
    x0 = k * (b0 - m02 * x2 - m03 * x3 - m04 * x4)
    x1 = k * (b1 - m12 * x2 - m13 * x3 - m14 * x4)
    return x0, x1, x2, x3, x4


@njit(cache=True, error_model="numpy", inline="always")
def accelerations_of(x0, y0, th1, th2, w, dx0, dy0, d1, d2, dw, chi, dchi, contact, spring,
                     x_td, tau, fpx, fpy, P):
    """q'' for the given phase flags and inputs, from the coordinates as scalars:
    (x0'', y0'', theta1'', theta2'', w'', F_K, Fx, Fy)."""
    F_K = leg_force(w, dw, chi, dchi, spring, P)
    Fx, Fy = ground_force(x0, y0, dx0, dy0, x_td, contact, P)
    m = mass_entries(th1, th2, w, P)
    b = rhs_entries(th1, th2, w, d1, d2, dw, Fx, Fy, tau, F_K, fpx, fpy, P)
    # m[1] = M01 = 0 and m[5] = M11 = M00: the structure solve_mass is written for
    a0, a1, a2, a3, a4 = solve_mass(m[0], m[2], m[3], m[4], m[6], m[7], m[8], m[9], m[10],
                                    m[11], m[12], m[13], m[14], b[0], b[1], b[2], b[3], b[4])
    return a0, a1, a2, a3, a4, F_K, Fx, Fy


#: rows of :func:`accelerations_many`'s inputs U and outputs (one column per hopper)
U_CHI, U_DCHI, U_CONTACT, U_SPRING, U_XTD, U_TAU, U_FPX, U_FPY = range(8)
N_U = 8
N_OUT = 5   # q''



@njit(cache=True, error_model="numpy", inline="always")
def model_tuple(P):
    """The packed model as a tuple, for loops over many hoppers: the kernels read it as
    they read the array (P[P_M1] ...), but from registers.  Read from an array inside
    such a loop, it might be changed by the loop's stores (numba tells LLVM nothing
    about aliasing), and that alone keeps LLVM from vectorising the loop."""
    return (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12])


@njit(cache=True, error_model="numpy")
def accelerations_many(Y, U, P, out):
    """:func:`accelerations_of` for many hoppers at once, one per column (structure of
    arrays): Y (10 x n) their q and q', U (N_U x n) their inputs (the flags as 1.0 or
    0.0), out (N_OUT x n) their q'' (the forces, which a step does not need, are left
    out: three more rows to store kept LLVM from vectorising the loop).

    The point is the loop over hoppers: with the kernels inlined and no call left in
    them (:func:`sincos`), LLVM vectorises it, several hoppers per instruction; the
    numbers are accelerations_of's bit for bit (the same operations in the same order,
    no fast-math).  This is the evaluation a batch engine that steps its hoppers
    together would use (``hopper bench --batch`` measures it against one at a time).
    """
    Pt = model_tuple(P)
    for j in range(Y.shape[1]):
        a0, a1, a2, a3, a4, _, _, _ = accelerations_of(
            Y[IX0, j], Y[IY0, j], Y[ITH1, j], Y[ITH2, j], Y[IW, j], Y[5 + IX0, j],
            Y[5 + IY0, j], Y[5 + ITH1, j], Y[5 + ITH2, j], Y[5 + IW, j], U[U_CHI, j],
            U[U_DCHI, j], U[U_CONTACT, j] != 0.0, U[U_SPRING, j] != 0.0, U[U_XTD, j],
            U[U_TAU, j], U[U_FPX, j], U[U_FPY, j], Pt)
        out[0, j] = a0
        out[1, j] = a1
        out[2, j] = a2
        out[3, j] = a3
        out[4, j] = a4


@njit(cache=True, error_model="numpy")
def accelerations(q, qd, chi, dchi, contact, spring, x_td, tau, fpx, fpy, P, qdd):
    """q'' into ``qdd`` for the given phase flags and inputs; returns (F_K, Fx, Fy)."""
    x0, x1, x2, x3, x4, F_K, Fx, Fy = accelerations_of(
        q[IX0], q[IY0], q[ITH1], q[ITH2], q[IW], qd[IX0], qd[IY0], qd[ITH1], qd[ITH2],
        qd[IW], chi, dchi, contact, spring, x_td, tau, fpx, fpy, P)
    qdd[0] = x0
    qdd[1] = x1
    qdd[2] = x2
    qdd[3] = x3
    qdd[4] = x4
    return F_K, Fx, Fy


@njit(cache=True, error_model="numpy")
def energy_parts(q, qd, chi, contact, x_td, P):
    """(kinetic, gravitational, elastic leg, elastic ground) [J], absolute heights.

    The full form of eq. (7): kinetic energy includes rotation and horizontal
    motion, gravitational potential is m g y with y = 0 at the ground surface, the
    leg term is the spring (s > 0) or the stop (s <= 0) and the ground term both
    ground springs while in contact.
    """
    return energy_parts_of(q[IX0], q[IY0], q[ITH1], q[ITH2], q[IW], qd[IX0], qd[IY0],
                           qd[ITH1], qd[ITH2], qd[IW], chi, contact, x_td, P)


@njit(cache=True, error_model="numpy", inline="always")
def energy_parts_of(x0, y0, th1, th2, w, dx0, dy0, d1, d2, dw, chi, contact, x_td, P):
    """:func:`energy_parts` from the coordinates as scalars."""
    s1, c1 = sincos(th1)
    s2, c2 = sincos(th2)
    r1 = P[P_R1]
    r2 = P[P_R2]
    vx1 = dx0 + r1 * c1 * d1
    vy1 = dy0 - r1 * s1 * d1
    vx2 = dx0 + dw * s1 + w * c1 * d1 + r2 * c2 * d2
    vy2 = dy0 + dw * c1 - w * s1 * d1 - r2 * s2 * d2
    ke = 0.5 * (P[P_M1] * (vx1 * vx1 + vy1 * vy1) + P[P_I1] * d1 * d1
                + P[P_M2] * (vx2 * vx2 + vy2 * vy2) + P[P_I2] * d2 * d2)
    y1 = y0 + P[P_R1] * c1
    y2 = y0 + w * c1 + P[P_R2] * c2
    pe_g = P[P_G] * (P[P_M1] * y1 + P[P_M2] * y2)
    s = P[P_K0] - w + chi
    pe_leg = 0.5 * (P[P_KL] if s > 0.0 else P[P_KL2]) * s * s
    pe_ground = 0.0
    if contact:
        dx = x0 - x_td
        pe_ground = 0.5 * P[P_KG] * (dx * dx + y0 * y0)
    return ke, pe_g, pe_leg, pe_ground
