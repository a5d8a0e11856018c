"""Named state of the hopper and the quantities derived from it (Fig. 1).

``State`` is what users, tests and the ROS nodes handle; the integrator's packed
vector never leaves ``hopper_sim.physics.integrator``/``hopper_sim.physics.sim``.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

from hopper_sim.model import kinematics as kin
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

    # --- derived quantities (Fig. 1; formulas in hopper_sim.model.kinematics) ------
    def hip(self) -> tuple[float, float]:
        """Hip position (x, y) [m]."""
        x, y = kin.hip(self.x0, self.y0, self.theta1, self.w)
        return float(x), float(y)

    def body_cg(self, m: ModelParams) -> tuple[float, float]:
        """Body centre of gravity (x2, y2) [m]."""
        x, y = kin.body_cg(self.x0, self.y0, self.theta1, self.theta2, self.w, m)
        return float(x), float(y)

    def body_velocity(self, m: ModelParams) -> tuple[float, float]:
        """(x2', y2') [m/s]."""
        vx, vy = kin.body_velocity(self.dx0, self.dy0, self.theta1, self.theta2, self.w,
                                   self.dtheta1, self.dtheta2, self.dw, m)
        return float(vx), float(vy)

    def leg_cg(self, m: ModelParams) -> tuple[float, float]:
        """Leg centre of gravity (x1, y1) [m]."""
        x, y = kin.leg_cg(self.x0, self.y0, self.theta1, m)
        return float(x), float(y)

    def system_cg(self, m: ModelParams) -> tuple[float, float]:
        """Centre of gravity of leg and body [m]."""
        x, y = kin.system_cg(*self.leg_cg(m), *self.body_cg(m), m)
        return float(x), float(y)

    def height(self) -> float:
        """Hip height [m] (the top curve of Figs. 2 and 5)."""
        return float(kin.hip_height(self.y0, self.theta1, self.w))

    def speed(self, m: ModelParams) -> float:
        """Forward speed of the body CG, x2' [m/s]."""
        return self.body_velocity(m)[0]
