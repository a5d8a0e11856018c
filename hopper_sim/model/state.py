"""Named state of the hopper and the quantities derived from it (Fig. 1).

``State`` is what users, tests and the ROS nodes handle; the integrator's packed
vector never leaves ``hopper_sim.physics.integrator``/``hopper_sim.physics.sim``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from hopper_sim.model.params import ModelParams


@dataclass(frozen=True)
class State:
    """Generalised coordinates and rates (paper's names), actuator, contact.

    Angles from the vertical, positive leaning towards +x (= ROS pitch, see
    ``hopper_sim.model.conventions``).  ``x_td`` is the rest position of the horizontal
    ground spring, reset at every touchdown.
    """

    x0: float = 0.0        #: foot x [m]
    y0: float = 0.0        #: foot height [m] (< 0: in the ground spring)
    theta1: float = 0.0    #: leg angle [rad]
    theta2: float = 0.0    #: body angle [rad]
    w: float = 1.0         #: foot-to-hip distance [m]
    dx0: float = 0.0
    dy0: float = 0.0
    dtheta1: float = 0.0
    dtheta2: float = 0.0
    dw: float = 0.0
    chi: float = 0.02      #: actuator length [m]
    dchi: float = 0.0
    x_td: float = 0.0      #: touchdown anchor of the ground spring [m]
    contact: bool = False  #: foot in the ground spring (y0 < 0)
    spring: bool = True    #: leg force from the spring (s > 0), not the stop
    t: float = 0.0         #: time [s]

    def replace(self, **changes: float) -> State:
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    # --- derived quantities (Fig. 1) ---------------------------------------
    def hip(self) -> tuple[float, float]:
        """Hip position (x, y) [m]."""
        return (self.x0 + self.w * math.sin(self.theta1),
                self.y0 + self.w * math.cos(self.theta1))

    def body_cg(self, m: ModelParams) -> tuple[float, float]:
        """Body centre of gravity (x2, y2) [m]."""
        xh, yh = self.hip()
        return xh + m.r2 * math.sin(self.theta2), yh + m.r2 * math.cos(self.theta2)

    def body_velocity(self, m: ModelParams) -> tuple[float, float]:
        """(x2', y2') [m/s]."""
        s1, c1 = math.sin(self.theta1), math.cos(self.theta1)
        s2, c2 = math.sin(self.theta2), math.cos(self.theta2)
        return (self.dx0 + self.dw * s1 + self.w * c1 * self.dtheta1 + m.r2 * c2 * self.dtheta2,
                self.dy0 + self.dw * c1 - self.w * s1 * self.dtheta1 - m.r2 * s2 * self.dtheta2)

    def leg_cg(self, m: ModelParams) -> tuple[float, float]:
        """Leg centre of gravity (x1, y1) [m]."""
        return (self.x0 + m.r1 * math.sin(self.theta1),
                self.y0 + m.r1 * math.cos(self.theta1))

    def system_cg(self, m: ModelParams) -> tuple[float, float]:
        """Centre of gravity of leg and body [m]."""
        x1, y1 = self.leg_cg(m)
        x2, y2 = self.body_cg(m)
        tot = m.M1 + m.M2
        return (m.M1 * x1 + m.M2 * x2) / tot, (m.M1 * y1 + m.M2 * y2) / tot

    def height(self) -> float:
        """Hip height [m] (the top curve of Figs. 2 and 5)."""
        return self.hip()[1]

    def speed(self, m: ModelParams) -> float:
        """Forward speed of the body CG, x2' [m/s]."""
        return self.body_velocity(m)[0]
