"""The pure safety core: validation, burst logging, watchdog, e-stop, safe output."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hopper_control.safety import (
    CLAMPED,
    OK,
    REJECTED,
    EStop,
    FaultLog,
    SafetyParams,
    SetpointLimits,
    Watchdog,
    safe_command,
    validate_setpoint,
)
from hopper_control.sensing import Sensed
from hopper_sim.model.params import ParameterError

LIM = SetpointLimits()
SAFE = SafetyParams()


@pytest.mark.parametrize("kind,value,action,expect", [
    ("speed", 0.75, OK, 0.75),
    ("speed", 3.0, CLAMPED, 2.5),
    ("speed", -3.0, CLAMPED, -2.5),
    ("speed", 1e6, REJECTED, None),          # beyond 100x the limit: a slip, not a wish
    ("speed", math.nan, REJECTED, None),
    ("speed", math.inf, REJECTED, None),
    ("height", -0.2, CLAMPED, 0.0),
    ("height", 5.0, CLAMPED, 1.0),
    ("height", 0.4, OK, 0.4),
    ("position", 2000.0, REJECTED, None),
    ("position", -3.0, OK, -3.0),
    ("speed", "fast", REJECTED, None),
    ("speed", True, REJECTED, None),
])
def test_setpoint_verdicts(kind, value, action, expect):
    v = validate_setpoint(kind, value, LIM)
    assert v.action == action
    assert v.value == expect
    assert (v.reason != "") == (action != OK)


def test_wrong_frame_is_rejected():
    v = validate_setpoint("speed", 0.5, LIM, frame_id="map", expected_frame="base_link")
    assert v.action == REJECTED and "frame_id" in v.reason
    assert validate_setpoint("speed", 0.5, LIM, frame_id="", expected_frame="base_link").action == OK


@settings(max_examples=2000, deadline=None)
@given(kind=st.sampled_from(["speed", "height", "position"]),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(),
                       st.text(max_size=3), st.none(), st.booleans()))
def test_fuzzed_setpoints_never_pass_a_bad_value(kind, value):
    v = validate_setpoint(kind, value, LIM)
    if v.value is not None:
        assert math.isfinite(v.value)
        lo, hi = {"speed": (-2.5, 2.5), "height": (0.0, 1.0), "position": (-1000, 1000)}[kind]
        assert lo <= v.value <= hi
    else:
        assert v.action == REJECTED


def test_limits_are_validated_parameters():
    with pytest.raises(ParameterError, match="limits.speed_max"):
        SetpointLimits(speed_max=-1.0)


def test_fault_log_logs_once_per_burst_and_counts_all():
    log = FaultLog(quiet=1.0)
    lines = [log.record("nan speed", t * 0.01) for t in range(100)]   # 1 s of 100 Hz junk
    assert sum(x is not None for x in lines) == 1
    assert log.total == 100 and log.counts["nan speed"] == 100
    again = log.record("nan speed", 5.0)                               # a new burst
    assert again is not None and "99 more" in again


def test_watchdog_trips_after_timeout_and_recovers_when_fed():
    wd = Watchdog(0.005)
    assert not wd.check(0.0)          # never fed: no verdict yet
    wd.feed(1.000)
    assert not wd.check(1.004)
    assert wd.check(1.006)
    assert wd.check(1.007)            # stays tripped
    assert wd.trips == 1 and wd.since == 1.006 and wd.deadline() is None
    assert wd.feed(1.010)             # ends the trip
    assert not wd.check(1.011) and wd.deadline() == pytest.approx(1.015)
    assert not wd.feed(1.012)
    wd.timeout = 0.0                  # off: never trips
    assert not wd.check(100.0) and wd.deadline() is None
    with pytest.raises(ValueError):
        Watchdog(-1.0)


def test_estop_latches_until_reset():
    e = EStop()
    for _i in range(50):
        e.command(True)
        e.command(False)
        assert e.active                # a False does not release it
        e.reset()
        assert not e.active
    assert e.triggers == 50


def test_safe_command_rights_the_body_and_stops_thrust():
    stance = Sensed(theta1=0.1, theta2=0.2, dtheta2=0.0, contact=True)
    tau, chi = safe_command(stance, SAFE, 0.02, 1e5)
    assert chi == 0.02                   # +tau acts on the body: tau < 0 pitches it back
    assert tau == pytest.approx(-SAFE.Kp_safe * 0.2) and tau < 0.0
    flight = Sensed(theta1=0.3, theta2=0.1, contact=False)
    tau, _ = safe_command(flight, SAFE, 0.02, 1e5)
    assert tau == pytest.approx(SAFE.Kp_safe_flight * 0.2) and tau > 0.0   # leg back in line


def test_safe_command_clamps_to_the_hip_motor_and_ignores_nonfinite() -> None:
    """A body falling fast asks the upright servo for kN m: the motor gives tau_max."""
    falling = Sensed(theta2=1.0, dtheta2=-30.0, contact=True)
    tau, chi = safe_command(falling, SAFE, 0.02, 2000.0)
    assert -(SAFE.Kp_safe * 1.0 + SAFE.Kv_safe * -30.0) > 2000.0   # the servo alone exceeds it
    assert tau == 2000.0 and chi == 0.02
    tau, _ = safe_command(Sensed(theta2=math.nan, contact=True), SAFE, 0.02, 2000.0)
    assert tau == 0.0


def test_watchdog_silence_is_the_gap_it_tripped_on():
    from hopper_control.safety import Watchdog
    wd = Watchdog(0.010)
    assert wd.silence is None
    wd.feed(1.000)
    assert not wd.check(1.008) and wd.silence is None
    assert wd.check(1.0135)                      # noticed 3.5 ms after the timeout
    assert abs(wd.silence - 0.0135) < 1e-12
    assert wd.check(1.050) and abs(wd.silence - 0.0135) < 1e-12   # the trip's, not now's
    wd.feed(1.051)
    assert wd.silence is None


def test_safe_command_servos_angles_modulo_a_turn():
    """A leg gone round the body (or a body round the ground) is one turn from where it
    was, not a reason to unwind: the safe servo sees the same angle modulo 2 pi."""
    for contact in (0, 1):
        a = Sensed(theta1=0.3, theta2=0.1, dtheta1=0.0, dtheta2=0.0, contact=contact)
        b = Sensed(theta1=0.3 + 4 * math.pi, theta2=0.1 + 2 * math.pi, dtheta1=0.0,
                   dtheta2=0.0, contact=contact)
        ta, tb = safe_command(a, SAFE, 0.02, 2000.0)[0], safe_command(b, SAFE, 0.02, 2000.0)[0]
        assert abs(ta - tb) < 1e-9 and 0.0 < abs(ta) < 2000.0


def test_safe_command_of_a_fallen_hopper_is_the_passive_hip() -> None:
    """Past upright_max (a fall) the hip gives no torque, in stance and flight, as the
    controller's own output after a fall; an infinity gives none instead of raising."""
    for th1, th2 in ((0.1, 1.4), (1.5, 0.1), (-0.2, -2.0)):
        for contact in (0, 1):
            fallen = Sensed(theta1=th1, theta2=th2, dtheta1=3.0, dtheta2=-30.0, contact=contact)
            assert safe_command(fallen, SAFE, 0.02, 2000.0) == (0.0, 0.02)
    upright = Sensed(theta1=0.1, theta2=1.1, dtheta2=0.0, contact=True)
    assert safe_command(upright, SAFE, 0.02, 1e5)[0] == pytest.approx(-SAFE.Kp_safe * 1.1)
    assert safe_command(Sensed(theta1=math.inf, contact=True), SAFE, 0.02, 2000.0) == (0.0, 0.02)


def test_estop_output_latches_a_fall_until_reset() -> None:
    """Once an e-stopped hopper has fallen, an upright-looking state (a tumble through
    one) does not bring the stance servo back: passive until reset()."""
    e = EStop()
    e.command(True)
    upright = Sensed(theta1=0.1, theta2=0.3, contact=True)
    servo = safe_command(upright, SAFE, 0.02, 2000.0)
    assert servo[0] != 0.0 and e.output(upright, SAFE, 0.02, 2000.0) == servo
    e.output(Sensed(theta1=0.2, theta2=1.5, contact=True), SAFE, 0.02, 2000.0)
    assert e.fallen and e.output(upright, SAFE, 0.02, 2000.0) == (0.0, 0.02)
    e.reset()
    e.command(True)
    assert not e.fallen and e.output(upright, SAFE, 0.02, 2000.0) == servo


START = {  # an e-stop in flight with the leg swinging, in stance, and after a fall
    "flight": dict(y0=0.3, theta1=0.2, theta2=0.05, w=1.0, dx0=1.0, dy0=1.0, dtheta1=1.0,
                   chi=0.05),
    "stance": dict(y0=0.0, theta1=0.05, theta2=0.1, w=0.95, dx0=0.3, chi=0.05),
    "fallen": dict(y0=0.5, theta1=0.3, theta2=1.3, w=1.0, dx0=1.0, dtheta1=2.0, dtheta2=-1.0,
                   chi=0.05)}


def _estop_joint_rates(start: str, delay_ticks: int, safety: SafetyParams = SAFE,
                       latched: bool = True, seconds: float = 6.0) -> float:
    """Max |theta1'|, |theta2'| of a hopper e-stopped at ``START[start]`` whose e-stop
    answers arrive ``delay_ticks`` ms late (a delay line before the sim); ``latched``
    False: the stateless safe_command instead of EStop.output."""
    from delay_line import max_joint_rate

    from hopper_sim.model.params import ActuatorParams
    from hopper_sim.model.state import State
    a = ActuatorParams()
    e = EStop()
    e.command(True)
    answer = e.output if latched else safe_command
    return max_joint_rate(State(**START[start]),
                          lambda s: answer(s, safety, a.chi_min, a.tau_max),
                          delay_ticks, seconds)


@pytest.mark.parametrize("start", sorted(START))
def test_estop_answers_20ms_late_pump_no_energy_in(start) -> None:
    """The e-stop's answers come from the controller, a round trip late (20 ms seen on
    a loaded machine).  With them 20 ms late the joint rates stay within 1.5x of those
    on time (measured: 1.0-1.35x).  The alternatives fail it: the flight hold at the
    stance gains (1800, 200) spun the leg to 38 rad/s against 6 on time (flight; stance: 34
    against 6), and the fall not latched, to 39 against 10 (fallen)."""
    on_time, late = _estop_joint_rates(start, 0), _estop_joint_rates(start, 20)
    assert late <= 1.5 * on_time, (on_time, late)
