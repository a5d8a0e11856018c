"""The controller's kinematics (hopper_control.sensing.Kinematics) against the simulator.

What the controller derives from sensed values must agree with the simulator's
own state: the foot and leg-CG velocity with the simulated foot, and the
whole-system rotation rate (angular momentum about the CG over the inertia about
it) with a direct sum over the two bodies, and constant in flight.
"""
from __future__ import annotations

import numpy as np
import pytest

from hopper_control.sensing import Kinematics, Sensed
from hopper_sim.model import kinematics as kin
from hopper_sim.model.params import ModelParams
from hopper_sim.run.runner import record_rows, run
from hopper_sim.run.scenario import load
from hopper_sim.run.wire import sensed_from_row

M = ModelParams()
KIN = Kinematics(M)


@pytest.fixture(scope="module")
def fig10():
    return run(load("fig10"))


def _samples(r, every: int = 37):
    return [sensed_from_row(row.tolist(), Sensed()) for row in record_rows(r)[::every]]


def test_foot_is_the_simulated_foot(fig10):
    # the same model lengths: the controller's foot equals the simulator's to rounding
    for x0, y0, s in zip(fig10.x0[::37], fig10.y0[::37], _samples(fig10)):
        assert KIN.foot(s) == pytest.approx((x0, y0), abs=1e-12)


def test_leg_cg_velocity_is_the_simulated_one(fig10):
    # The simulator integrates the foot velocity (dx0, dy0) as state; the controller
    # rebuilds it from the body velocity and the joint rates.  Rounding only.
    dx1, dy1 = fig10.leg_cg_velocity(M, slice(None, None, 37))
    for sim, s in zip(zip(dx1, dy1), _samples(fig10)):
        assert KIN.leg_cg_velocity(s) == pytest.approx(sim, abs=1e-9)


def _by_bodies(s: Sensed) -> tuple[float, float]:
    """(L about the system CG, inertia about it), summed body by body (reference)."""
    x0, y0 = KIN.foot(s)
    p1 = np.array(kin.leg_cg(x0, y0, s.theta1, M))
    p2 = np.array([s.x2, s.y2])
    v1, v2 = np.array(KIN.leg_cg_velocity(s)), np.array([s.dx2, s.dy2])
    pc = (M.M1 * p1 + M.M2 * p2) / (M.M1 + M.M2)
    vc = (M.M1 * v1 + M.M2 * v2) / (M.M1 + M.M2)
    L = M.I1 * s.dtheta1 + M.I2 * s.dtheta2
    inertia = M.I1 + M.I2
    for m, p, v in ((M.M1, p1, v1), (M.M2, p2, v2)):
        a, u = p - pc, v - vc
        L -= m * (a[0] * u[1] - a[1] * u[0])     # clockwise-positive angles
        inertia += m * (a @ a)
    return L, inertia


def test_system_rotation_rate_is_the_sum_over_both_bodies(fig10):
    for s in _samples(fig10):
        L, inertia = _by_bodies(s)
        assert KIN.system_rotation_rate(s) == pytest.approx(L / inertia, rel=1e-9,
                                                            abs=1e-12)


def test_system_rotation_rate_is_nearly_constant_in_flight(fig10):
    # No external torque about the CG in flight (gravity acts at it), so L is
    # conserved while the hip servo swings the leg (the leg rate itself varies by
    # > 1 rad/s).  Tolerance 1e-7 kg m^2/s (L is 0.06-1.3 here): RK4 at 2 substeps
    # under the flight servo drifted by < 8e-9 (test_physics: 1.6e-11 relative at 4
    # substeps with a constant tau); the default rk6 drifts less.  The inertia about the CG changes with
    # the hip angle (the bodies' distance), so the rate L / inertia varies a little:
    # measured < 1.5 % over a fig10 flight.
    r = fig10
    ev = r.events
    lo, td = ev.liftoff, ev.touchdown
    checked = 0
    for i in lo[3:]:
        j = td[td > i]
        if not len(j):
            break
        rows = record_rows(r)[i + 5:j[0] - 5]
        dtheta1 = r.dtheta1[i + 5:j[0] - 5]
        ss = [sensed_from_row(row.tolist(), Sensed()) for row in rows]
        Ls = np.array([_by_bodies(s)[0] for s in ss])
        rates = np.array([KIN.system_rotation_rate(s) for s in ss])
        assert np.ptp(Ls) < 1e-7
        assert np.ptp(rates) < 0.015 * np.abs(rates).max() + 1e-9
        assert np.ptp(dtheta1) > 1.0
        checked += 1
    assert checked >= 10
