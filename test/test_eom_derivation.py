"""dynamics.py against an independent sympy derivation (tools/derive_eom.py).

At 200 random states and inputs the numba mass matrix, right-hand side and the
inlined solve in ``dynamics.accelerations`` agree with the Lagrangian derivation
to 1e-9 relative; the paper's Newton-Euler equations (30)-(39) agree as well.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
import derive_eom

from hopper_sim.model.params import ModelParams
from hopper_sim.physics import dynamics

N_SAMPLES = 200
# Relative tolerance on the norm of each vector/matrix: both sides are double
# precision evaluations of the same closed forms (entries O(10)); the 5x5 solve
# adds at most cond(M) * eps ~ 1e3 * 2e-16.  1e-9 leaves a wide margin for
# rounding but catches any wrong term (a wrong coefficient is an O(1) change).
RTOL = 1e-9


def random_case(rng: np.random.Generator):
    """Random but physically sensible parameters, state and inputs."""
    k0 = rng.uniform(0.5, 1.5)
    model = ModelParams(M1=rng.uniform(0.2, 3.0), M2=rng.uniform(2.0, 20.0),
                        I1=rng.uniform(0.1, 3.0), I2=rng.uniform(1.0, 20.0),
                        r1=rng.uniform(0.0, k0), r2=rng.uniform(0.0, 0.8), k0=k0,
                        g=rng.uniform(0.0, 20.0))
    q = np.array([rng.uniform(-2, 2), rng.uniform(-0.05, 1.0), rng.uniform(-1.2, 1.2),
                  rng.uniform(-1.2, 1.2), rng.uniform(0.3, 1.5)])
    qd = rng.normal(0.0, 2.0, 5)
    forces = rng.normal(0.0, 200.0, 6)  # Fx, Fy, tau, F_K, fpx, fpy
    return model, q, qd, forces


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@pytest.fixture(scope="module")
def sym():
    return derive_eom.lambdified()


@pytest.fixture(scope="module")
def cases():
    rng = np.random.default_rng(20240611)
    return [random_case(rng) for _ in range(N_SAMPLES)]


def test_mass_matrix_matches_lagrangian_and_is_spd(sym, cases):
    M_sym, _ = sym
    worst = 0.0
    for model, q, _, _ in cases:
        P = dynamics.pack_model(model)
        M = np.empty((5, 5))
        dynamics.mass_matrix(q, P, M)
        Ms = M_sym(q, model)
        worst = max(worst, rel_err(M, Ms))
        assert np.array_equal(M, M.T)
        # positive definite: Cholesky succeeds and the smallest eigenvalue is > 0
        np.linalg.cholesky(M)
        assert np.linalg.eigvalsh(M).min() > 0.0
    assert worst < RTOL, worst


def test_rhs_matches_lagrangian(sym, cases):
    _, b_sym = sym
    worst = 0.0
    for model, q, qd, f in cases:
        P = dynamics.pack_model(model)
        b = np.empty(5)
        dynamics.generalized_rhs(q, qd, *f, P, b)
        worst = max(worst, rel_err(b, b_sym(q, qd, *f, model)))
    assert worst < RTOL, worst


def test_accelerations_solve_matches_lagrangian(sym, cases):
    """The closed-form solve in accelerations() (solve_mass) gives q'' = M^-1 b of the derivation.

    accelerations() computes F_K and (Fx, Fy) from its own force laws, so the
    sympy side is fed the forces it returns.
    """
    M_sym, b_sym = sym
    rng = np.random.default_rng(7)
    worst = 0.0
    for model, q, qd, f in cases:
        P = dynamics.pack_model(model)
        tau, fpx, fpy = f[2], f[4], f[5]
        chi = rng.uniform(0.0, 0.2)
        dchi = rng.normal(0.0, 1.0)
        contact = bool(rng.integers(0, 2))
        spring = bool(rng.integers(0, 2))
        x_td = q[0] + rng.normal(0.0, 0.01)
        qdd = np.empty(5)
        F_K, Fx, Fy = dynamics.accelerations(q, qd, chi, dchi, contact, spring, x_td, tau,
                                             fpx, fpy, P, qdd)
        ref = np.linalg.solve(M_sym(q, model), b_sym(q, qd, Fx, Fy, tau, F_K, fpx, fpy, model))
        worst = max(worst, rel_err(qdd, ref))
    assert worst < RTOL, worst


def test_lagrangian_matches_paper_newton_euler(sym, cases):
    """Eqs. (30)-(39) of the paper, solved for (q'', F_N), give the same q''.

    This ties the derivation (and so dynamics.py) to the paper's free-body
    equations, whose OCR is clean, rather than to the garbled (40)-(44).
    """
    M_sym, b_sym = sym
    worst = 0.0
    for model, q, qd, f in cases:
        qdd_ne, _ = derive_eom.newton_euler_accelerations(q, qd, *f, model)
        ref = np.linalg.solve(M_sym(q, model), b_sym(q, qd, *f, model))
        worst = max(worst, rel_err(qdd_ne, ref))
    assert worst < RTOL, worst
