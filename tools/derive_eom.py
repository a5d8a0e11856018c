"""Symbolic derivation of the hopper's equations of motion from the Lagrangian.

This file is an *independent* check of ``hopper_sim/physics/dynamics.py``: it shares no
code with it, only the model of Fig. 1 of Raibert & Brown (1984).

Model
-----
Two rigid bodies in the plane, generalised coordinates ``q = (x0, y0, theta1,
theta2, w)`` (foot position, leg and body angles from the vertical, positive
leaning towards +x, foot-to-hip distance along the leg):

* leg (mass M1, inertia I1 about its CG), CG at r1 from the foot along the leg::

      x1 = x0 + r1 sin(theta1),  y1 = y0 + r1 cos(theta1)            (cf. eqs. 30, 31)

* body (mass M2, inertia I2), CG at r2 above the hip, hip at w along the leg::

      x2 = x0 + w sin(theta1) + r2 sin(theta2)
      y2 = y0 + w cos(theta1) + r2 cos(theta2)                       (cf. eqs. 32, 33)

``L = T - V`` with ``T = 1/2 sum_i (m_i |v_i|^2 + I_i theta_i'^2)`` and
``V = g (M1 y1 + M2 y2)``.  The non-conservative forces enter through their
virtual work ``dW = Fx dx0 + Fy dy0 - tau dtheta1 + tau dtheta2 + F_K dw +
fpx dx2 + fpy dy2``: the ground force at the foot, the hip torque (+tau on the
body, -tau on the leg, eqs. 36 and 39), the leg force F_K along the leg (eq. 45;
spring, or stop with its damper -- as a generalised force it is just a number
here) and an external push on the body CG.  The Euler-Lagrange equations
``d/dt dL/dq' - dL/dq = Q`` are linear in q''; collecting them gives

    M(q) q'' = b(q, q', Fx, Fy, tau, F_K, fpx, fpy).

Relation to the paper's Appendix I
----------------------------------
The paper writes Newton-Euler for each body (eqs. 34-39) with the hip forces
F_T (along the leg: this is the leg force F_K) and F_N (perpendicular to the
leg), and eliminates x1, y1, x2, y2 (eqs. 30-33), F_N and F_T to reach five
equations (40)-(44) in the state variables, with ``W = w - r1``.  That is the
same system: the Lagrangian route never sees the constraint force F_N at all
(it does no virtual work), and F_T = F_K is the generalised force on w.  The
paper's (40)-(44) are different linear combinations of the same five equations
(they are written with W as a common factor), so they cannot be compared term by
term with ``M`` and ``b`` -- and the OCR of (40)-(44) is garbled anyway (e.g. the
``F_x`` in the last term of (41) must be F_K, (42) and (43) are run together).
Eqs. (30)-(39), on the other hand, OCR cleanly; :func:`newton_euler_sym` writes
them out so the test can solve them (six equations, unknowns q'' and F_N) and
compare with this derivation numerically.

Run ``python tools/derive_eom.py`` to print the simplified M and b.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

# --- symbols -------------------------------------------------------------------
t = sp.Symbol("t", real=True)
M1, M2, I1, I2, r1, r2, g = sp.symbols("M1 M2 I1 I2 r1 r2 g", positive=True)
Fx, Fy, tau, F_K, fpx, fpy = sp.symbols("F_x F_y tau F_K f_px f_py", real=True)
PARAM_SYMBOLS = (M1, M2, I1, I2, r1, r2, g)
PARAM_NAMES = ("M1", "M2", "I1", "I2", "r1", "r2", "g")

_names = ("x0", "y0", "theta1", "theta2", "w")
# coordinates as functions of time (for d/dt) ...
Q_FUN = [sp.Function(n, real=True)(t) for n in _names]
# ... and plain symbols for the result
q_sym = sp.symbols("x0 y0 theta1 theta2 w", real=True)
qd_sym = sp.symbols("dx0 dy0 dtheta1 dtheta2 dw", real=True)
qdd_sym = sp.symbols("ddx0 ddy0 ddtheta1 ddtheta2 ddw", real=True)


def positions(q):
    """(x1, y1, x2, y2): leg and body CG for coordinates q (Fig. 1)."""
    x0, y0, th1, th2, w = q
    return (x0 + r1 * sp.sin(th1), y0 + r1 * sp.cos(th1),
            x0 + w * sp.sin(th1) + r2 * sp.sin(th2), y0 + w * sp.cos(th1) + r2 * sp.cos(th2))


def _to_symbols(expr):
    """Replace q(t), q'(t), q''(t) by plain symbols (highest derivatives first)."""
    expr = expr.subs({f.diff(t, 2): sdd for f, sdd in zip(Q_FUN, qdd_sym)})
    expr = expr.subs({f.diff(t): sd for f, sd in zip(Q_FUN, qd_sym)})
    return expr.subs(dict(zip(Q_FUN, q_sym)))


@cache
def _euler_lagrange():
    """E(q, q', q'') = d/dt dL/dq' - dL/dq - Q, one entry per coordinate."""
    x1, y1, x2, y2 = positions(Q_FUN)
    th1, th2 = Q_FUN[2], Q_FUN[3]
    T = (sp.Rational(1, 2) * M1 * (x1.diff(t) ** 2 + y1.diff(t) ** 2)
         + sp.Rational(1, 2) * I1 * th1.diff(t) ** 2
         + sp.Rational(1, 2) * M2 * (x2.diff(t) ** 2 + y2.diff(t) ** 2)
         + sp.Rational(1, 2) * I2 * th2.diff(t) ** 2)
    V = g * (M1 * y1 + M2 * y2)
    L = T - V
    # generalised forces from the virtual work: dW = sum_j Q_j dq_j
    Q = [Fx + fpx * x2.diff(Q_FUN[0]) + fpy * y2.diff(Q_FUN[0]),
         Fy + fpx * x2.diff(Q_FUN[1]) + fpy * y2.diff(Q_FUN[1]),
         -tau + fpx * x2.diff(Q_FUN[2]) + fpy * y2.diff(Q_FUN[2]),
         tau + fpx * x2.diff(Q_FUN[3]) + fpy * y2.diff(Q_FUN[3]),
         F_K + fpx * x2.diff(Q_FUN[4]) + fpy * y2.diff(Q_FUN[4])]
    E = [L.diff(qj.diff(t)).diff(t) - L.diff(qj) - Qj for qj, Qj in zip(Q_FUN, Q)]
    return sp.Matrix([sp.expand(_to_symbols(e)) for e in E])


@cache
def mass_matrix_sym() -> sp.Matrix:
    """M(q): the coefficients of q'' in the Euler-Lagrange equations (simplified)."""
    E = _euler_lagrange()
    return sp.simplify(E.jacobian(qdd_sym))


@cache
def rhs_sym() -> sp.Matrix:
    """b(q, q', forces) with M q'' = b: minus the rest of the Euler-Lagrange equations."""
    E = _euler_lagrange()
    rest = E.subs(dict.fromkeys(qdd_sym, 0))
    return sp.Matrix([sp.collect(sp.trigsimp(sp.expand(-e)), [g, tau, F_K, Fx, Fy, fpx, fpy])
                      for e in rest])


def newton_euler_sym():
    """The paper's eqs. (34)-(39) with (30)-(33) substituted, F_T = F_K.

    Returns (equations, F_N): six expressions that vanish, linear in q'' and the
    perpendicular hip force F_N.  A residual per body: m a - sum of forces.
    """
    x0, y0, th1, th2, w = q_sym
    ddx0, ddy0, dd1, dd2, ddw = qdd_sym
    d1, d2, dw = qd_sym[2], qd_sym[3], qd_sym[4]
    F_N = sp.Symbol("F_N", real=True)
    s1, c1, s2, c2 = sp.sin(th1), sp.cos(th1), sp.sin(th2), sp.cos(th2)
    ay1 = ddy0 - r1 * (dd1 * s1 + d1 ** 2 * c1)                                  # (30)
    ax1 = ddx0 + r1 * (dd1 * c1 - d1 ** 2 * s1)                                  # (31)
    ay2 = (ddy0 + ddw * c1 - w * dd1 * s1 - w * d1 ** 2 * c1
           - r2 * (dd2 * s2 + d2 ** 2 * c2) - 2 * dw * d1 * s1)                  # (32)
    ax2 = (ddx0 + ddw * s1 + w * dd1 * c1 - w * d1 ** 2 * s1
           + r2 * (dd2 * c2 - d2 ** 2 * s2) + 2 * dw * d1 * c1)                  # (33)
    F_T = F_K
    eqs = [
        M1 * ay1 - (Fy - F_T * c1 + F_N * s1 - M1 * g),                           # (34)
        M1 * ax1 - (Fx - F_T * s1 - F_N * c1),                                    # (35)
        I1 * dd1 - (-Fx * r1 * c1 + Fy * r1 * s1 - F_N * (w - r1) - tau),         # (36)
        M2 * ay2 - (F_T * c1 - F_N * s1 - M2 * g + fpy),                          # (37)
        M2 * ax2 - (F_T * s1 + F_N * c1 + fpx),                                   # (38)
        # (39); the push acts at the body CG and so exerts no moment about it
        I2 * dd2 - (F_T * r2 * sp.sin(th2 - th1) - F_N * r2 * sp.cos(th2 - th1) + tau),
    ]
    return eqs, F_N


# --- numeric callables -----------------------------------------------------------
def param_values(params: Any) -> tuple[float, ...]:
    """(M1, M2, I1, I2, r1, r2, g) from a ModelParams, SimParams or a mapping."""
    params = getattr(params, "model", params)
    if isinstance(params, Mapping):
        return tuple(float(params[n]) for n in PARAM_NAMES)
    return tuple(float(getattr(params, n)) for n in PARAM_NAMES)


@cache
def _compiled():
    M_f = sp.lambdify([q_sym, PARAM_SYMBOLS], mass_matrix_sym(), "numpy")
    b_f = sp.lambdify([q_sym, qd_sym, (Fx, Fy, tau, F_K, fpx, fpy), PARAM_SYMBOLS], rhs_sym(),
                      "numpy")
    eqs, F_N = newton_euler_sym()
    unknowns = list(qdd_sym) + [F_N]
    A = sp.Matrix(eqs).jacobian(unknowns)
    r = -sp.Matrix(eqs).subs(dict.fromkeys(unknowns, 0))
    A_f = sp.lambdify([q_sym, PARAM_SYMBOLS], A, "numpy")
    r_f = sp.lambdify([q_sym, qd_sym, (Fx, Fy, tau, F_K, fpx, fpy), PARAM_SYMBOLS], r, "numpy")
    return M_f, b_f, A_f, r_f


def lambdified() -> tuple[Callable[..., np.ndarray], Callable[..., np.ndarray]]:
    """Numeric ``M(q, params)`` (5x5) and ``b(q, qd, Fx, Fy, tau, F_K, fpx, fpy, params)`` (5,).

    ``params`` is a ModelParams (or SimParams, or a mapping with M1 ... g).
    """
    M_f, b_f, _, _ = _compiled()

    def M(q, params) -> np.ndarray:
        return np.array(M_f(tuple(q), param_values(params)), dtype=float)

    def b(q, qd, Fx_, Fy_, tau_, F_K_, fpx_, fpy_, params) -> np.ndarray:
        return np.array(b_f(tuple(q), tuple(qd), (Fx_, Fy_, tau_, F_K_, fpx_, fpy_),
                            param_values(params)), dtype=float).reshape(5)

    return M, b


def newton_euler_accelerations(q, qd, Fx_, Fy_, tau_, F_K_, fpx_, fpy_, params):
    """(q'', F_N) from the paper's eqs. (30)-(39): a 6x6 linear solve."""
    _, _, A_f, r_f = _compiled()
    pv = param_values(params)
    A = np.array(A_f(tuple(q), pv), dtype=float)
    r = np.array(r_f(tuple(q), tuple(qd), (Fx_, Fy_, tau_, F_K_, fpx_, fpy_), pv),
                 dtype=float).reshape(6)
    x = np.linalg.solve(A, r)
    return x[:5], x[5]


def main() -> None:
    M = mass_matrix_sym()
    b = rhs_sym()
    print("Generalised coordinates q = (x0, y0, theta1, theta2, w); M(q) q'' = b\n")
    print("Mass matrix M(q) (upper triangle; M is symmetric):")
    for i in range(5):
        for j in range(i, 5):
            if M[i, j] != 0:
                print(f"  M[{_names[i]}, {_names[j]}] = {M[i, j]}")
    print("\nRight-hand side b (generalised forces + gravity - velocity-product terms):")
    for i in range(5):
        print(f"  b[{_names[i]}] = {b[i]}")
    print("\nSymmetric:", sp.simplify(M - M.T) == sp.zeros(5, 5))


if __name__ == "__main__":
    main()
