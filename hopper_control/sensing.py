"""What the controller senses: the quantities a real hopper measures, nothing more.

Joint encoders (hip angle theta1 - theta2, leg length w, actuator length chi and
their rates), a body attitude/velocity estimate (body pitch theta2, its rate, body
CG position and velocity: ``/odom``) and a foot contact switch.  Everything else
the controller needs (foot height, leg CG, energies) it computes from these with
its own model parameters, as a robot would.
"""
from __future__ import annotations

from math import cos, sin  # local names: these run several times per tick

from hopper_sim.model.params import ModelParams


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

    def copy(self) -> Sensed:
        out = Sensed()
        for k in self.__slots__:
            setattr(out, k, getattr(self, k))
        return out

    def __repr__(self) -> str:
        return "Sensed(" + ", ".join(f"{k}={getattr(self, k)!r}" for k in self.__slots__) + ")"


class Kinematics:
    """Derived quantities from sensed values and the controller's model (Fig. 1).

    Called every tick: the model's numbers are copied into floats once, and each
    method evaluates its trigonometry once.
    """

    def __init__(self, model: ModelParams):
        self.m = model
        self.mtot = model.M1 + model.M2
        self._r1, self._r2 = model.r1, model.r2
        self._M1, self._M2 = model.M1, model.M2
        self._I1, self._I2 = model.I1, model.I2

    def foot(self, s: Sensed) -> tuple[float, float]:
        """Foot position (x0, y0) [m]."""
        return foot_of(s.x2, s.y2, s.theta1, s.theta2, s.w, self._r2)

    def leg_cg_velocity(self, s: Sensed) -> tuple[float, float]:
        """(x1', y1'): leg CG velocity from the body velocity and the joint rates."""
        return leg_cg_velocity_of(s.theta1, s.theta2, s.dtheta1, s.dtheta2, s.w, s.dw, s.dx2,
                                  s.dy2, self._r1, self._r2)

    def system_velocity(self, s: Sensed) -> tuple[float, float]:
        """Velocity of the CG of leg and body [m/s]: ballistic in flight."""
        dx1, dy1 = self.leg_cg_velocity(s)
        M1, M2 = self._M1, self._M2
        return (M1 * dx1 + M2 * s.dx2) / self.mtot, (M1 * dy1 + M2 * s.dy2) / self.mtot

    def system_rotation_rate(self, s: Sensed) -> float:
        """Angular momentum about the system CG divided by the inertia about it [rad/s].

        The rate at which the whole hopper tips, which is what the K3 term of eq.
        (18) must damp: in flight the momentum is conserved however the leg swings,
        and the inertia about the CG moves only with the hip angle (~1 % in a
        flight, test_sensing).

        The two point masses about their common CG contribute mu (d x d') and
        mu |d|^2, d = leg CG - body CG = -(r2 e2 + l e1), l = w - r1, e = (sin, cos),
        mu = M1 M2 / (M1 + M2).  With the hip angle phi = theta1 - theta2 and the
        paper's clockwise angles (towards +x), L = I1 theta1' + I2 theta2' - mu (d x
        d')_z works out to joint quantities only -- as it must, the world pose cannot
        matter -- with one sine and one cosine:

            L = I1 th1' + I2 th2' + mu (r2^2 th2' + l^2 th1' + r2 l cos(phi) (th1' + th2')
                                         + r2 w' sin(phi))
            I = I1 + I2 + mu (r2^2 + l^2 + 2 r2 l cos(phi))
        """
        return system_rotation_rate_of(s.theta1, s.theta2, s.dtheta1, s.dtheta2, s.w, s.dw,
                                       self._r1, self._r2, self._M1, self._M2, self._I1,
                                       self._I2)


# --- the same quantities from numbers: the Kinematics methods above and the compiled
# controller (hopper_control.kernel compiles these functions) share one formula each

def foot_of(x2, y2, theta1, theta2, w, r2):
    """Foot position (x0, y0) [m] from the body CG, the angles and the leg length."""
    return (x2 - r2 * sin(theta2) - w * sin(theta1),
            y2 - r2 * cos(theta2) - w * cos(theta1))


def leg_cg_velocity_of(theta1, theta2, dtheta1, dtheta2, w, dw, dx2, dy2, r1, r2):
    """(x1', y1'): leg CG velocity from the body velocity and the joint rates."""
    s1, c1 = sin(theta1), cos(theta1)
    r2d2 = r2 * dtheta2
    wr = (w - r1) * dtheta1
    # leg CG = body CG - r2 e2 - (w - r1) e1, e = (sin, cos)
    return (dx2 - r2d2 * cos(theta2) - dw * s1 - wr * c1,
            dy2 + r2d2 * sin(theta2) - dw * c1 + wr * s1)


def system_rotation_rate_of(theta1, theta2, dtheta1, dtheta2, w, dw, r1, r2, M1, M2, I1, I2):
    """:meth:`Kinematics.system_rotation_rate` from numbers [rad/s]."""
    r2sq = r2 * r2
    phi = theta1 - theta2
    cp = cos(phi)
    l1 = w - r1
    d1, d2 = dtheta1, dtheta2
    r2l1c = r2 * l1 * cp
    mu = M1 * M2 / (M1 + M2)     # reduced mass of leg and body
    L = (I1 * d1 + I2 * d2
         + mu * (r2sq * d2 + l1 * l1 * d1 + r2l1c * (d1 + d2) + r2 * dw * sin(phi)))
    return L / ((I1 + I2) + mu * (r2sq + l1 * l1 + 2.0 * r2l1c))
