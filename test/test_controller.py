"""Unit tests of the controller core (hopper_control): sequencer, eqs. (15), (22), (25)-(27),
fall detection.

The controller sees only :class:`hopper_control.sensing.Sensed`; most tests build
one by hand.  The sequencer test closes the loop with the simulator, feeding the
controller nothing but the sensed columns of each tick.
"""
from __future__ import annotations

import math

import pytest

import hopper_control.controller as controller_module
from hopper_control.controller import (
    FLIGHT_DOWN,
    FLIGHT_UP,
    SAFE,
    STANCE_DOWN,
    STANCE_UP,
    HopperController,
)
from hopper_control.params import ControllerParams
from hopper_control.sensing import Sensed
from hopper_sim.model.energy import hop_energy, vertical_energy
from hopper_sim.model.params import ActuatorParams, ModelParams, ParameterError
from hopper_sim.physics.sim import Simulator
from hopper_sim.run.wire import sensed_from_row

M = ModelParams()
A = ActuatorParams()


def _closed_loop(seconds: float, **params):
    """Simulator + controller from rest; returns the controller's event list."""
    sim = Simulator()
    sim.reset(sim.resting_state())
    ctl = HopperController(ControllerParams().replace(**params), M, A)
    s = Sensed()
    events = []
    for _ in range(int(seconds * 1000)):
        sensed_from_row(sim.record_row().tolist(), s)
        before = ctl.hops, ctl.phase
        tau, chi = ctl.update(s)
        if ctl.phase != before[1]:
            events.append((s.t, ctl.last_event))
        sim.step_fast(tau, chi)
    return ctl, events


def test_sequencer_order_one_event_of_each_per_hop():
    ctl, events = _closed_loop(6.0)
    names = [e for _, e in events]
    # from rest: a pump may be a "stance-top" (turn down without leaving the ground);
    # after the first lift-off the cycle is strict
    first = names.index("liftoff")
    cycle = names[first:]
    expected = ["liftoff", "top", "touchdown", "bottom"]
    assert len(cycle) >= 20
    for i, e in enumerate(cycle):
        assert e == expected[i % 4], (i, cycle[max(0, i - 4):i + 2])
    # exactly one of each per hop: the lift-off count equals the hop counter
    assert cycle.count("liftoff") == ctl.hops
    assert abs(cycle.count("touchdown") - ctl.hops) <= 1


@pytest.mark.parametrize("ticks_before", [1, 50, 2000])
def test_a_controller_that_joins_a_hopper_at_rest_starts_it_hopping(ticks_before):
    """A controller's first sample need not be t = 0: a sim applies its safe command
    (chi_min, no torque) until a controller answers, and the hopper stands on its stop.
    Its body's vertical speed is then numerical noise (~-1e-17 m/s, drifting down),
    which is rest for BOTTOM, not a compression still going on."""
    sim = Simulator()
    sim.reset(sim.resting_state())
    for _ in range(ticks_before):
        sim.step_fast(0.0, A.chi_min)
    s = sensed_from_row(sim.record_row().tolist(), Sensed())
    assert s.contact and abs(s.dy2) < 1e-12      # at rest, as the controller finds it
    ctl = HopperController(ControllerParams().replace(speed=0.2), M, A)
    for _ in range(2000):
        sensed_from_row(sim.record_row().tolist(), s)
        tau, chi = ctl.update(s)
        sim.step_fast(tau, chi)
    assert ctl.hops >= 1 and ctl.phase != SAFE, (ctl.hops, ctl.phase)


def test_sequencer_from_sensed_state_by_hand():
    ctl = HopperController()
    s = Sensed(t=0.0, w=1.02, chi=A.chi_min, y2=2.0, dy2=1.0, contact=False)
    ctl.update(s)
    ctl.phase = FLIGHT_UP           # moving up in flight
    s.t, s.dy2 = 0.001, -0.01       # body CG turns down: TOP
    ctl.update(s)
    assert (ctl.phase, ctl.last_event) == (FLIGHT_DOWN, "top")
    s.t, s.contact, s.dy2 = 0.002, True, -2.0   # foot switch closes: TOUCHDOWN
    ctl.update(s)
    assert (ctl.phase, ctl.last_event) == (STANCE_DOWN, "touchdown")
    s.t, s.w, s.dy2 = 0.1, 0.75, 0.001          # body CG turns up: BOTTOM
    ctl.update(s)
    assert (ctl.phase, ctl.last_event) == (STANCE_UP, "bottom")
    s.t, s.contact, s.w, s.dy2 = 0.3, False, 1.05, 2.0   # switch opens: LIFT-OFF
    ctl.update(s)
    assert (ctl.phase, ctl.last_event) == (FLIGHT_UP, "liftoff")
    assert ctl.hops == 1
    assert ctl.T_st == pytest.approx(0.298)     # measured stance time (eq. 24)


def _bottom_sample(w: float, chi: float) -> Sensed:
    """Upright and still at BOTTOM, foot on the ground with the static ground sag."""
    y0 = -(M.M1 + M.M2) * M.g / M.K_G
    return Sensed(t=1.0, w=w, chi=chi, y2=y0 + w + M.r2, dy2=0.0, contact=True)


@pytest.mark.parametrize("height", [0.3, 0.4, 0.5])
def test_thrust_eq15_injects_the_predicted_energy(height):
    ctl = HopperController(ControllerParams(height=height), M, A)
    s = _bottom_sample(w=0.75, chi=0.03)
    chi_new = ctl._thrust(s)
    assert A.chi_min <= chi_new <= A.chi_max
    y0 = s.y2 - M.r2 - s.w
    y1 = y0 + M.r1
    e_before = vertical_energy(y1, 0.0, s.y2, 0.0, s.w, s.chi, y0, M)          # eq. (7)
    e_after = vertical_energy(y1, 0.0, s.y2, 0.0, s.w, chi_new, y0, M)
    # energy the actuator step adds to the spring, eq. (11)
    d = chi_new - s.chi
    de11 = M.K_L * (0.5 * d * d + d * (s.chi - s.w + M.k0))
    assert e_after - e_before == pytest.approx(de11, rel=1e-9)
    # eq. (13): after the lift-off loss (10) the flight energy is E_H of eq. (14).
    # 0.01 J (5e-5 of E_H): the controller solves for the lift-off potential, which
    # depends on the new chi, with 3 fixed-point steps.
    pe_lo = M.g * (M.M1 * M.r1 + M.M2 * (M.k0 + chi_new + M.r2))
    e_flight = pe_lo + M.M2 / (M.M1 + M.M2) * (e_after - pe_lo)
    assert e_flight == pytest.approx(hop_energy(height, A.chi_min, M), abs=0.01)


def test_thrust_passive_descent_never_shortens():
    ctl = HopperController(ControllerParams(height=0.05, descent="passive"), M, A)
    s = _bottom_sample(w=0.70, chi=0.10)
    assert ctl._thrust(s) == pytest.approx(0.10)
    ctl.set(descent="active")
    assert ctl._thrust(s) < 0.10


def _flight_sample(**kw) -> Sensed:
    base = dict(t=0.5, theta1=0.0, theta2=0.1, dtheta1=0.0, dtheta2=0.2, w=1.02,
                chi=A.chi_min, x2=0.0, y2=2.0, dx2=0.9, dy2=-0.5, contact=False)
    base.update(kw)
    return Sensed(**base)


def test_placement_eq22_method1_by_hand():
    p = ControllerParams(method=1, K1=0.25, K2=0.3, K3=0.1, k3_rate="body", speed=0.5)
    ctl = HopperController(p, M, A)
    s = _flight_sample()
    ctl.update(s)
    ctl.phase = FLIGHT_DOWN
    ctl.update(s)
    x_err = 0.25 * (0.9 - 0.5) + 0.3 * 0.1 + 0.1 * 0.2                          # eq. (18)
    num = M.r2 * M.M2 * math.sin(0.1) + (M.M1 + M.M2) * x_err
    theta1 = -math.asin(num / (M.r1 * M.M1 + 1.02 * M.M2))                     # eq. (22)
    assert ctl.theta1_d == pytest.approx(theta1, abs=1e-12)
    # and the foot lands at x_CG + x_ERR (eq. 19) given eq. (17) at that angle
    x_cg = ((M.r1 - 1.02) * M.M1 * math.sin(theta1) + M.r2 * M.M2 * math.sin(0.1)) / (
        M.M1 + M.M2)
    assert -1.02 * math.sin(theta1) == pytest.approx(x_cg + x_err, abs=1e-12)


@pytest.mark.parametrize("speed, dx2", [(0.75, 0.9), (2.0, 1.0), (0.0, 0.2)])
def test_placement_eq25_method2_by_hand(speed, dx2):
    p = ControllerParams(method=2, K1=0.2, K2=0.1, K3=0.1, k3_rate="body", speed=speed,
                         dx_max=0.45, limit_k1_error=True)
    ctl = HopperController(p, M, A)
    ctl.T_st = 0.40                                  # as measured on the previous hop
    s = _flight_sample(dx2=dx2)
    ctl.update(s)
    xd_lim = min(max(speed, dx2 - 0.45), dx2 + 0.45)                           # eq. (28)
    err = min(max(dx2 - speed, -0.45), 0.45)
    x_err = 0.2 * err + 0.1 * 0.1 + 0.1 * 0.2                                  # eq. (18)
    x_td = 1.02 * (M.r2 * M.M2 * math.sin(0.1) + (M.M1 + M.M2) * x_err) / (
        M.r1 * M.M1 + 1.02 * M.M2) + 0.5 * xd_lim * 0.40                        # eq. (25)
    assert ctl.theta1_d == pytest.approx(-math.asin(x_td / 1.02), abs=1e-12)   # eq. (20)


@pytest.mark.parametrize("reading", ["actual", "compromise"])
@pytest.mark.parametrize("speed, dx2", [(2.0, 1.0), (0.0, 0.2), (1.0, 1.3)])
def test_placement_method3_eq24_or_eq28_by_hand(reading, speed, dx2):
    # Method 3 places the foot "as before using (18), (24), and (25)": the CG print
    # x2' T_st of eq. (24) from the actual speed; 'compromise' is eq. (28), Method 2's
    p = ControllerParams(method=3, K1=0.15, K2=0.0, K3=0.0, speed=speed, dx_max=0.5,
                         limit_k1_error=True, method3_print=reading)
    ctl = HopperController(p, M, A)
    ctl.T_st = 0.40
    s = _flight_sample(dx2=dx2)
    ctl.update(s)
    if reading == "actual":
        dx_stance = dx2 * 0.40                                                 # eq. (24)
    else:
        dx_stance = min(max(speed, dx2 - 0.5), dx2 + 0.5) * 0.40               # eq. (28)
    x_err = 0.15 * min(max(dx2 - speed, -0.5), 0.5)                            # eq. (18)
    x_td = 1.02 * (M.r2 * M.M2 * math.sin(0.1) + (M.M1 + M.M2) * x_err) / (
        M.r1 * M.M1 + 1.02 * M.M2) + 0.5 * dx_stance                            # eq. (25)
    assert ctl.theta1_d == pytest.approx(-math.asin(x_td / 1.02), abs=1e-12)   # eq. (20)
    # and the two readings differ whenever the speed is off its setpoint
    other = HopperController(p.replace(method3_print="compromise" if reading == "actual"
                                       else "actual"), M, A)
    other.T_st = 0.40
    other.update(s)
    assert abs(other.theta1_d - ctl.theta1_d) > 1e-3


def _to_top(sim, ctl, s, hops):
    """Step the closed loop until the controller senses TOP with more than ``hops`` hops."""
    for _ in range(5000):
        sensed_from_row(sim.record_row().tolist(), s)
        tau, chi = ctl.update(s)
        if ctl.last_event == "top" and ctl.hops > hops:
            return tau, chi
        sim.step_fast(tau, chi)
    raise AssertionError("no TOP")


def test_resume_at_top_carries_the_hop_memory():
    # The return map (hopper_sim.run.stability) restarts a fresh controller at TOP
    # from hop_memory(): the next hop must go exactly as the original's does.
    # Method 3 running (T_st, theta2_d and the th2 sum all matter).
    p = ControllerParams(method=3, speed=0.5, K1=0.15, K2=0.0, K3=0.0)
    sim = Simulator()
    sim.reset(sim.resting_state())
    ctl = HopperController(p, M, A)
    s = Sensed()
    _to_top(sim, ctl, s, 3)
    state, mem = sim.state, ctl.hop_memory()
    sim2 = Simulator()
    sim2.reset(state)
    ctl2 = HopperController(p, M, A)
    ctl2.resume_at_top(mem["T_st"], mem["theta2_d"], mem["th2_sum"], int(mem["th2_n"]),
                       mem["chi_cmd"])
    assert ctl2.hop_memory() == mem
    ctl.last_event = ""                      # the TOP just sensed is not the next one
    _to_top(sim, ctl, s, 4)
    _to_top(sim2, ctl2, Sensed(), 0)
    a, b = sim.state, sim2.state
    assert b.t == pytest.approx(a.t, abs=1e-9)
    for k in ("theta1", "theta2", "dx0", "dtheta2", "w", "y0"):
        assert getattr(b, k) == pytest.approx(getattr(a, k), abs=1e-9), k
    assert ctl2.theta2_d == pytest.approx(ctl.theta2_d, abs=1e-12)
    assert ctl2.T_st == pytest.approx(ctl.T_st, abs=1e-12)


@pytest.mark.parametrize("frame", ["cg", "hip"])
def test_sweep_eq26_27_by_hand(frame):
    p = ControllerParams(method=2, speed=0.75, k3_rate="body", sweep_frame=frame)
    ctl = HopperController(p, M, A)
    ctl.T_st = 0.40
    s = _flight_sample(theta1=-0.15, dx2=0.75)
    ctl.update(s)
    ctl.phase = FLIGHT_DOWN
    s.t, s.contact = 1.0, True
    ctl.update(s)                                    # TOUCHDOWN
    assert ctl.dx_stance == pytest.approx(0.75 * 0.40)                         # eq. (28)
    assert ctl.theta1_d == pytest.approx(-0.15, abs=1e-12)   # the sweep starts where it landed
    s.t, s.w, s.dy2 = 1.1, 0.8, -1.0
    ctl.update(s)
    frac_dx = (0.1 / 0.40) * 0.30                                              # eq. (26)
    if frame == "hip":
        # (27) as printed: the foot re the hip, x = x_TD - frac dx, theta1 = -asin(x / w)
        x = -1.02 * math.sin(-0.15) - frac_dx
        assert ctl.theta1_d == pytest.approx(-math.asin(x / 0.8), abs=1e-12)
    else:
        # the foot re the CG of eq. (17), body at its touchdown angle (0.1 rad), moves
        # back by frac dx; theta1 from (22) with x_ERR -> that position
        mt, th2 = M.M1 + M.M2, 0.1

        def foot_re_cg(th1, w):          # eqs. (17), (20): foot minus CG, re the hip
            return -w * math.sin(th1) - ((M.r1 - w) * M.M1 * math.sin(th1)
                                         + M.r2 * M.M2 * math.sin(th2)) / mt
        d = foot_re_cg(-0.15, 1.02) - frac_dx
        theta1 = -math.asin((M.r2 * M.M2 * math.sin(th2) + mt * d)
                            / (M.r1 * M.M1 + 0.8 * M.M2))                      # eq. (22)
        assert ctl.theta1_d == pytest.approx(theta1, abs=1e-12)
        assert foot_re_cg(ctl.theta1_d, 0.8) == pytest.approx(d, abs=1e-12)


@pytest.mark.parametrize("frame", ["cg", "hip", "body"])
def test_sweep_rate_feedforward_is_the_setpoint_rate(frame):
    # sweep_rate_ff: the servo damps theta1' - d/dt theta1_d; check d/dt by differences
    p = ControllerParams(method=2, speed=1.0, sweep_frame=frame)
    ctl = HopperController(p, M, A)
    ctl.T_st = 0.40
    s = _flight_sample(theta1=-0.2, dx2=1.0)
    ctl.update(s)
    s.t, s.contact = 1.0, True
    ctl.update(s)                                    # TOUCHDOWN
    dt, w0, dw, th2, dth2 = 1e-6, 0.85, -1.5, 0.05, 0.3

    def setpoint(t):
        s.t, s.w, s.dw, s.theta2, s.dtheta2 = t, w0 + dw * (t - 1.1), dw, \
            th2 + dth2 * (t - 1.1), dth2
        s.dtheta1 = 0.0
        tau = ctl.update(s)[0]
        return ctl.theta1_d, tau
    (a, _), (b, _) = setpoint(1.1 - dt), setpoint(1.1 + dt)
    th1d, tau = setpoint(1.1)
    rate = (b - a) / (2 * dt)
    # tau = Kp (theta1 - theta1_d) + Kv (theta1' - rate) with theta1' = 0
    assert tau == pytest.approx(p.Kp_stance * (s.theta1 - th1d) - p.Kv_stance * rate,
                                rel=1e-6)


# --- falls --------------------------------------------------------------------------------

def _running_controller(**kw) -> tuple[HopperController, Sensed]:
    ctl = HopperController(ControllerParams(method=2, speed=0.5, **kw), M, A)
    s = _flight_sample(theta2=0.05, dtheta2=0.0, y2=1.6)
    ctl.update(s)
    return ctl, s


@pytest.mark.parametrize("change", [dict(theta2=1.25), dict(theta2=-1.3),
                                    dict(theta2=0.0, y2=0.25 + M.r2),
                                    dict(theta2=float("nan")), dict(y2=float("nan"))])
def test_fall_is_detected_from_sensed_values(change):
    ctl, s = _running_controller()
    assert ctl.phase != SAFE
    s.t = 0.6
    for k, v in change.items():
        setattr(s, k, v)
    tau, chi = ctl.update(s)
    assert ctl.phase == SAFE and ctl.last_event == "fall" and ctl.t_fall == 0.6
    assert math.isfinite(tau) and chi == A.chi_min


def test_no_fall_inside_the_limits():
    ctl, s = _running_controller()
    for th2, y2 in [(1.19, 1.6), (-1.19, 1.6), (0.0, 0.31 + M.r2)]:
        s.theta2, s.y2 = th2, y2
        ctl.update(s)
        assert ctl.phase != SAFE, (th2, y2)
    ctl, s = _running_controller(fall_detect=False)
    s.theta2 = 1.5
    ctl.update(s)
    assert ctl.phase != SAFE


def test_safe_is_latched_passive_and_cleared_by_reset():
    ctl, s = _running_controller()
    s.theta2 = 1.4
    ctl.update(s)
    assert ctl.phase == SAFE
    # upright again, stance, flight: still SAFE, no thrust, no hip torque
    for contact in (True, False, True):
        s.t += 0.01
        s.theta2, s.contact, s.dtheta1, s.dtheta2, s.theta1 = 0.0, contact, 0.7, -0.2, 0.3
        tau, chi = ctl.update(s)
        assert ctl.phase == SAFE and chi == A.chi_min and tau == 0.0
    ctl.reset()
    assert ctl.phase != SAFE and ctl.t_fall is None and ctl.hops == 0
    s.contact = True
    ctl.update(s)
    assert ctl.phase == STANCE_DOWN              # starts afresh from what it senses


def _fallen_joint_rates(delay_ticks: int, seconds: float = 8.0) -> float:
    """Max |theta1'|, |theta2'| of a fallen hopper whose controller's answers arrive
    ``delay_ticks`` ms late (a delay line between controller and sim)."""
    from delay_line import max_joint_rate

    from hopper_sim.model.state import State
    ctl = HopperController(ControllerParams(), ModelParams(), A)
    worst = max_joint_rate(State(y0=0.5, theta1=0.3, theta2=1.3, w=1.0, dx0=1.0,
                                 dtheta1=2.0, dtheta2=-1.0, chi=0.05),
                           ctl.update, delay_ticks, seconds)
    assert ctl.phase == SAFE and ctl.t_fall is not None
    return worst


def test_safe_output_after_a_fall_stays_passive_when_its_answers_are_late():
    """No answer of a fallen controller can pump energy in, however late it lands.

    A hip damper on states 30-40 ms old does (the output before: the joint rates
    grew to 36 and 56 rad/s, against 2-3 rad/s on time), and a loaded machine's
    round trip reached 20 ms.  The tolerance: the fastest joint rate 40 ms late
    within 10 % of that on time (the damper's was 15x it here: 64 against 4.3 rad/s).
    """
    on_time, late = _fallen_joint_rates(0), _fallen_joint_rates(40)
    assert late <= 1.1 * on_time + 0.1, (on_time, late)


def test_safe_output_is_finite_on_garbage():
    ctl, s = _running_controller()
    s.theta2, s.dtheta1 = float("nan"), float("inf")
    tau, chi = ctl.update(s)
    assert ctl.phase == SAFE and tau == 0.0 and chi == A.chi_min


def test_parameter_changes_at_runtime_are_validated():
    ctl = HopperController()
    ctl.set(K1=0.3, speed=1.0)
    assert ctl.p.K1 == 0.3 and ctl.p.speed == 1.0
    for field, bad in [("K1", -0.1), ("method", 4), ("k3_rate", "wrong"), ("dx_max", 0.0),
                       ("height", 99.0)]:
        with pytest.raises(ParameterError, match=field):
            ctl.set(**{field: bad})
    with pytest.raises((ParameterError, TypeError), match="no_such"):
        ctl.set(no_such=1.0)
    assert ctl.p.K1 == 0.3                          # a refused change leaves the old value


def test_controller_works_from_a_hand_built_sample_only():
    # no simulator object anywhere: the controller module knows nothing of it
    assert not any(getattr(v, "__name__", "") in ("Simulator", "hopper_sim.physics.sim",
                                                  "hopper_sim.physics.integrator")
                   for v in vars(controller_module).values())
    ctl = HopperController()
    tau, chi = ctl.update(Sensed(t=0.0, w=1.02, chi=A.chi_min, y2=2.0, dy2=0.1))
    assert math.isfinite(tau) and A.chi_min <= chi <= A.chi_max
    tau, chi = ctl.update(Sensed(t=0.001, w=1.0, chi=A.chi_min, y2=1.4, dy2=-1.0,
                                 contact=True))
    assert ctl.phase == STANCE_DOWN and math.isfinite(tau)


@pytest.mark.parametrize("method, gains, expected", [
    (2, {}, 0.0),                                   # methods 1, 2: fixed, as printed
    (2, {"theta2_d_adapt": 0.3}, 0.03),             # fig10.yaml
    (1, {"theta2_d_adapt": 0.5}, 0.05),
    (3, {}, 0.1),                                   # eq. (29): attitude_adapt = 1
    (3, {"attitude_adapt": 0.0}, 0.0),
])
def test_theta2_d_moves_by_the_last_hops_mean_body_angle(method, gains, expected):
    # A hop whose body angle is -0.1 rad throughout: at its LIFT-OFF theta2_d moves
    # by -gain x (-0.1), and the K2 term of (18) then uses the new theta2_d.
    ctl = HopperController(ControllerParams(method=method, **gains))
    s = Sensed(t=0.0, w=0.9, chi=A.chi_min, theta1=-0.1, theta2=-0.1, y2=1.3, dy2=-0.5,
               contact=True)
    for i in range(100):
        s.t = i * 1e-3
        ctl.update(s)
    assert ctl.phase == STANCE_DOWN
    s.t, s.contact, s.dy2 = 0.1, False, 1.0
    ctl.update(s)
    assert ctl.last_event == "liftoff"
    assert ctl.theta2_d == pytest.approx(expected, abs=1e-12)
    if method != 3:
        assert ctl._x_err(s, 0.0, 0.0) == pytest.approx(
            ctl.p.K2 * (s.theta2 - expected) + ctl.p.K3 * ctl.kin.system_rotation_rate(s))


def test_fixed_theta2_d_is_the_parameter_again_after_method_3():
    # method 3 adapts theta2_d; back in method 2 without theta2_d_adapt, eq. (18)
    # uses the parameter again, not the value method 3 left behind
    ctl = HopperController(ControllerParams(method=3, theta2_d=0.01))
    ctl.theta2_d = 0.2                       # as adapted over some hops
    ctl.set(method=3, K1=0.3)                # a gain change keeps the adapted value
    assert ctl.theta2_d == 0.2
    ctl.set(method=2)
    assert ctl.theta2_d == 0.01
    ctl.set(theta2_d_adapt=0.3)              # adapting again starts from the parameter
    assert ctl.theta2_d == 0.01
    ctl.set_params(ControllerParams(method=2, theta2_d=-0.02))
    assert ctl.theta2_d == -0.02
