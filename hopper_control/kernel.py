"""The paper's control law, compiled: state sequencer, vertical and horizontal control.

This module *is* the controller: :class:`hopper_control.controller.HopperController`
(the headless runner, the ROS ``controller`` node, the return map) is a thin
wrapper over :func:`step`, and the batch engine (``hopper_sim.run.batch``) calls
the same :func:`step_sensed` for many hoppers in one compiled loop.  No other copy
of the law exists.

Data, all float64 arrays so that numba passes them without boxing:

* ``mem`` (:class:`Mem` indices): what the controller remembers between ticks --
  phase, events, measured T_st, adapted theta2_d, touchdown terms of the sweep.
* ``prm`` (:class:`Prm` indices): the :class:`~hopper_control.params.ControllerParams`
  (string choices as the index of the value in the field's ``choices``, bools as
  0/1) followed by the model and actuator numbers the controller knows, packed
  once by :func:`pack_params` (again at every parameter change, never per tick).
* ``s``: one sensed sample as a tuple in :data:`SENSED` order (the fields of
  :class:`hopper_control.sensing.Sensed`; ``contact`` a bool).

Sequencer (Sec. III): four events from sensed state only --
LIFT-OFF (contact switch opens), TOP (body CG vertical speed turns negative in
flight), TOUCHDOWN (contact closes), BOTTOM (body CG vertical speed turns
positive in stance; at rest, within ``_DY_REST``, it counts as turned).  A
stance whose body turns down again without leaving the ground (pumping from
rest) counts as a lift-off-less TOP: the actuator is retracted and a new
compression starts, which is how hopping is started from rest (Fig. 2).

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
output (:func:`_safe_output`) until the host resets the memory (:func:`reset_mem`).

The compiled arithmetic is the Python arithmetic: numba keeps IEEE order (no
fastmath), and every run of config/scenarios is bit-identical to the one the
pure-Python controller this replaced gave (README, "Batch engine").  The kernels
are compiled with numpy's error model: a division by zero gives inf or nan, which the
controller node's non-finite command check and the integrator's blow-up check report,
not a ZeroDivisionError (each division's raise path kept numba from pruning the
reference counts of the array arguments: the batch engine, hopper_sim.run.batch).
"""
from __future__ import annotations

import math
from dataclasses import fields
from enum import IntEnum

import numpy as np
from numba import njit

from hopper_control.params import ControllerParams
from hopper_control.sensing import Sensed, foot_of, leg_cg_velocity_of, system_rotation_rate_of
from hopper_sim.model.conventions import ControllerPhase
from hopper_sim.model.energy import (
    actuator_extension_of,
    hop_energy_of,
    liftoff_potential_of,
    stance_time,
    vertical_energy_of,
)
from hopper_sim.model.params import ActuatorParams, ModelParams

# the model's formulas (pure Python in hopper_sim.model / sensing), compiled here once
_foot = njit(cache=True, error_model="numpy")(foot_of)
_leg_cg_velocity = njit(cache=True, error_model="numpy")(leg_cg_velocity_of)
_system_rotation_rate = njit(cache=True, error_model="numpy")(system_rotation_rate_of)
_vertical_energy = njit(cache=True, error_model="numpy")(vertical_energy_of)
_liftoff_potential = njit(cache=True, error_model="numpy")(liftoff_potential_of)
_hop_energy = njit(cache=True, error_model="numpy")(hop_energy_of)
_actuator_extension = njit(cache=True, error_model="numpy")(actuator_extension_of)


class Mem(IntEnum):
    """Indices of the controller memory ``mem``."""

    PHASE = 0        #: ControllerPhase value
    STARTED = 1      #: 0 until the first sample set the phase from contact
    T_ST = 2         #: measured stance time of the last hop (eq. 4 seeds it) [s]
    CHI_CMD = 3      #: actuator target [m]
    THETA2_D = 4     #: theta2_d in use: adapted each hop (method 3, theta2_d_adapt) [rad]
    T_TD = 5         #: time of the last touchdown [s]
    HIP_TD = 6       #: theta1 - theta2 at touchdown (method 1) [rad]
    X_TD_REL = 7     #: foot x relative to hip at touchdown [m]
    Q_CG = 8         #: touchdown terms of the sweep (_sweep_torque)
    Q_BODY = 9
    DX_STANCE = 10   #: CG print length (eq. 24/28) [m]
    SPEED_CMD = 11   #: speed setpoint in use (eq. 23 may set it) [m/s]
    HOPS = 12        #: lift-offs so far
    TH2_SUM = 13     #: body angle summed since LIFT-OFF (theta2_d adaptation)
    TH2_N = 14       #: samples in that sum
    THETA1_D = 15    #: leg angle setpoint of the last tick [rad]
    EVENT = 16       #: last event (Event)
    T_FALL = 17      #: time the fall was sensed (nan: none) [s]


N_MEM = len(Mem)


class Event(IntEnum):
    """The last event the sequencer sensed (``Mem.EVENT``); names in EVENT_NAMES."""

    NONE = 0
    TOP = 1
    TOUCHDOWN = 2
    BOTTOM = 3
    STANCE_TOP = 4
    LIFTOFF = 5
    FALL = 6


EVENT_NAMES = {Event.NONE: "", Event.TOP: "top", Event.TOUCHDOWN: "touchdown",
               Event.BOTTOM: "bottom", Event.STANCE_TOP: "stance-top",
               Event.LIFTOFF: "liftoff", Event.FALL: "fall"}
EVENT_CODES = {name: int(code) for code, name in EVENT_NAMES.items()}

_CTL_FIELDS = tuple(f.name for f in fields(ControllerParams))
#: the model and actuator numbers the controller knows, after its own parameters
_MODEL_FIELDS = ("M1", "M2", "I1", "I2", "r1", "r2", "k0", "K_L", "K_G", "g")
_ACT_FIELDS = ("chi_min", "chi_max", "tau_max")
#: Indices of the parameter vector ``prm``: every ControllerParams field by its own
#: name, then the model's (``model_<name>``) and the actuator's (``act_<name>``)
Prm = IntEnum("Prm", {name: i for i, name in enumerate(
    _CTL_FIELDS + tuple("model_" + n for n in _MODEL_FIELDS)
    + tuple("act_" + n for n in _ACT_FIELDS))})
N_PRM = len(Prm)

#: the fields of one sensed sample, in the order of the tuple ``s``
SENSED = Sensed.__slots__
S = IntEnum("S", {name: i for i, name in enumerate(SENSED)})


def choice_code(name: str, value: str) -> int:
    """The number that stands for a string choice of ControllerParams in ``prm``."""
    meta = next(f.metadata for f in fields(ControllerParams) if f.name == name)
    return meta["choices"].index(value)


def pack_params(p: ControllerParams, m: ModelParams, a: ActuatorParams) -> np.ndarray:
    """Parameters -> ``prm`` (once per parameter change; the kernel never sees objects)."""
    out = np.empty(N_PRM)
    for name in _CTL_FIELDS:
        v = getattr(p, name)
        out[Prm[name]] = choice_code(name, v) if isinstance(v, str) else float(v)
    for name in _MODEL_FIELDS:
        out[Prm["model_" + name]] = getattr(m, name)
    for name in _ACT_FIELDS:
        out[Prm["act_" + name]] = getattr(a, name)
    return out


def theta2_d_follows_param(new: ControllerParams, theta2_d_given: bool) -> bool:
    """Whether a parameter change sets theta2_d in use to the parameter ``new.theta2_d``.

    theta2_d in use is the parameter while it is fixed (methods 1, 2 without
    theta2_d_adapt), else the adapted value, restarted from a given theta2_d.
    """
    return theta2_d_given or (new.method != 3 and new.theta2_d_adapt == 0.0)


def reset_mem(mem: np.ndarray, p: ControllerParams, m: ModelParams,
              a: ActuatorParams) -> None:
    """Forget the run (events, measured T_st, adapted theta2_d, a latched fall)."""
    mem[:] = 0.0
    mem[Mem.PHASE] = ControllerPhase.FLIGHT_DOWN
    mem[Mem.T_ST] = stance_time(m)
    mem[Mem.CHI_CMD] = a.chi_min
    mem[Mem.THETA2_D] = p.theta2_d
    mem[Mem.SPEED_CMD] = p.speed
    mem[Mem.EVENT] = Event.NONE
    mem[Mem.T_FALL] = math.nan


def new_mem(p: ControllerParams, m: ModelParams, a: ActuatorParams) -> np.ndarray:
    mem = np.empty(N_MEM)
    reset_mem(mem, p, m, a)
    return mem


# --- plain ints for the compiled code (numba freezes module-level ints) ----------
FLIGHT_UP = int(ControllerPhase.FLIGHT_UP)
FLIGHT_DOWN = int(ControllerPhase.FLIGHT_DOWN)
STANCE_DOWN = int(ControllerPhase.STANCE_DOWN)
STANCE_UP = int(ControllerPhase.STANCE_UP)
SAFE = int(ControllerPhase.SAFE)

_PHASE, _STARTED, _T_ST, _CHI_CMD, _THETA2_D, _T_TD, _HIP_TD, _X_TD_REL, _Q_CG, _Q_BODY, \
    _DX_STANCE, _SPEED_CMD, _HOPS, _TH2_SUM, _TH2_N, _THETA1_D, _EVENT, _T_FALL = \
    (int(v) for v in Mem)
_EV_TOP, _EV_TOUCHDOWN, _EV_BOTTOM, _EV_STANCE_TOP, _EV_LIFTOFF, _EV_FALL = (
    int(Event.TOP), int(Event.TOUCHDOWN), int(Event.BOTTOM), int(Event.STANCE_TOP),
    int(Event.LIFTOFF), int(Event.FALL))

_METHOD = int(Prm.method)
_K1, _K2, _K3 = int(Prm.K1), int(Prm.K2), int(Prm.K3)
_DX_MAX = int(Prm.dx_max)
_M3_PRINT = int(Prm.method3_print)
_LIMIT_K1 = int(Prm.limit_k1_error)
_K3_RATE = int(Prm.k3_rate)
_SWEEP_FF = int(Prm.sweep_rate_ff)
_SWEEP_FRAME = int(Prm.sweep_frame)
_TH2D_ADAPT = int(Prm.theta2_d_adapt)
_ATT_ADAPT = int(Prm.attitude_adapt)
_KP_ST, _KV_ST = int(Prm.Kp_stance), int(Prm.Kv_stance)
_KP_FL, _KV_FL = int(Prm.Kp_flight), int(Prm.Kv_flight)
_KP_ATT, _KV_ATT = int(Prm.Kp_attitude), int(Prm.Kv_attitude)
_POS_CTL, _K_POS, _DX_POS_MAX = int(Prm.position_control), int(Prm.K_pos), int(Prm.dx_pos_max)
_RETRACT, _DESCENT = int(Prm.retract), int(Prm.descent)
_FALL_DETECT, _FALL_TH2, _FALL_HIP = (int(Prm.fall_detect), int(Prm.fall_theta2),
                                      int(Prm.fall_hip))
_HEIGHT, _SPEED, _POSITION = int(Prm.height), int(Prm.speed), int(Prm.position)
_M1, _M2, _I1, _I2, _R1, _R2, _K0, _KL, _KG, _G = (int(Prm["model_" + n])
                                                   for n in _MODEL_FIELDS)
_CHI_MIN, _CHI_MAX, _TAU_MAX = (int(Prm["act_" + n]) for n in _ACT_FIELDS)

_ACTUAL = choice_code("method3_print", "actual")
_K3_SYSTEM = choice_code("k3_rate", "system")
_FRAME_CG, _FRAME_HIP = choice_code("sweep_frame", "cg"), choice_code("sweep_frame", "hip")
_RETRACT_LIFTOFF = choice_code("retract", "liftoff")
_RETRACT_TOP = choice_code("retract", "top")
_RETRACT_TOUCHDOWN = choice_code("retract", "touchdown")
_DESCENT_ACTIVE = choice_code("descent", "active")
_DESCENT_PASSIVE = choice_code("descent", "passive")

(_ST, _STH1, _STH2, _SDTH1, _SDTH2, _SW, _SDW, _SCHI, _SX2, _SY2, _SDX2, _SDY2,
 _SCONTACT) = (int(v) for v in S)

_ARCSIN_LIMIT = 0.99  # keep eqs. (22), (27) away from the arcsin branch point
#: |body CG vertical speed| below this [m/s] is rest, not a direction: BOTTOM
#: ("turns positive") and the stance TOP of pumping compare against it.  A hopper
#: standing still on the stop (the sim's start, or its safe command before a
#: controller answers) drifts at ~1e-17..1e-14 m/s, downward: with a strict 0 a
#: controller whose first sample came a tick after t = 0 sat in compression for ever.
#: Through a real BOTTOM the speed changes ~1e-2 m/s per tick, so the band moves an
#: event by one tick in ~1e-7 of hops.
_DY_REST = 1e-9


@njit(cache=True, error_model="numpy")
def _asin(x):
    if x > _ARCSIN_LIMIT:
        x = _ARCSIN_LIMIT
    elif x < -_ARCSIN_LIMIT:
        x = -_ARCSIN_LIMIT
    return math.asin(x)


# --- helpers --------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def flight_chi(prm):
    """Actuator length during flight (the leg is shortened at the retract event)."""
    return prm[_CHI_MIN]


@njit(cache=True, error_model="numpy")
def _speed_setpoint(prm, s):
    if prm[_POS_CTL] != 0.0:
        v = prm[_K_POS] * (s[_SX2] - prm[_POSITION])          # eq. (23), printed sign
        return min(max(v, -prm[_DX_POS_MAX]), prm[_DX_POS_MAX])
    return prm[_SPEED]


@njit(cache=True, error_model="numpy")
def _cg_print(mem, prm, dx, xd):
    """Eq. (28): CG print length with the desired speed limited to dx +- dx_max."""
    lim = prm[_DX_MAX]
    lo, hi = dx - lim, dx + lim
    return (lo if xd < lo else hi if xd > hi else xd) * mem[_T_ST]


@njit(cache=True, error_model="numpy")
def print_length(mem, prm, dx, xd):
    """Length of the CG print that (25) centres the foot in.

    Method 2: eq. (28) ("Equation (28) replaces (24)").  Method 3: eq. (24),
    x2' T_st, from the actual speed -- its placement is "as before using (18),
    (24), and (25)" -- unless ``method3_print = 'compromise'`` asks for (28).
    """
    if prm[_METHOD] == 3.0 and prm[_M3_PRINT] == _ACTUAL:
        return dx * mem[_T_ST]                                          # eq. (24)
    return _cg_print(mem, prm, dx, xd)                                  # eq. (28)


@njit(cache=True, error_model="numpy")
def system_rotation_rate(prm, s):
    return _system_rotation_rate(s[_STH1], s[_STH2], s[_SDTH1], s[_SDTH2], s[_SW], s[_SDW],
                                 prm[_R1], prm[_R2], prm[_M1], prm[_M2], prm[_I1], prm[_I2])


@njit(cache=True, error_model="numpy")
def x_err(mem, prm, s, dx, xd):
    """Eq. (18)."""
    err = dx - xd
    if prm[_LIMIT_K1] != 0.0 and prm[_METHOD] != 1.0:   # method 1 has no eq. (28)
        lim = prm[_DX_MAX]
        err = lim if err > lim else -lim if err < -lim else err
    rate = system_rotation_rate(prm, s) if prm[_K3_RATE] == _K3_SYSTEM else s[_SDTH2]
    return prm[_K1] * err + prm[_K2] * (s[_STH2] - mem[_THETA2_D]) + prm[_K3] * rate


@njit(cache=True, error_model="numpy")
def _placement_angle(mem, prm, s):
    """Leg angle that places the foot at touchdown: eq. (22) or eqs. (25), (27)."""
    xd = mem[_SPEED_CMD]
    dx = s[_SDX2]
    xe = x_err(mem, prm, s, dx, xd)
    M1, M2 = prm[_M1], prm[_M2]
    num = prm[_R2] * M2 * math.sin(s[_STH2]) + (M1 + M2) * xe
    den = prm[_R1] * M1 + s[_SW] * M2
    if prm[_METHOD] == 1.0:
        return -_asin(num / den)                                        # eq. (22)
    x_td = s[_SW] * num / den + 0.5 * print_length(mem, prm, dx, xd)    # eq. (25)
    return -_asin(x_td / s[_SW])                                        # eq. (20)


# --- vertical control -------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def thrust(prm, s):
    """Actuator length at BOTTOM for the desired height: eqs. (7), (13)-(15)."""
    M1, M2, g, r1, r2, k0 = prm[_M1], prm[_M2], prm[_G], prm[_R1], prm[_R2], prm[_K0]
    x0, y0 = _foot(s[_SX2], s[_SY2], s[_STH1], s[_STH2], s[_SW], r2)
    y1 = y0 + r1 * math.cos(s[_STH1])
    _, dy1 = _leg_cg_velocity(s[_STH1], s[_STH2], s[_SDTH1], s[_SDTH2], s[_SW], s[_SDW],
                              s[_SDX2], s[_SDY2], r1, r2)
    e7 = _vertical_energy(y1, dy1, s[_SY2], s[_SDY2], s[_SW], s[_SCHI], y0, M1, M2, g, k0,
                          prm[_KL], prm[_KG])
    chi_fl = flight_chi(prm)
    e_h = _hop_energy(prm[_HEIGHT], chi_fl, M1, M2, g, r1, r2, k0)
    chi_new = s[_SCHI]
    f = (M1 + M2) / M2
    for _ in range(3):  # pe at lift-off depends on the new length: fixed point
        pe_lo = _liftoff_potential(chi_new, M1, M2, g, r1, r2, k0)
        need = pe_lo + (e_h - pe_lo) * f   # stance energy whose flight part is E_H
        d_chi = _actuator_extension(need - e7, s[_SCHI], s[_SW], k0, prm[_KL])
        if d_chi < 0.0 and prm[_DESCENT] == _DESCENT_PASSIVE:
            d_chi = 0.0
        chi_new = min(max(s[_SCHI] + d_chi, prm[_CHI_MIN]), prm[_CHI_MAX])
    return chi_new


@njit(cache=True, error_model="numpy")
def flight_energy(prm, s):
    """Energy of the CG's vertical motion: (M1+M2) g y_cg + (M1+M2) y_cg'^2 / 2 [J]."""
    M1, M2, r1, r2 = prm[_M1], prm[_M2], prm[_R1], prm[_R2]
    x0, y0 = _foot(s[_SX2], s[_SY2], s[_STH1], s[_STH2], s[_SW], r2)
    y1 = y0 + r1 * math.cos(s[_STH1])
    _, dy1 = _leg_cg_velocity(s[_STH1], s[_STH2], s[_SDTH1], s[_SDTH2], s[_SW], s[_SDW],
                              s[_SDX2], s[_SDY2], r1, r2)
    mt = M1 + M2
    yc = (M1 * y1 + M2 * s[_SY2]) / mt
    vc = (M1 * dy1 + M2 * s[_SDY2]) / mt
    return mt * prm[_G] * yc + 0.5 * mt * vc * vc


# --- falls ------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _fallen(prm, s):
    """A fall, from sensed values: body past fall_theta2 or hip below fall_hip.

    Written so that a non-finite attitude or height also counts as a fall.
    """
    hip = s[_SY2] - prm[_R2] * math.cos(s[_STH2])
    return not (abs(s[_STH2]) <= prm[_FALL_TH2] and hip >= prm[_FALL_HIP])


@njit(cache=True, error_model="numpy")
def _safe_output(mem, prm, s):
    """The output after a fall: no thrust, a passive hip (no torque).

    Actuator to chi_min as in :func:`hopper_control.safety.safe_command`, hip torque
    0 in stance and flight alike: once the actuator has stopped, nothing the
    controller sends can put energy in, however late its answers arrive.  A hip
    damper (``Kv_flight (theta1' - theta2')``, used here before) dissipates only
    when it acts at once: the same damper fed states tens of ms old pumps energy
    in (a fallen hopper's joint rates grew to 36 rad/s with answers 30 ms late, 56
    rad/s at 40 ms, against 2-3 rad/s at 0-25 ms; test_controller.py), and a CI run
    on a loaded machine, its round trip at 20 ms, spun a fallen body 25 turns to
    the sim's energy bound that way.  safe_command's stance branch (servo the body
    upright, eq. 29) is not used: a body past fall_theta2 cannot be righted, and
    that servo, pushing on the planted leg, throws the fallen hopper about (it moved
    x2 over 15-47 m and y2 up to 35 m after the falls of Figs. 6 and 13 with their
    printed gains and of Figs. 11, 12 with a 0.06 m stroke).
    """
    mem[_CHI_CMD] = prm[_CHI_MIN]
    return 0.0, mem[_CHI_CMD]


# --- stance -------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _sweep_torque(mem, prm, s):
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
    M1, M2 = prm[_M1], prm[_M2]
    v = mem[_DX_STANCE] / mem[_T_ST]                   # sweep rate of (26)
    fr = (s[_ST] - mem[_T_TD]) * v                     # frac * Delta x
    frame = prm[_SWEEP_FRAME]
    w, dw = s[_SW], s[_SDW]
    if frame == _FRAME_CG:
        den = prm[_R1] * M1 + w * M2
        u = (mem[_Q_CG] + (M1 + M2) * fr) / den
        du = ((M1 + M2) * v - u * M2 * dw) / den
    elif frame == _FRAME_HIP:
        u = (fr - mem[_X_TD_REL]) / w
        du = (v - u * dw) / w
    else:
        r2 = prm[_R2]
        u = (mem[_Q_BODY] + fr - r2 * math.sin(s[_STH2])) / w
        du = (v - r2 * math.cos(s[_STH2]) * s[_SDTH2] - u * dw) / w
    th1d = _asin(u)                                                     # eq. (27)
    mem[_THETA1_D] = th1d
    rate = 0.0
    if prm[_SWEEP_FF] != 0.0:
        rate = du / max(math.cos(th1d), 0.1)
    return prm[_KP_ST] * (s[_STH1] - th1d) + prm[_KV_ST] * (s[_SDTH1] - rate)


@njit(cache=True, error_model="numpy")
def _stance_torque(mem, prm, s):
    method = prm[_METHOD]
    if method == 1.0:
        # hold the hip angle of touchdown: (theta2 - theta1)_LO = (theta2 - theta1)_TD
        return (prm[_KP_ST] * ((s[_STH1] - s[_STH2]) - mem[_HIP_TD])
                + prm[_KV_ST] * (s[_SDTH1] - s[_SDTH2]))
    if method == 2.0:
        return _sweep_torque(mem, prm, s)
    # method 3: erect the body (eq. 29, stabilising sign, see module doc)
    return -(prm[_KP_ATT] * (s[_STH2] - mem[_THETA2_D]) + prm[_KV_ATT] * s[_SDTH2])


# --- events -------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _top(mem, prm, s):
    mem[_PHASE] = FLIGHT_DOWN
    mem[_EVENT] = _EV_TOP
    if prm[_RETRACT] == _RETRACT_TOP:
        mem[_CHI_CMD] = flight_chi(prm)
    if prm[_DESCENT] == _DESCENT_ACTIVE and flight_energy(prm, s) > 1.02 * _hop_energy(
            prm[_HEIGHT], flight_chi(prm), prm[_M1], prm[_M2], prm[_G], prm[_R1], prm[_R2],
            prm[_K0]):
        # Active descent: lengthen during flight so that shortening at BOTTOM can
        # take energy out of the spring (Sec. III, after eq. 11).
        mem[_CHI_CMD] = prm[_CHI_MAX]


@njit(cache=True, error_model="numpy")
def _touchdown(mem, prm, s):
    mem[_PHASE] = STANCE_DOWN
    mem[_EVENT] = _EV_TOUCHDOWN
    mem[_T_TD] = s[_ST]
    mem[_HIP_TD] = s[_STH1] - s[_STH2]
    x_td_rel = -s[_SW] * math.sin(s[_STH1])
    mem[_X_TD_REL] = x_td_rel
    # touchdown terms of the sweep, see _sweep_torque
    mem[_Q_CG] = (prm[_R1] * prm[_M1] + s[_SW] * prm[_M2]) * math.sin(s[_STH1])
    mem[_Q_BODY] = -x_td_rel + prm[_R2] * math.sin(s[_STH2])   # minus foot re body CG
    mem[_DX_STANCE] = print_length(mem, prm, s[_SDX2], mem[_SPEED_CMD])
    if prm[_RETRACT] == _RETRACT_TOUCHDOWN:
        mem[_CHI_CMD] = flight_chi(prm)


@njit(cache=True, error_model="numpy")
def _liftoff(mem, prm, s):
    mem[_PHASE] = FLIGHT_UP
    mem[_EVENT] = _EV_LIFTOFF
    t_st = s[_ST] - mem[_T_TD]
    if t_st > 0.25 * mem[_T_ST]:
        mem[_T_ST] = t_st  # (a bounce off the ground spring is not a stance)
    mem[_HOPS] += 1.0
    gain = prm[_ATT_ADAPT] if prm[_METHOD] == 3.0 else prm[_TH2D_ADAPT]
    if gain > 0.0 and mem[_TH2_N] != 0.0:
        # theta2_d "selected on each hop to make the average body angle zero" (eq. 29);
        # methods 1, 2 do it through the K2 term of (18) (theta2_d_adapt)
        mean = mem[_TH2_SUM] / mem[_TH2_N]
        mem[_THETA2_D] = min(max(mem[_THETA2_D] - gain * mean, -0.5), 0.5)
    mem[_TH2_SUM] = 0.0
    mem[_TH2_N] = 0.0
    if prm[_RETRACT] == _RETRACT_LIFTOFF:
        mem[_CHI_CMD] = flight_chi(prm)


# --- the tick -----------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def step_sensed(mem, prm, s):
    """One control tick: events, then (tau [N m], chi_cmd [m]) from the sensed tuple s."""
    if mem[_STARTED] == 0.0:
        mem[_PHASE] = STANCE_DOWN if s[_SCONTACT] else FLIGHT_DOWN
        mem[_T_TD] = s[_ST]
        mem[_STARTED] = 1.0
    ph = mem[_PHASE]
    if ph == SAFE:
        return _safe_output(mem, prm, s)
    if prm[_FALL_DETECT] != 0.0 and _fallen(prm, s):
        mem[_PHASE] = SAFE
        mem[_EVENT] = _EV_FALL
        mem[_T_FALL] = s[_ST]
        return _safe_output(mem, prm, s)
    mem[_SPEED_CMD] = _speed_setpoint(prm, s)
    dy2 = s[_SDY2]
    # --- events ---
    if s[_SCONTACT]:
        if ph in (FLIGHT_UP, FLIGHT_DOWN):
            _touchdown(mem, prm, s)
        elif ph == STANCE_DOWN and dy2 >= -_DY_REST:
            mem[_PHASE] = STANCE_UP
            mem[_EVENT] = _EV_BOTTOM
            mem[_CHI_CMD] = thrust(prm, s)
        elif ph == STANCE_UP and dy2 < -_DY_REST:
            # turned down without leaving the ground: pump (start from rest)
            mem[_PHASE] = STANCE_DOWN
            mem[_EVENT] = _EV_STANCE_TOP
            mem[_CHI_CMD] = flight_chi(prm)
    else:
        if ph in (STANCE_DOWN, STANCE_UP):
            _liftoff(mem, prm, s)
        elif ph == FLIGHT_UP and dy2 < 0.0:
            _top(mem, prm, s)
    mem[_TH2_SUM] += s[_STH2]
    mem[_TH2_N] += 1.0
    # --- hip ---
    ph = mem[_PHASE]
    if ph in (STANCE_DOWN, STANCE_UP):
        tau = _stance_torque(mem, prm, s)
    else:
        th1d = _placement_angle(mem, prm, s)
        mem[_THETA1_D] = th1d
        tau = prm[_KP_FL] * (s[_STH1] - th1d) + prm[_KV_FL] * s[_SDTH1]   # eq. (1)
    lim = prm[_TAU_MAX]
    return (lim if tau > lim else -lim if tau < -lim else tau), mem[_CHI_CMD]


@njit(cache=True, error_model="numpy")
def step(mem, prm, t, theta1, theta2, dtheta1, dtheta2, w, dw, chi, x2, y2, dx2, dy2,
         contact):
    """:func:`step_sensed` with the sample as arguments (one call per tick from Python)."""
    return step_sensed(mem, prm, (t, theta1, theta2, dtheta1, dtheta2, w, dw, chi, x2, y2,
                                  dx2, dy2, contact))


def sensed_tuple(s: Sensed) -> tuple:
    """A :class:`Sensed` as the kernel's tuple ``s`` (floats, contact a bool)."""
    return (float(s.t), float(s.theta1), float(s.theta2), float(s.dtheta1), float(s.dtheta2),
            float(s.w), float(s.dw), float(s.chi), float(s.x2), float(s.y2), float(s.dx2),
            float(s.dy2), bool(s.contact))
