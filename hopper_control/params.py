"""Controller parameters: every gain and choice of the paper's control (Secs. III, IV).

Loaded from the ``controller`` section of a ROS 2 params file (see
``config/hopper.yaml``); the model knowledge the controller needs (masses,
lengths, spring, stroke) comes from the shared ``/**`` section, the same numbers
the simulator uses.  All of it can be changed while running
(:meth:`hopper_control.controller.HopperController.set`).
"""
from __future__ import annotations

from dataclasses import dataclass

from hopper_sim.model.params import ParamGroup, param

METHODS = {1: "foot placement", 2: "leg sweeping", 3: "servo attitude"}
RETRACT_EVENTS = ("liftoff", "top", "touchdown")


@dataclass(frozen=True)
class ControllerParams(ParamGroup):
    """Gains and choices; defaults are Appendix II and the Fig. 10/11 gains."""

    PREFIX = "control"
    # --- horizontal (Sec. IV) -------------------------------------------------
    method: int = param(2, "-", "1 foot placement, 2 leg sweeping, 3 servo attitude",
                        lo=1, hi=3, kind=int)
    K1: float = param(0.2, "s", "speed error gain of eq. (18)", lo=0.0, hi=5.0)
    K2: float = param(0.1, "m/rad", "body angle gain of eq. (18)", lo=0.0, hi=5.0)
    K3: float = param(0.1, "m s/rad", "body rate gain of eq. (18)", lo=0.0, hi=5.0)
    dx_max: float = param(0.45, "m/s", "Delta x'_max of eq. (28)", lo=0.0, lo_open=True,
                          hi=10.0)
    method3_print: str = param("actual", "-", "method 3: length of the CG print of (25): "
                               "'actual' x2' T_st, eq. (24) (\"placement ... as before using "
                               "(18), (24), and (25)\"), or 'compromise', eq. (28), which "
                               "\"replaces (24)\" for method 2 (there the K1 speed feedback "
                               "needs K1 > ~T_st/2: Fig. 13's printed 0.15 runs away)",
                               kind=str, choices=("actual", "compromise"))
    limit_k1_error: bool = param(True, "-", "methods 2, 3: clip the speed error of the K1 "
                                 "term of eq. (18) to +-dx_max, as eq. (28) clips the CG "
                                 "print (the 'compromise' desired speed used everywhere)",
                                 kind=bool)
    k3_rate: str = param("system", "-", "rate of the K3 term of eq. (18): 'body' (theta2') "
                         "or 'system' (angular momentum about the CG / inertia about it: "
                         "the momentum is conserved in flight however the leg swings)", kind=str,
                         choices=("body", "system"))
    sweep_rate_ff: bool = param(True, "-", "method 2: the stance servo (1) damps the "
                                "tracking-error rate theta1' - d/dt theta1_d of the sweep "
                                "(26)-(27); false damps theta1' itself as (1) is printed",
                                kind=bool)
    sweep_frame: str = param("cg", "-", "method 2: frame of the CG print in the sweep "
                             "(26)-(27): 'cg' (foot re the CG of eq. (17), the leg's mass "
                             "solved as in (21)-(22), body at its touchdown angle), 'hip' "
                             "((27) as printed, foot re hip) or 'body' (foot re the body CG "
                             "with the sensed theta2(t): destabilises, kept for the record)",
                             kind=str, choices=("cg", "hip", "body"))
    theta2_d: float = param(0.0, "rad", "desired body angle (methods 1, 2; method 3 starts "
                            "from it)", lo=-1.0, hi=1.0)
    theta2_d_adapt: float = param(0.0, "-", "methods 1, 2: per-hop correction of theta2_d "
                                  "by this times the mean body angle of the last hop, as "
                                  "method 3 does (0: theta2_d fixed, as printed; fig10 "
                                  "uses 0.3)", lo=0.0, hi=2.0)
    attitude_adapt: float = param(1.0, "-", "method 3: per-hop correction of theta2_d by "
                                  "the mean body angle of the last hop", lo=0.0, hi=2.0)
    Kp_stance: float = param(1800.0, "N m/rad", "hip servo (1) in stance", lo=0.0, hi=1e5)
    Kv_stance: float = param(200.0, "N m s/rad", "hip servo (1) in stance", lo=0.0, hi=1e4)
    Kp_flight: float = param(1200.0, "N m/rad", "hip servo (1) in flight", lo=0.0, hi=1e5)
    Kv_flight: float = param(60.0, "N m s/rad", "hip servo (1) in flight", lo=0.0, hi=1e4)
    Kp_attitude: float = param(1800.0, "N m/rad", "attitude servo (29), method 3", lo=0.0,
                               hi=1e5)
    Kv_attitude: float = param(200.0, "N m s/rad", "attitude servo (29), method 3", lo=0.0,
                               hi=1e4)
    # --- position (eq. 23) ----------------------------------------------------
    position_control: bool = param(False, "-", "derive the speed setpoint from the position "
                                   "error (eq. 23)", kind=bool)
    K_pos: float = param(0.3, "1/s", "K of eq. (23) (printed sign, see README)", lo=0.0,
                         hi=10.0)
    dx_pos_max: float = param(0.3, "m/s", "speed limit of eq. (23)", lo=0.0, hi=5.0)
    # --- vertical (Sec. III) --------------------------------------------------
    retract: str = param("liftoff", "-", "event at which the leg is shortened", kind=str,
                         choices=RETRACT_EVENTS)
    descent: str = param("active", "-", "lowering the height: 'active' (shorten at BOTTOM) "
                         "or 'passive' (no thrust, losses only)", kind=str,
                         choices=("active", "passive"))
    # --- fall detection (not in the paper) -----------------------------------
    fall_detect: bool = param(True, "-", "latch the safe output (phase SAFE) when a fall is "
                              "sensed, until reset()", kind=bool)
    fall_theta2: float = param(1.2, "rad", "fallen when |theta2| exceeds this (the figures "
                               "stay below 0.6)", lo=0.0, lo_open=True, hi=3.2)
    fall_hip: float = param(0.3, "m", "fallen when the hip (y2 - r2 cos theta2) is below "
                            "this (Fig. 5's 2 m hops compress it to 0.44)", lo=0.0, hi=2.0)
    # --- setpoints (also on topics) -------------------------------------------
    height: float = param(0.4, "m", "desired hop height H at the foot (eq. 14)", lo=0.0,
                          hi=3.0)
    speed: float = param(0.0, "m/s", "desired forward speed x2'_d", lo=-5.0, hi=5.0)
    position: float = param(0.0, "m", "desired position x2_d (with position_control)",
                            lo=-1e4, hi=1e4)
