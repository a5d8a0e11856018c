"""The paper's controller as an object: ``HopperController.update(sensed) -> (tau, chi_cmd)``.

All a host calls, once per tick, with only sensed quantities
(:class:`hopper_control.sensing.Sensed`); it works the same inside the headless
runner, the ROS ``controller`` node and the return map (``hopper_sim.run.stability``).

The control law itself -- sequencer, vertical control, Methods 1-3, fall latch,
every reading of the paper's text and the equations they implement -- is the
compiled kernel :mod:`hopper_control.kernel`; this class holds its memory and
packed parameters (float arrays) and names what they hold.  The batch engine
(``hopper_sim.run.batch``) runs the same kernel for many hoppers at once.
"""
from __future__ import annotations

import math

from hopper_control import kernel as K
from hopper_control.kernel import FLIGHT_DOWN, FLIGHT_UP, SAFE, STANCE_DOWN, STANCE_UP, Mem
from hopper_control.params import ControllerParams
from hopper_control.sensing import Kinematics, Sensed
from hopper_sim.model.params import ActuatorParams, ModelParams, ParameterError

__all__ = ["HopperController", "FLIGHT_UP", "FLIGHT_DOWN", "STANCE_DOWN", "STANCE_UP", "SAFE"]


def _mem_field(index: Mem, kind: type = float, doc: str = "") -> property:
    """An attribute that lives in the kernel memory ``mem`` (read and written)."""
    i = int(index)

    def get(self):
        return kind(self._mem[i])

    def put(self, value):
        self._mem[i] = value
    return property(get, put, doc=doc)


class HopperController:
    """State machine + vertical energy control + Methods 1-3 (Secs. III-IV)."""

    phase = _mem_field(Mem.PHASE, int, "ControllerPhase value")
    T_st = _mem_field(Mem.T_ST, doc="measured stance time of the last hop (eq. 4 seeds it)")
    chi_cmd = _mem_field(Mem.CHI_CMD, doc="actuator target [m]")
    theta2_d = _mem_field(Mem.THETA2_D, doc="in use: adapted each hop (method 3, "
                                            "theta2_d_adapt)")
    t_td = _mem_field(Mem.T_TD)
    hip_td = _mem_field(Mem.HIP_TD, doc="theta1 - theta2 at touchdown (method 1)")
    x_td_rel = _mem_field(Mem.X_TD_REL, doc="foot x relative to hip at touchdown")
    dx_stance = _mem_field(Mem.DX_STANCE, doc="CG print length (eq. 24/28)")
    speed_cmd = _mem_field(Mem.SPEED_CMD, doc="speed setpoint in use (eq. 23 may set it)")
    hops = _mem_field(Mem.HOPS, int)
    theta1_d = _mem_field(Mem.THETA1_D)
    _started = _mem_field(Mem.STARTED, bool)
    _th2_sum = _mem_field(Mem.TH2_SUM)
    _th2_n = _mem_field(Mem.TH2_N, int)

    def __init__(self, params: ControllerParams | None = None,
                 model: ModelParams | None = None, actuator: ActuatorParams | None = None):
        self.p = params or ControllerParams()
        self.m = model or ModelParams()
        self.a = actuator or ActuatorParams()
        self._prm = K.pack_params(self.p, self.m, self.a)
        self._mem = K.new_mem(self.p, self.m, self.a)
        self.set_model(self.m, self.a)
        self.reset()

    @property
    def last_event(self) -> str:
        """The last event sensed: top, touchdown, bottom, stance-top, liftoff, fall or ''."""
        return K.EVENT_NAMES[int(self._mem[Mem.EVENT])]

    @last_event.setter
    def last_event(self, name: str) -> None:
        self._mem[Mem.EVENT] = K.EVENT_CODES[name]

    @property
    def t_fall(self) -> float | None:
        """Time the fall was sensed (phase SAFE), or None."""
        t = float(self._mem[Mem.T_FALL])
        return None if math.isnan(t) else t

    def reset(self) -> None:
        """Forget the run (events, measured T_st, adapted theta2_d, a latched fall).

        Parameters and model knowledge are kept; the next update() starts afresh
        from the phase its sample shows (stance or flight).
        """
        K.reset_mem(self._mem, self.p, self.m, self.a)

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
        if K.theta2_d_follows_param(new, theta2_d_given):
            self.theta2_d = new.theta2_d
        self.p = new
        self._prm[:] = K.pack_params(new, self.m, self.a)

    def set_model(self, model: ModelParams, actuator: ActuatorParams) -> None:
        """New model knowledge (e.g. gravity switched on, Fig. 6)."""
        self.m = model
        self.a = actuator
        self.kin = Kinematics(model)
        self._prm[:] = K.pack_params(self.p, model, actuator)

    def set_params(self, params: ControllerParams) -> None:
        if not isinstance(params, ControllerParams):
            raise ParameterError("set_params needs ControllerParams")
        self._take(params, params.theta2_d != self.p.theta2_d)

    # --- the kernel's parts, for hosts and tests ------------------------------------------
    def flight_chi(self) -> float:
        """Actuator length during flight (the leg is shortened at the retract event)."""
        return self.a.chi_min

    def flight_energy(self, s: Sensed) -> float:
        """Energy of the CG's vertical motion (:func:`hopper_control.kernel.flight_energy`)."""
        return K.flight_energy(self._prm, K.sensed_tuple(s))

    def _thrust(self, s: Sensed) -> float:
        """Actuator length at BOTTOM for the desired height (:func:`~hopper_control.kernel.thrust`)."""
        return K.thrust(self._prm, K.sensed_tuple(s))

    def _x_err(self, s: Sensed, dx: float, xd: float) -> float:
        """Eq. (18) (:func:`hopper_control.kernel.x_err`)."""
        return K.x_err(self._mem, self._prm, K.sensed_tuple(s), float(dx), float(xd))

    # --- the tick ------------------------------------------------------------------------
    def update(self, s: Sensed) -> tuple[float, float]:
        """One control tick: events, then (tau [N m], chi_cmd [m]) from sensed values."""
        return K.step(self._mem, self._prm, s.t, s.theta1, s.theta2, s.dtheta1, s.dtheta2,
                      s.w, s.dw, s.chi, s.x2, s.y2, s.dx2, s.dy2, bool(s.contact))
