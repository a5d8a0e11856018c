"""What the controller senses: the quantities a real hopper measures, nothing more.

Joint encoders (hip angle theta1 - theta2, leg length w, actuator length chi and
their rates), a body attitude/velocity estimate (body pitch theta2, its rate, body
CG position and velocity: ``/odom``) and a foot contact switch.  Everything else
the controller needs (foot height, leg CG, energies) it computes from these with
its own model parameters, as a robot would.
"""
from __future__ import annotations

import math

from hopper_sim.params import ModelParams


class Sensed:
    """One sample of sensed quantities (mutable and slotted: refilled each tick)."""

    __slots__ = ("t", "theta1", "theta2", "dtheta1", "dtheta2", "w", "dw", "chi", "x2",
                 "y2", "dx2", "dy2", "contact")

    def __init__(self, t: float = 0.0, theta1: float = 0.0, theta2: float = 0.0,
                 dtheta1: float = 0.0, dtheta2: float = 0.0, w: float = 1.0,
                 dw: float = 0.0, chi: float = 0.0, x2: float = 0.0, y2: float = 0.0,
                 dx2: float = 0.0, dy2: float = 0.0, contact: bool = False):
        self.t = t
        self.theta1 = theta1      #: leg angle = pitch + hip joint [rad]
        self.theta2 = theta2      #: body pitch [rad]
        self.dtheta1 = dtheta1
        self.dtheta2 = dtheta2
        self.w = w                #: leg length, foot to hip [m]
        self.dw = dw
        self.chi = chi            #: actuator length [m]
        self.x2 = x2              #: body CG, world [m]
        self.y2 = y2
        self.dx2 = dx2
        self.dy2 = dy2
        self.contact = contact    #: foot switch

    def copy(self) -> "Sensed":
        out = Sensed()
        for k in self.__slots__:
            setattr(out, k, getattr(self, k))
        return out

    def __repr__(self) -> str:
        return "Sensed(" + ", ".join(f"{k}={getattr(self, k)!r}" for k in self.__slots__) + ")"


class Kinematics:
    """Derived quantities from sensed values and the controller's model (Fig. 1)."""

    def __init__(self, model: ModelParams):
        self.m = model
        self.mtot = model.M1 + model.M2

    def foot(self, s: Sensed) -> tuple[float, float]:
        """Foot position (x0, y0) [m]."""
        m = self.m
        return (s.x2 - m.r2 * math.sin(s.theta2) - s.w * math.sin(s.theta1),
                s.y2 - m.r2 * math.cos(s.theta2) - s.w * math.cos(s.theta1))

    def leg_cg_velocity(self, s: Sensed) -> tuple[float, float]:
        """(x1', y1'): leg CG velocity from the body velocity and the joint rates."""
        m = self.m
        s1, c1 = math.sin(s.theta1), math.cos(s.theta1)
        s2, c2 = math.sin(s.theta2), math.cos(s.theta2)
        # foot velocity = body CG velocity - d/dt(r2 e2 + w e1)
        dx0 = s.dx2 - m.r2 * c2 * s.dtheta2 - s.dw * s1 - s.w * c1 * s.dtheta1
        dy0 = s.dy2 + m.r2 * s2 * s.dtheta2 - s.dw * c1 + s.w * s1 * s.dtheta1
        return dx0 + m.r1 * c1 * s.dtheta1, dy0 - m.r1 * s1 * s.dtheta1

    def system_velocity(self, s: Sensed) -> tuple[float, float]:
        """Velocity of the CG of leg and body [m/s]: ballistic in flight."""
        m = self.m
        dx1, dy1 = self.leg_cg_velocity(s)
        return ((m.M1 * dx1 + m.M2 * s.dx2) / self.mtot, (m.M1 * dy1 + m.M2 * s.dy2) / self.mtot)

    def system_rotation_rate(self, s: Sensed) -> float:
        """Angular momentum about the system CG divided by the inertia about it [rad/s].

        In flight this is constant however the leg swings: the rate at which the
        whole hopper tips, which is what the K3 term of eq. (18) must damp.
        """
        m = self.m
        x0, y0 = self.foot(s)
        x1 = x0 + m.r1 * math.sin(s.theta1)
        y1 = y0 + m.r1 * math.cos(s.theta1)
        dx1, dy1 = self.leg_cg_velocity(s)
        xc = (m.M1 * x1 + m.M2 * s.x2) / self.mtot
        yc = (m.M1 * y1 + m.M2 * s.y2) / self.mtot
        vxc = (m.M1 * dx1 + m.M2 * s.dx2) / self.mtot
        vyc = (m.M1 * dy1 + m.M2 * s.dy2) / self.mtot
        # the paper's angles grow clockwise (towards +x): L = sum(I theta') - (r x v)_z
        ax1, ay1, ax2, ay2 = x1 - xc, y1 - yc, s.x2 - xc, s.y2 - yc
        L = (m.I1 * s.dtheta1 + m.I2 * s.dtheta2
             - m.M1 * (ax1 * (dy1 - vyc) - ay1 * (dx1 - vxc))
             - m.M2 * (ax2 * (s.dy2 - vyc) - ay2 * (s.dx2 - vxc)))
        inertia = (m.I1 + m.I2 + m.M1 * (ax1 * ax1 + ay1 * ay1)
                   + m.M2 * (ax2 * ax2 + ay2 * ay2))
        return L / inertia
