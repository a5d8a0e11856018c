"""Fig. 1 kinematics: hip, leg and body CG, system CG and their velocities.

One set of formulas for the scalar :class:`~hopper_sim.model.state.State` and the
per-tick :class:`~hopper_sim.run.rundata.Run`: every function takes Python floats
or numpy arrays alike (numpy's ufuncs accept both) and returns the same kind.
Angles from the vertical, positive leaning towards +x; the paper's y is up.

Geometry (Raibert & Brown 1984, Fig. 1): the foot is at (x0, y0), the hip at
distance w along the leg at angle theta1, the leg CG at r1 from the foot along the
leg, the body CG at r2 from the hip along the body at angle theta2.
"""
from __future__ import annotations

from typing import TypeVar

import numpy as np

from hopper_sim.model.params import ModelParams

#: a float or a numpy array (every argument of one call the same kind, or broadcastable)
V = TypeVar("V")


def hip_height(y0: V, theta1: V, w: V) -> V:
    """Hip elevation y0 + w cos(theta1) [m] (the top curve of Figs. 2 and 5)."""
    return y0 + w * np.cos(theta1)


def hip(x0: V, y0: V, theta1: V, w: V) -> tuple[V, V]:
    """Hip position (x, y) [m]."""
    return x0 + w * np.sin(theta1), hip_height(y0, theta1, w)


def leg_cg(x0: V, y0: V, theta1: V, m: ModelParams) -> tuple[V, V]:
    """Leg centre of gravity (x1, y1) [m]: r1 from the foot along the leg."""
    return x0 + m.r1 * np.sin(theta1), y0 + m.r1 * np.cos(theta1)


def leg_cg_velocity(dx0: V, dy0: V, theta1: V, dtheta1: V, m: ModelParams) -> tuple[V, V]:
    """(x1', y1') [m/s]: the time derivative of :func:`leg_cg`."""
    return dx0 + m.r1 * np.cos(theta1) * dtheta1, dy0 - m.r1 * np.sin(theta1) * dtheta1


def body_cg(x0: V, y0: V, theta1: V, theta2: V, w: V, m: ModelParams) -> tuple[V, V]:
    """Body centre of gravity (x2, y2) [m]: r2 from the hip along the body."""
    xh, yh = hip(x0, y0, theta1, w)
    return xh + m.r2 * np.sin(theta2), yh + m.r2 * np.cos(theta2)


def _body_from_foot_velocity(theta1: V, theta2: V, w: V, dtheta1: V, dtheta2: V, dw: V,
                             m: ModelParams) -> tuple[V, V]:
    """(x2' - x0', y2' - y0'): the time derivative of body_cg - foot."""
    s1, c1 = np.sin(theta1), np.cos(theta1)
    s2, c2 = np.sin(theta2), np.cos(theta2)
    return (dw * s1 + w * c1 * dtheta1 + m.r2 * c2 * dtheta2,
            dw * c1 - w * s1 * dtheta1 - m.r2 * s2 * dtheta2)


def body_velocity(dx0: V, dy0: V, theta1: V, theta2: V, w: V, dtheta1: V, dtheta2: V, dw: V,
                  m: ModelParams) -> tuple[V, V]:
    """(x2', y2') [m/s] from the foot velocity and the joint rates."""
    vx, vy = _body_from_foot_velocity(theta1, theta2, w, dtheta1, dtheta2, dw, m)
    return dx0 + vx, dy0 + vy


def foot_velocity(dx2: V, dy2: V, theta1: V, theta2: V, w: V, dtheta1: V, dtheta2: V, dw: V,
                  m: ModelParams) -> tuple[V, V]:
    """(x0', y0') [m/s] from the body velocity and the joint rates (what a bag carries):
    :func:`body_velocity` solved for the foot."""
    vx, vy = _body_from_foot_velocity(theta1, theta2, w, dtheta1, dtheta2, dw, m)
    return dx2 - vx, dy2 - vy


def system_cg(x1: V, y1: V, x2: V, y2: V, m: ModelParams) -> tuple[V, V]:
    """Centre of gravity of leg (x1, y1) and body (x2, y2) together [m]."""
    tot = m.M1 + m.M2
    return (m.M1 * x1 + m.M2 * x2) / tot, (m.M1 * y1 + m.M2 * y2) / tot
