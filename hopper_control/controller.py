"""The paper's controller: state sequencer, vertical and horizontal control.

``HopperController.update(sensed) -> (tau, chi_cmd)`` is all a host calls, once
per tick, with only sensed quantities (:class:`hopper_control.sensing.Sensed`);
it works the same inside the headless runner and the ROS ``controller`` node.

Sequencer (Sec. III): four events from sensed state only --
LIFT-OFF (contact switch opens), TOP (body CG vertical speed turns negative in
flight), TOUCHDOWN (contact closes), BOTTOM (body CG vertical speed turns
positive in stance).  A stance whose body turns down again without leaving the
ground (pumping from rest) counts as a lift-off-less TOP: the actuator is
retracted and a new compression starts, which is how hopping is started from
rest (Fig. 2).

Sign conventions we had to choose (the paper's print is inconsistent):

* hip torque: +tau on the body, -tau on the leg (Appendix I, eqs. 36, 39), so the
  leg servo (1) ``tau = Kp (theta1 - theta1_d) + Kv theta1'`` is stabilising as
  printed, while the attitude servo (29) needs the opposite sign of its print:
  ``tau = -(Kp (theta2 - theta2_d) + Kv theta2')``.
* position control (23) is used with its printed sign, ``x2'_d = K (x2 - x2_d)``
  clipped to +-dx_pos_max: with foot placement (Method 1) the steady speed answers
  a speed setpoint with the opposite sign (the body leans, K2 term), so the
  printed sign is the stabilising one (README, "Control: readings and deviations").

Readings of ambiguous text (all documented in the README):

* T_st of eqs. (24)-(28) is the stance duration measured on the previous hop
  ("The duration of stance can be recorded from the previous hop"); eq. (4) only
  seeds it (this model's stance lasts ~0.40 s, eq. (4) says 0.314 s).
* the sweeping servo (method 2) is (1) tracking the moving setpoint (27): it damps
  the tracking-error rate theta1' - d/dt theta1_d (``sweep_rate_ff``).
* Method 3 centres the foot in the CG print of eq. (24), x2' T_st from the actual
  speed: the text places its foot "as before using (18), (24), and (25)", and (28)
  "replaces (24)" only for Method 2.  The speed is then fed back by the K1 term
  alone, and Fig. 13's printed K1 = 0.15 tracks its steps; (28) is kept as
  ``method3_print = 'compromise'`` (with it the CG print already moves the foot by
  x2'_d T_st / 2, so the net speed feedback is K1 - T_st/2 and needs K1 > ~0.2 s).
* the K3 term of (18) damps the whole system's rotation rate (``k3_rate``), and the
  speed error of the K1 term is limited to +-dx_max like the CG print of (28)
  (``limit_k1_error``, methods 2 and 3).
* the sweep (26)-(27) moves the foot through the CG print relative to the CG of
  (17) (``sweep_frame = 'cg'``): (26)'s Delta x is a length of the CG's path, and
  (27) is inverted with the leg's mass as (21)-(22) are, the body held at its
  touchdown angle, so that the target still depends only on the inputs the text
  lists (rate of travel, instantaneous leg length, time since TOUCHDOWN, foot
  placement relative to the hip at TOUCHDOWN).  Printed (27) (``'hip'``) sweeps
  the hip by Delta x; the CG then falls 0.04 m behind the hip in every stance and
  Fig. 10 runs at 0.69 m/s instead of 0.75 (README).

Falls (not in the paper): ``|theta2| > fall_theta2`` or the hip below ``fall_hip``
(sensed values only) latch phase SAFE (``ControllerPhase.SAFE``) with a passive
output (:meth:`HopperController._safe_output`) until :meth:`HopperController.reset`.
"""
from __future__ import annotations

import math
from math import asin, cos, sin  # local names: these run several times per tick

from hopper_control.params import ControllerParams
from hopper_control.sensing import Kinematics, Sensed
from hopper_sim.model.conventions import ControllerPhase
from hopper_sim.model.energy import (
    actuator_extension,
    hop_energy,
    liftoff_potential,
    stance_time,
    vertical_energy,
)
from hopper_sim.model.params import ActuatorParams, ModelParams, ParameterError

FLIGHT_UP = int(ControllerPhase.FLIGHT_UP)
FLIGHT_DOWN = int(ControllerPhase.FLIGHT_DOWN)
STANCE_DOWN = int(ControllerPhase.STANCE_DOWN)
STANCE_UP = int(ControllerPhase.STANCE_UP)
SAFE = int(ControllerPhase.SAFE)

_ARCSIN_LIMIT = 0.99  # keep eqs. (22), (27) away from the arcsin branch point


def _asin(x: float) -> float:
    if x > _ARCSIN_LIMIT:       # comparisons, not min/max: several calls per tick
        x = _ARCSIN_LIMIT
    elif x < -_ARCSIN_LIMIT:
        x = -_ARCSIN_LIMIT
    return asin(x)


class HopperController:
    """State machine + vertical energy control + Methods 1-3 (Secs. III-IV)."""

    def __init__(self, params: ControllerParams | None = None,
                 model: ModelParams | None = None, actuator: ActuatorParams | None = None):
        self.p = params or ControllerParams()
        self.m = model or ModelParams()
        self.a = actuator or ActuatorParams()
        self.set_model(self.m, self.a)
        self.reset()

    def reset(self) -> None:
        """Forget the run (events, measured T_st, adapted theta2_d, a latched fall).

        Parameters and model knowledge are kept; the next update() starts afresh
        from the phase its sample shows (stance or flight).
        """
        self.phase = FLIGHT_DOWN
        self._started = False
        self.T_st = stance_time(self.m)       #: measured stance time of the last hop (eq. 4 seeds it)
        self.chi_cmd = self.a.chi_min
        self.theta2_d = self.p.theta2_d       #: in use: adapted each hop (method 3, theta2_d_adapt)
        self.t_td = 0.0
        self.hip_td = 0.0                     #: theta1 - theta2 at touchdown (method 1)
        self.x_td_rel = 0.0                   #: foot x relative to hip at touchdown
        self._q_cg = 0.0                      #: touchdown terms of the sweep (_sweep_torque)
        self._q_body = 0.0
        self.dx_stance = 0.0                  #: CG print length (eq. 24/28)
        self.speed_cmd = self.p.speed         #: speed setpoint in use (eq. 23 may set it)
        self.hops = 0
        self._th2_sum = 0.0
        self._th2_n = 0
        self.theta1_d = 0.0
        self.last_event = ""
        self.t_fall: float | None = None      #: time the fall was sensed (phase SAFE)

    def hop_memory(self) -> dict[str, float]:
        """What this controller carries from one hop into the next, read at TOP.

        The measured stance time T_st, theta2_d in use (adapted per hop), the body
        angle summed since LIFT-OFF for that adaptation (sum and sample count), the
        actuator target.  Everything else it holds is set at TOUCHDOWN before use, or
        recomputed every tick (``hopper_sim.run.stability``'s return map).
        """
        return {"T_st": self.T_st, "theta2_d": self.theta2_d, "th2_sum": self._th2_sum,
                "th2_n": float(self._th2_n), "chi_cmd": self.chi_cmd}

    def resume_at_top(self, T_st: float, theta2_d: float, th2_sum: float = 0.0,
                      th2_n: int = 0, chi_cmd: float | None = None) -> None:
        """Forget the run, then carry on as if TOP had just been sensed with this memory.

        ``chi_cmd`` None: the flight length (the leg was retracted at LIFT-OFF or TOP).
        """
        self.reset()
        self._started = True
        self.phase = FLIGHT_DOWN
        self.last_event = "top"
        self.T_st = float(T_st)
        self.theta2_d = float(theta2_d)
        self._th2_sum = float(th2_sum)
        self._th2_n = int(th2_n)
        self.chi_cmd = self.flight_chi() if chi_cmd is None else float(chi_cmd)

    # --- parameters --------------------------------------------------------------
    def set(self, **changes) -> None:
        """Change parameters while running (validated; ParameterError on a bad one)."""
        new = self.p.replace(**changes)  # validates
        self._take(new, "theta2_d" in changes)

    def _take(self, new: ControllerParams, theta2_d_given: bool) -> None:
        # theta2_d in use: the parameter while it is fixed (methods 1, 2 without
        # theta2_d_adapt), else the adapted value, restarted from a given theta2_d
        fixed = new.method != 3 and new.theta2_d_adapt == 0.0
        if theta2_d_given or fixed:
            self.theta2_d = new.theta2_d
        self.p = new

    def set_model(self, model: ModelParams, actuator: ActuatorParams) -> None:
        """New model knowledge (e.g. gravity switched on, Fig. 6)."""
        self.m = model
        self.a = actuator
        self.kin = Kinematics(model)
        # products of (17)-(22), (25) that every flight tick needs
        self._mt = model.M1 + model.M2
        self._r2M2 = model.r2 * model.M2
        self._r1M1 = model.r1 * model.M1
        self._r2 = model.r2

    def set_params(self, params: ControllerParams) -> None:
        if not isinstance(params, ControllerParams):
            raise ParameterError("set_params needs ControllerParams")
        self._take(params, params.theta2_d != self.p.theta2_d)

    # --- helpers -------------------------------------------------------------------
    def flight_chi(self) -> float:
        """Actuator length during flight (the leg is shortened at the retract event)."""
        return self.a.chi_min

    def _speed_setpoint(self, s: Sensed) -> float:
        p = self.p
        if p.position_control:
            v = p.K_pos * (s.x2 - p.position)          # eq. (23), printed sign
            return min(max(v, -p.dx_pos_max), p.dx_pos_max)
        return p.speed

    def _cg_print(self, dx: float, xd: float) -> float:
        """Eq. (28): CG print length with the desired speed limited to dx +- dx_max."""
        lim = self.p.dx_max
        lo, hi = dx - lim, dx + lim
        return (lo if xd < lo else hi if xd > hi else xd) * self.T_st

    def _print_length(self, dx: float, xd: float) -> float:
        """Length of the CG print that (25) centres the foot in.

        Method 2: eq. (28) ("Equation (28) replaces (24)").  Method 3: eq. (24),
        x2' T_st, from the actual speed -- its placement is "as before using (18),
        (24), and (25)" -- unless ``method3_print = 'compromise'`` asks for (28).
        """
        if self.p.method == 3 and self.p.method3_print == "actual":
            return dx * self.T_st                                        # eq. (24)
        return self._cg_print(dx, xd)                                    # eq. (28)

    def _x_err(self, s: Sensed, dx: float, xd: float) -> float:
        """Eq. (18)."""
        p = self.p
        err = dx - xd
        if p.limit_k1_error and p.method != 1:   # method 1 has no eq. (28)
            lim = p.dx_max
            err = lim if err > lim else -lim if err < -lim else err
        rate = self.kin.system_rotation_rate(s) if p.k3_rate == "system" else s.dtheta2
        return p.K1 * err + p.K2 * (s.theta2 - self.theta2_d) + p.K3 * rate

    def _placement_angle(self, s: Sensed) -> float:
        """Leg angle that places the foot at touchdown: eq. (22) or eqs. (25), (27)."""
        xd = self.speed_cmd
        dx = s.dx2
        x_err = self._x_err(s, dx, xd)
        num = self._r2M2 * sin(s.theta2) + self._mt * x_err
        den = self._r1M1 + s.w * self.m.M2
        if self.p.method == 1:
            return -_asin(num / den)                       # eq. (22)
        x_td = s.w * num / den + 0.5 * self._print_length(dx, xd)   # eq. (25)
        return -_asin(x_td / s.w)                          # eq. (20)

    # --- vertical control ------------------------------------------------------------
    def _thrust(self, s: Sensed) -> float:
        """Actuator length at BOTTOM for the desired height: eqs. (7), (13)-(15)."""
        m = self.m
        x0, y0 = self.kin.foot(s)
        y1 = y0 + m.r1 * cos(s.theta1)
        _, dy1 = self.kin.leg_cg_velocity(s)
        e7 = vertical_energy(y1, dy1, s.y2, s.dy2, s.w, s.chi, y0, m)
        chi_fl = self.flight_chi()
        e_h = hop_energy(self.p.height, chi_fl, m)
        chi_new = s.chi
        f = (m.M1 + m.M2) / m.M2
        for _ in range(3):  # pe at lift-off depends on the new length: fixed point
            pe_lo = liftoff_potential(chi_new, m)
            need = pe_lo + (e_h - pe_lo) * f   # stance energy whose flight part is E_H
            d_chi = actuator_extension(need - e7, s.chi, s.w, m)
            if d_chi < 0.0 and self.p.descent == "passive":
                d_chi = 0.0
            chi_new = min(max(s.chi + d_chi, self.a.chi_min), self.a.chi_max)
        return chi_new

    # --- the tick ------------------------------------------------------------------------
    def update(self, s: Sensed) -> tuple[float, float]:
        """One control tick: events, then (tau [N m], chi_cmd [m]) from sensed values."""
        p = self.p
        if not self._started:
            self.phase = STANCE_DOWN if s.contact else FLIGHT_DOWN
            self.t_td = s.t
            self._started = True
        ph = self.phase
        if ph == SAFE:
            return self._safe_output(s)
        if p.fall_detect and self._fallen(s):
            self.phase = SAFE
            self.last_event = "fall"
            self.t_fall = s.t
            return self._safe_output(s)
        self.speed_cmd = self._speed_setpoint(s) if p.position_control else p.speed
        # --- events ---
        if s.contact:
            if ph in (FLIGHT_UP, FLIGHT_DOWN):
                self._touchdown(s)
            elif ph == STANCE_DOWN and s.dy2 >= 0.0:
                self.phase = STANCE_UP
                self.last_event = "bottom"
                self.chi_cmd = self._thrust(s)
            elif ph == STANCE_UP and s.dy2 < 0.0:
                # turned down without leaving the ground: pump (start from rest)
                self.phase = STANCE_DOWN
                self.last_event = "stance-top"
                self.chi_cmd = self.flight_chi()
        else:
            if ph in (STANCE_DOWN, STANCE_UP):
                self._liftoff(s)
            elif ph == FLIGHT_UP and s.dy2 < 0.0:
                self._top(s)
        self._th2_sum += s.theta2
        self._th2_n += 1
        # --- hip ---
        if self.phase == STANCE_DOWN or self.phase == STANCE_UP:
            tau = self._stance_torque(s)
        else:
            self.theta1_d = self._placement_angle(s)
            tau = p.Kp_flight * (s.theta1 - self.theta1_d) + p.Kv_flight * s.dtheta1   # eq. (1)
        lim = self.a.tau_max
        return (lim if tau > lim else -lim if tau < -lim else tau), self.chi_cmd

    # --- falls ---------------------------------------------------------------------------
    def _fallen(self, s: Sensed) -> bool:
        """A fall, from sensed values: body past fall_theta2 or hip below fall_hip.

        Written so that a non-finite attitude or height also counts as a fall.
        """
        p = self.p
        hip = s.y2 - self._r2 * cos(s.theta2)
        return not (abs(s.theta2) <= p.fall_theta2 and hip >= p.fall_hip)

    def _safe_output(self, s: Sensed) -> tuple[float, float]:
        """The output after a fall: no thrust, a passive hip.

        Actuator to chi_min as in :func:`hopper_control.safety.safe_command`; hip
        torque ``Kv_flight (theta1' - theta2')`` in stance and flight alike, which is
        safe_command's flight branch with Kp = 0.  Its power is -Kv (theta1' -
        theta2')^2 <= 0, so once the actuator has stopped the hopper can only lose
        energy.  safe_command's stance branch (servo the body upright, eq. 29) is
        not used: a body past fall_theta2 cannot be righted, and that servo, pushing
        on the planted leg, throws the fallen hopper about (it moved x2 over 15-47 m
        and y2 up to 35 m after the falls of Figs. 6 and 13 with their printed gains
        and of Figs. 11, 12 with a 0.06 m stroke); a joint spring (Kp) would release
        1/2 Kp (theta1 - theta2)^2 at the switch.
        """
        p = self.p
        tau = p.Kv_flight * (s.dtheta1 - s.dtheta2)
        if not math.isfinite(tau):
            tau = 0.0
        self.chi_cmd = self.a.chi_min
        lim = self.a.tau_max
        return min(max(tau, -lim), lim), self.chi_cmd

    def _stance_torque(self, s: Sensed) -> float:
        p = self.p
        if p.method == 1:
            # hold the hip angle of touchdown: (theta2 - theta1)_LO = (theta2 - theta1)_TD
            return (p.Kp_stance * ((s.theta1 - s.theta2) - self.hip_td)
                    + p.Kv_stance * (s.dtheta1 - s.dtheta2))
        if p.method == 2:
            return self._sweep_torque(s)
        # method 3: erect the body (eq. 29, stabilising sign, see module doc)
        return -(p.Kp_attitude * (s.theta2 - self.theta2_d) + p.Kv_attitude * s.dtheta2)

    def _sweep_torque(self, s: Sensed) -> float:
        """Method 2 in stance: servo (1) on the sweep (26)-(27).

        The foot moves back through the CG print, Delta x (eq. 28) in T_st, from
        where it landed.  sin(theta1_d) = u and its rate u' (for sweep_rate_ff):

        * 'cg': the foot re the CG of eq. (17) moves by frac * Delta x; with the body
          at its touchdown angle, (17) + (20) give (M2 w + r1 M1) sin(theta1) =
          (M2 w_TD + r1 M1) sin(theta1_TD) + (M1 + M2) frac Delta x -- the
          simultaneous solution of (21)-(22) ("once again, taking the kinematics of
          the model into account"), from the printed inputs only.
        * 'hip': (27) as printed, the foot re the hip: w sin(theta1) = w_TD
          sin(theta1_TD) + frac Delta x.
        * 'body': the foot re the body CG, theta2 sensed every tick.
        """
        p = self.p
        m = self.m
        v = self.dx_stance / self.T_st                     # sweep rate of (26)
        fr = (s.t - self.t_td) * v                         # frac * Delta x
        frame = p.sweep_frame
        if frame == "cg":
            den = self._r1M1 + s.w * m.M2
            u = (self._q_cg + self._mt * fr) / den
            du = (self._mt * v - u * m.M2 * s.dw) / den
        elif frame == "hip":
            u = (fr - self.x_td_rel) / s.w
            du = (v - u * s.dw) / s.w
        else:
            u = (self._q_body + fr - m.r2 * sin(s.theta2)) / s.w
            du = (v - m.r2 * cos(s.theta2) * s.dtheta2 - u * s.dw) / s.w
        self.theta1_d = _asin(u)                                             # eq. (27)
        rate = 0.0
        if p.sweep_rate_ff:
            rate = du / max(cos(self.theta1_d), 0.1)
        return p.Kp_stance * (s.theta1 - self.theta1_d) + p.Kv_stance * (s.dtheta1 - rate)

    def _top(self, s: Sensed) -> None:
        p = self.p
        self.phase = FLIGHT_DOWN
        self.last_event = "top"
        if p.retract == "top":
            self.chi_cmd = self.flight_chi()
        if p.descent == "active" and self.flight_energy(s) > 1.02 * hop_energy(
                p.height, self.flight_chi(), self.m):
            # Active descent: lengthen during flight so that shortening at BOTTOM can
            # take energy out of the spring (Sec. III, after eq. 11).
            self.chi_cmd = self.a.chi_max

    def flight_energy(self, s: Sensed) -> float:
        """Energy of the CG's vertical motion: (M1+M2) g y_cg + (M1+M2) y_cg'^2 / 2 [J]."""
        m = self.m
        x0, y0 = self.kin.foot(s)
        y1 = y0 + m.r1 * cos(s.theta1)
        _, dy1 = self.kin.leg_cg_velocity(s)
        mt = m.M1 + m.M2
        yc = (m.M1 * y1 + m.M2 * s.y2) / mt
        vc = (m.M1 * dy1 + m.M2 * s.dy2) / mt
        return mt * m.g * yc + 0.5 * mt * vc * vc

    def _touchdown(self, s: Sensed) -> None:
        self.phase = STANCE_DOWN
        self.last_event = "touchdown"
        self.t_td = s.t
        self.hip_td = s.theta1 - s.theta2
        self.x_td_rel = -s.w * sin(s.theta1)
        m = self.m              # touchdown terms of the sweep, see _sweep_torque
        self._q_cg = (self._r1M1 + s.w * m.M2) * sin(s.theta1)
        self._q_body = -self.x_td_rel + m.r2 * sin(s.theta2)   # minus foot re body CG
        self.dx_stance = self._print_length(s.dx2, self.speed_cmd)
        if self.p.retract == "touchdown":
            self.chi_cmd = self.flight_chi()

    def _liftoff(self, s: Sensed) -> None:
        self.phase = FLIGHT_UP
        self.last_event = "liftoff"
        t_st = s.t - self.t_td
        if t_st > 0.25 * self.T_st:
            self.T_st = t_st  # (a bounce off the ground spring is not a stance)
        self.hops += 1
        gain = self.p.attitude_adapt if self.p.method == 3 else self.p.theta2_d_adapt
        if gain > 0.0 and self._th2_n:
            # theta2_d "selected on each hop to make the average body angle zero" (eq. 29);
            # methods 1, 2 do it through the K2 term of (18) (theta2_d_adapt)
            mean = self._th2_sum / self._th2_n
            self.theta2_d = min(max(self.theta2_d - gain * mean, -0.5), 0.5)
        self._th2_sum = 0.0
        self._th2_n = 0
        if self.p.retract == "liftoff":
            self.chi_cmd = self.flight_chi()
