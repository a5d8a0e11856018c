"""Physical facts the simulator must reproduce, each with a stated tolerance.

Every tolerance below carries a comment saying where it comes from: integrator
truncation error (measured, with the convergence order checked so the margin is
not luck), or a neglected effect whose size is estimated in the comment.

Figures quoted in comments were measured with the defaults of Appendix II
(K_G/K_L = 10) and 1 kHz ticks; a test that sets integrator.substeps was
calibrated with the classical RK4 (before rk6 became the default; rk6 at the same
steps is far more accurate, see the convergence tests) unless it says otherwise.
"""
from __future__ import annotations

import math
import platform

import numpy as np
import pytest

from hopper_sim.model import energy as en
from hopper_sim.model import kinematics as kin
from hopper_sim.model.params import (
    ActuatorParams,
    IntegratorParams,
    ModelParams,
    ParameterError,
    SimParams,
)
from hopper_sim.model.state import State
from hopper_sim.physics.sim import COL as SIM_COL
from hopper_sim.physics.sim import RECORD_COLUMNS, SimulationDiverged, Simulator

COL = {c.name: int(c) for c in SIM_COL}
Q_NAMES = ("x0", "y0", "theta1", "theta2", "w", "dx0", "dy0", "dtheta1", "dtheta2", "dw")


# --- helpers -----------------------------------------------------------------------
def make_sim(overrides: dict | None = None) -> Simulator:
    return Simulator(SimParams().with_overrides(overrides or {}))


def state_row(state: State, m: ModelParams) -> np.ndarray:
    """A RECORD_COLUMNS row for a State (to prepend the initial sample to a record)."""
    row = np.zeros(len(RECORD_COLUMNS))
    row[COL["t"]] = state.t
    for name in Q_NAMES:
        row[COL[name]] = getattr(state, name)
    row[COL["x2"]], row[COL["y2"]] = state.body_cg(m)
    row[COL["dx2"]], row[COL["dy2"]] = state.body_velocity(m)
    row[COL["chi"]] = state.chi
    row[COL["dchi"]] = state.dchi
    return row


def cg_motion(rec: np.ndarray, m: ModelParams):
    """System CG position, linear momentum and angular momentum about the CG, per row.

    Angles are clockwise-positive (lean towards +x), so a body's spin about +z
    is -theta'.
    """
    th1 = rec[:, COL["theta1"]]
    x1, y1 = kin.leg_cg(rec[:, COL["x0"]], rec[:, COL["y0"]], th1, m)
    vx1, vy1 = kin.leg_cg_velocity(rec[:, COL["dx0"]], rec[:, COL["dy0"]], th1,
                                   rec[:, COL["dtheta1"]], m)
    x2, y2 = rec[:, COL["x2"]], rec[:, COL["y2"]]
    vx2, vy2 = rec[:, COL["dx2"]], rec[:, COL["dy2"]]
    xc, yc = kin.system_cg(x1, y1, x2, y2, m)
    px = m.M1 * vx1 + m.M2 * vx2
    py = m.M1 * vy1 + m.M2 * vy2
    lz = (m.M1 * ((x1 - xc) * vy1 - (y1 - yc) * vx1) + m.M2 * ((x2 - xc) * vy2 - (y2 - yc) * vx2)
          - m.I1 * rec[:, COL["dtheta1"]] - m.I2 * rec[:, COL["dtheta2"]])
    return xc, yc, px, py, lz


def cg_energy(row: np.ndarray, m: ModelParams) -> float:
    """Energy of the CG motion (translation + gravity) of one sample [J].

    In flight this is exactly conserved (gravity is uniform, all other forces are
    internal); it is the energy available for the hop, eq. (13)'s E_FLIGHT.
    """
    xc, yc, px, py, _ = cg_motion(row[None, :], m)
    mt = m.M1 + m.M2
    return float(0.5 * (px[0] ** 2 + py[0] ** 2) / mt + mt * m.g * yc[0])


def cg_apex(row: np.ndarray, m: ModelParams) -> float:
    """Apex height of the system CG implied by one flight sample [m] (exact parabola)."""
    _, yc, _, py, _ = cg_motion(row[None, :], m)
    vy = py[0] / (m.M1 + m.M2)
    return float(yc[0] + vy * vy / (2.0 * m.g))


def slow_mode(m: ModelParams):
    """Body on the leg spring in series with the ground spring, foot mass in between.

    Returns (omega_slow, omega_fast, eta): the two natural frequencies of the
    linear two-mass stance model (M1 on K_G, K_L up to M2) and eta, the share of
    the foot's kinetic energy 1/2 M1 v^2 that a common touchdown velocity v puts
    into the fast (foot-on-ground) mode.  eta -> 1 for K_G >> K_L.
    """
    K = np.array([[m.K_G + m.K_L, -m.K_L], [-m.K_L, m.K_L]])
    Mm = np.diag([m.M1, m.M2])
    lam, vec = np.linalg.eig(np.linalg.solve(Mm, K))
    order = np.argsort(lam.real)
    lam = lam.real[order]
    phi = vec[:, order[1]].real
    b = phi @ Mm @ np.ones(2) / (phi @ Mm @ phi)      # modal amplitude of v = (1, 1)
    eta = 0.5 * b * b * (phi @ Mm @ phi) / (0.5 * m.M1)
    return math.sqrt(lam[0]), math.sqrt(lam[1]), float(eta)


def run_until(sim: Simulator, kind: str, t_max: float, chi: float):
    """Step until an event of ``kind``; returns (state and energy before that tick, event time)."""
    while sim.t < t_max:
        before, e_before = sim.state, sim.energy()
        for ev in sim.step(0.0, chi):
            if ev.kind == kind:
                return before, e_before, ev.t
    raise AssertionError(f"no {kind} before t = {t_max}")


def conserved_energy_error(state_fn, substeps: int, t_end: float = 10.0,
                           integrator: dict | None = None):
    """Max |E(t) + ground_reset_loss(t) - E(0)| / E(0) with all damping off, tau = 0."""
    sim = make_sim({"model.B_L2": 0.0, "model.B_G": 0.0, "integrator.substeps": substeps,
                    **(integrator or {})})
    sim.reset(state_fn(sim))
    chi = sim.state.chi
    e0 = sim.energy()
    worst = 0.0
    counts: dict[str, int] = {}
    for _ in range(int(round(t_end / sim.dt))):
        n = sim.step_fast(0.0, chi)
        for ev in sim.last_events(n):
            counts[ev.kind] = counts.get(ev.kind, 0) + 1
        worst = max(worst, abs(sim.energy() + sim.ground_reset_loss() - e0))
    return worst / abs(e0), counts


def vertical_drop(sim: Simulator) -> State:
    return sim.standing_state(drop=0.3)


def angled_drop(sim: Simulator) -> State:
    # Without attitude control this falls over within ~2 s and tumbles (the body
    # passes through the floor: the model has foot contact only) -- a stringent
    # test of the conservative structure, with large angles and rates.
    return sim.standing_state(drop=0.3).replace(theta1=0.02, dtheta2=0.1, dx0=0.1)


# --- energy conservation ----------------------------------------------------------
# Tolerance 1e-6 relative over 10 s (the requirement).  Measured: vertical
# 9.7e-9 at 4 substeps; angled 3.0e-6 at 4, 8.6e-8 at 8, 3.0e-9 at 16 substeps.
@pytest.mark.parametrize("name, state_fn, substeps", [("vertical", vertical_drop, 4),
                                                        ("angled", angled_drop, 8)])
def test_energy_conserved_without_damping(name, state_fn, substeps):
    err, counts = conserved_energy_error(state_fn, substeps)
    # the run must actually exercise the hybrid events, not just fly
    assert counts.get("touchdown", 0) >= 10 and counts.get("lift-off", 0) >= 10, counts
    assert counts.get("spring->stop", 0) >= 10, counts
    assert err <= 1e-6, f"{name}: relative energy drift {err:.3g}"


#: one step length on spring and stop alike, so that halving substeps halves every step
UNIFORM = {"integrator.stop_refine": 1}


@pytest.mark.parametrize("state_fn, substeps", [(vertical_drop, (2, 4, 8)),
                                                (angled_drop, (4, 8, 16))])
def test_energy_error_converges_at_rk4_order(state_fn, substeps):
    """Halving the step divides the drift by >= 2^3.5: the error is RK4 truncation.

    A non-conservative term in the equations (or a lossy event reset) would leave
    a step-independent floor and the ratio would collapse towards 1.  Measured
    ratios are ~31-35 (order ~5: for oscillators RK4's energy error per unit time
    is O(h^5)); 2^3.5 = 11.3 allows for the plain 4th order and some scatter.
    """
    errs = [conserved_energy_error(state_fn, n, integrator={**UNIFORM,
                                                            "integrator.method": "rk4"})[0]
            for n in substeps]
    for coarse, fine in zip(errs, errs[1:]):
        assert coarse / fine > 2.0 ** 3.5, errs


@pytest.mark.parametrize("state_fn, substeps", [(vertical_drop, (1, 2, 4)),
                                                (angled_drop, (1, 2, 4, 8))])
def test_energy_error_converges_at_rk6_order(state_fn, substeps):
    """rk6 (the default method): halving the step divides the drift by >= 2^5.5.

    Measured ratios 121-129 (order ~7 for the energy of oscillators, as RK4's 5);
    2^5.5 = 45 allows for the plain 6th order and scatter.  The finest steps stop
    above the rounding floor (~6e-14 of the energy, reached at 8 substeps of the
    vertical drop), which would make a ratio of ~1 and say nothing of the order.
    A wrong coefficient in the tableau would lower the order and fail this.
    """
    errs = [conserved_energy_error(state_fn, n, integrator={**UNIFORM,
                                                            "integrator.method": "rk6"})[0]
            for n in substeps]
    for coarse, fine in zip(errs, errs[1:]):
        assert coarse / fine > 2.0 ** 5.5, errs


def _stop_drop(over: dict, ticks: int = 250):
    """A drop with the leg ringing on its stop through the flight, then landing."""
    sim = make_sim({"integrator.stop_refine": 1, **over})
    sim.reset(sim.standing_state(drop=0.3).replace(w=1.0 + 0.02 + 1e-3))   # 1 mm on the stop
    out, kinds = [], set()
    for _ in range(ticks):
        kinds.update(ev.kind for ev in sim.step(0.0, None))
        out.append((sim.state.y0, sim.state.w, sim.state.dw))
    return np.array(out), kinds


def test_stop_refine_shortens_the_steps_where_the_error_is_made():
    """stop_refine 2 does what halving every step does, for the steps on the stop only.

    Against 16 uniform steps per tick, the ringing drop's error (measured: 1.2e-8 m
    at 1 step per tick, 2.19e-10 with stop_refine 2 or with 2 steps per tick alike)
    falls by >= 2^5 (order 6, scatter allowed), and refining the stop alone gets
    within 10 % of halving every step: the error is made on the stop.
    """
    ref, kinds = _stop_drop({"integrator.substeps": 16})
    assert {"spring->stop", "stop->spring", "touchdown"} <= kinds
    err = {k: np.abs(_stop_drop(o)[0] - ref).max() for k, o in (
        ("one", {}), ("refined", {"integrator.stop_refine": 2}),
        ("halved", {"integrator.substeps": 2}))}
    assert err["one"] / err["refined"] > 2.0 ** 5, err
    assert abs(err["refined"] - err["halved"]) <= 0.1 * err["halved"], err


def test_stop_refine_changes_nothing_on_the_spring():
    """Standing on the leg spring (never on the stop): stop_refine 1 and 4, bit for bit."""
    def stand(refine):
        sim = make_sim({"integrator.stop_refine": refine})
        st = sim.standing_state(drop=0.0)
        sim.reset(st.replace(w=st.w - 5e-3))          # 5 mm into the spring
        rows = []
        for _ in range(500):
            assert all(ev.kind == "touchdown" for ev in sim.step(0.0, None))
            rows.append(sim.record_row().copy())
        return np.array(rows)
    assert np.array_equal(stand(1), stand(4))



# --- flight invariants --------------------------------------------------------------
def flight_record(tau: float = 5.0, t_end: float = 1.0):
    # 4 substeps: the tolerances below are set from the truncation error at 4
    sim = make_sim({"integrator.substeps": 4})
    m = sim.params.model
    start = State(x0=0.3, y0=20.0, theta1=0.3, theta2=-0.2, w=1.0, dx0=1.0, dy0=2.0,
                  dtheta1=1.5, dtheta2=-0.7, dw=0.5, chi=0.05)
    sim.reset(start)
    n = int(round(t_end / sim.dt))
    rec = sim.run_open_loop(np.full(n, tau), np.full(n, start.chi))
    return np.vstack([state_row(start, m), rec]), m


def test_flight_conserves_momenta_and_cg_falls_with_g():
    """Hip torque, leg spring and stop (with its damper) are internal forces.

    Tolerances: RK4 truncation measured 7.6e-11 (p_x, relative), 1.6e-11 (L,
    relative), 6e-11 m (CG parabola) over 1 s at 4 substeps, falling 16x per
    halving of the step; 1e-9 is a >10x margin above that floor.  (None of the
    three is an exact invariant of RK4 -- they are nonlinear in the state -- so
    the margin must stay above the truncation error.)
    """
    rec, m = flight_record(tau=5.0)
    assert rec[:, COL["y0"]].min() > 1.0                      # really in flight
    assert np.ptp(rec[:, COL["theta1"]] - rec[:, COL["theta2"]]) > 0.1  # tau acts
    s = m.k0 - rec[:, COL["w"]] + rec[:, COL["chi"]]
    assert s.min() < 0.0 < s.max()                            # spring and stop both act
    xc, yc, px, py, lz = cg_motion(rec, m)
    t = rec[:, COL["t"]]
    assert np.abs(px - px[0]).max() <= 1e-9 * abs(px[0])
    assert np.abs(lz - lz[0]).max() <= 1e-9 * abs(lz[0])
    mt = m.M1 + m.M2
    assert np.abs(xc - (xc[0] + px[0] / mt * t)).max() <= 1e-9
    assert np.abs(yc - (yc[0] + py[0] / mt * t - 0.5 * m.g * t * t)).max() <= 1e-9


def test_hip_effort_times_velocity_is_the_power_the_hip_puts_in():
    """/joint_states' hip effort x hip velocity is joint power (conventions.py's sign).

    In flight with the stop undamped and the actuator held, the hip torque is the
    only thing that changes the total energy, so E(t) - E(0) must equal the work
    integrated from the messages' own hip effort and position: effort is constant
    over a tick (the row carries the torque applied over the tick that ended in it),
    so the work of tick k is exactly effort_k (hip_k - hip_{k-1}).  The torque
    alternates sign so that both signs of power occur.  Tolerance: RK4 truncation
    while the leg sits on its stiff stop, measured 2.4e-6 / 7.7e-8 / 2.4e-9 J at
    4 / 8 / 16 substeps (order ~5) of the ~2.6 J exchanged: at 8 substeps, 1e-6 J
    is a 13x margin, while the paper's sign (effort = +tau) is off by twice the work.
    """
    from hopper_sim.run import wire

    sim = make_sim({"integrator.substeps": 8, "model.B_L2": 0.0})
    start = State(x0=0.3, y0=20.0, theta1=0.3, theta2=-0.2, w=1.0, dx0=1.0, dy0=2.0,
                  dtheta1=1.5, dtheta2=-0.7, dw=0.5, chi=0.05)
    sim.reset(start)
    e0 = sim.energy()
    n = 1000
    taus = 40.0 * np.sign(np.sin(np.arange(n) * 2 * np.pi / 250.0) + 1e-9)
    hip, effort, vel, energy = [], [], [], []
    for k in range(n):
        sim.step(float(taus[k]), start.chi)
        _, js = wire.parse_joint_states(wire.state_payloads(sim.record_row())[0])
        hip.append(js[wire.JOINT_STATES.index("hip")])
        vel.append(js[wire.JOINT_STATES.index("dhip")])
        effort.append(js[wire.JOINT_STATES.index("hip_effort")])
        energy.append(sim.energy())
    assert sim.state.y0 > 1.0                                   # still in flight
    hip0 = start.theta1 - start.theta2
    hip, effort, vel = np.array(hip), np.array(effort), np.array(vel)
    work = np.cumsum(effort * np.diff(np.r_[hip0, hip]))
    de = np.array(energy) - e0
    power = effort * vel
    assert power.min() < -10.0 and power.max() > 10.0           # both signs of power
    assert np.abs(de).max() > 1.0                               # the hip does real work
    print(f"hip work {np.abs(de).max():.3f} J, energy - work {np.abs(de - work).max():.2e} J")
    assert np.abs(de - work).max() <= 1e-6, np.abs(de - work).max()


# --- bouncing in place: stance time (eq. 4) -----------------------------------------
def stance_events(overrides: dict, state_fn, t_end: float = 1.0):
    sim = make_sim({"integrator.substeps": 8, **overrides})
    sim.reset(state_fn(sim))
    rows, events = [], []
    for _ in range(int(round(t_end / sim.dt))):
        events += sim.step(0.0, sim.params.actuator.chi_min)
        rows.append(sim.record_row().copy())
    times = {}
    for ev in events:
        times.setdefault(ev.kind, []).append(ev.t)
    return sim.params.model, times, np.array(rows)


def test_stance_time_without_gravity_is_half_period_of_series_springs():
    """g = 0, foot and body arriving at 2 m/s: the setting of eq. (4).

    Eq. (4) gives pi sqrt(M2/K_L) = 0.3142 s for a rigid ground.  With K_G = 10
    K_L the body rides on the leg spring in series with the ground spring (and the
    foot mass between): the slow eigenfrequency of that two-mass system gives
    pi/omega_slow = 0.3296 s (4.9% longer; the series springs alone give
    0.3295 s).  Measured: leg spring compressed for 0.3289 s (-0.2%), foot on
    the ground for 0.3314 s.
    Tolerances: 0.5% on the compressed time (the ground damper couples the two
    modes, ~0.2%); lift-off follows the spring->stop event within 5 ms (the stop
    must first pull the foot out of the ground, ~1 mm at up to ~2 m/s).
    """
    model, times, _ = stance_events({"model.g": 0.0},
                                    lambda s: s.standing_state(0.01).replace(dy0=-2.0))
    w_slow, _, _ = slow_mode(model)
    t_td, t_ss, t_lo = times["touchdown"][0], times["spring->stop"][0], times["lift-off"][0]
    predicted = math.pi / w_slow
    assert abs((t_ss - t_td) / predicted - 1.0) < 0.005
    assert 0.0 < t_lo - t_ss < 0.005
    eq4 = en.stance_time(model)
    assert 1.04 < (t_lo - t_td) / eq4 < 1.07    # the ground compliance, not an error


def test_stance_time_with_gravity_and_no_drift():
    """Drop from 0.3 m, upright, chi fixed: the first stance.

    Gravity shifts the oscillation centre down by delta = M2 g / K_eff (K_eff the
    series stiffness), so the leg stays compressed for more than half a period:
    T = (pi + 2 asin(delta / A)) / omega_slow with A = sqrt(delta^2 + (v/omega)^2)
    and v = sqrt(2 g 0.3).  Predicted 0.4138 s, measured 0.4134 s (-0.1%); the
    foot leaves the ground 2.8 ms later (0.4165 s), 33% longer than eq. (4)'s
    0.3142 s, which ignores gravity (exact only for v/omega >> delta).
    Tolerances as in the g = 0 test.  Horizontal coordinates and angles must stay
    exactly zero (sin 0 = 0 makes every horizontal term vanish); 1e-12 allows
    for nothing but rounding.
    """
    model, times, rec = stance_events({}, lambda s: s.standing_state(0.3))
    w_slow, _, _ = slow_mode(model)
    k_eff = model.K_L * model.K_G / (model.K_L + model.K_G)
    delta = model.M2 * model.g / k_eff
    v = math.sqrt(2.0 * model.g * 0.3)
    amp = math.hypot(delta, v / w_slow)
    predicted = (math.pi + 2.0 * math.asin(delta / amp)) / w_slow
    t_td, t_ss, t_lo = times["touchdown"][0], times["spring->stop"][0], times["lift-off"][0]
    assert abs((t_ss - t_td) / predicted - 1.0) < 0.005
    assert 0.0 < t_lo - t_ss < 0.005
    for name in ("x0", "x2", "dx0", "dx2", "theta1", "theta2", "dtheta1", "dtheta2"):
        assert np.abs(rec[:, COL[name]]).max() <= 1e-12, name


# --- losses at touchdown and lift-off (eqs. 8-10) -------------------------------------
def touchdown_loss(overrides: dict, window: float):
    """Energy dissipated by the touchdown impact, and eq. (8) for it.

    B_L2 = 0, so the ground damper is the only dissipation, and in the drop before
    touchdown nothing moves relative to anything (the flight energy is exact).
    The ground damper also acts on the slow stance motion: quasi-statically the
    foot sinks at K_L/(K_L+K_G) of the body's speed, dissipating
    B_G (K_L/(K_L+K_G))^2 int y2'^2 dt.  That part is subtracted; what remains is
    the impact: the foot's fast oscillation on the ground, damped out within the
    window.
    """
    sim = make_sim({"model.B_L2": 0.0, "integrator.substeps": 16, **overrides})
    m = sim.params.model
    sim.reset(sim.standing_state(0.3))
    chi = sim.params.actuator.chi_min
    before, e_before, t_td = run_until(sim, "touchdown", 1.0, chi)
    dy1 = before.dy0 - m.g * (t_td - before.t)       # free fall to the event time
    t, dy2 = [t_td], [before.body_velocity(m)[1] - m.g * (t_td - before.t)]
    while sim.t < t_td + window:
        events = sim.step(0.0, chi)
        assert not any(ev.kind == "lift-off" for ev in events), "foot bounced"
        t.append(sim.t)
        dy2.append(sim.record_row()[COL["dy2"]])
    slow = m.B_G * (m.K_L / (m.K_L + m.K_G)) ** 2 * np.trapezoid(np.square(dy2), t)
    return e_before - sim.energy() - slow, en.touchdown_loss(dy1, m), m


def test_touchdown_loss_matches_eq8_on_stiff_ground():
    """K_G = 1e6 >> K_L (the paper's assumption), foot critically damped (no bounce).

    Measured loss / eq. (8) = 0.998.  Tolerance 5% (the issue's): the remaining
    terms are the foot's share of the slow mode (eta = 0.998) and integration
    error (< 1e-6).
    """
    loss, eq8, _ = touchdown_loss({"model.K_G": 1e6, "model.B_G": 2000.0}, window=0.05)
    assert abs(loss / eq8 - 1.0) < 0.05, loss / eq8


def test_touchdown_loss_paper_ground_matches_two_mass_model():
    """Paper's ground, K_G = 10 K_L: the foot is not stopped dead.

    A common touchdown velocity v of foot and body decomposes into the two stance
    modes; only the fast (foot-on-ground) mode is damped out at impact, and it
    holds eta = 0.824 of 1/2 M1 v^2.  The rest stays in the slow mode (the foot
    keeps sinking with the compressing leg, and its energy comes back at
    lift-off).  Measured impact loss / (eta * eq. 8) = 0.998 with a 150 ms
    window (the fast mode decays as exp(-2 zeta omega t) = exp(-11) by then).
    Tolerance 5%; the neglected mode coupling by the damper is ~1%.
    """
    loss, eq8, m = touchdown_loss({}, window=0.15)
    _, _, eta = slow_mode(m)
    assert 0.80 < eta < 0.85
    assert abs(loss / (eta * eq8) - 1.0) < 0.05, loss / (eta * eq8)


@pytest.mark.xfail(strict=True, reason=(
    "eq. (8) assumes K_G >> K_L; with Appendix II's K_G = 10 K_L only eta = 82% of the "
    "foot's kinetic energy is lost at impact (see the two-mass test), measured 0.82 x eq. 8"))
def test_touchdown_loss_matches_eq8_on_paper_ground():
    loss, eq8, _ = touchdown_loss({}, window=0.15)
    assert abs(loss / eq8 - 1.0) < 0.05, loss / eq8


def liftoff_loss_isolated(overrides: dict):
    """The lift-off collision of eq. (10) alone: foot at rest, body rising at 2.4 m/s.

    The start is the instant the leg spring reaches its rest length in stance: foot
    at rest in static equilibrium on the ground (y0 = -M1 g / K_G), body moving up.
    The stop then yanks the leg up.  The loss is the energy no longer available to
    the CG motion: E(start) - E_cg(flight).
    """
    sim = make_sim(overrides)
    m = sim.params.model
    chi = sim.params.actuator.chi_min
    v2 = 2.4
    sim.reset(State(y0=-m.M1 * m.g / m.K_G, w=m.k0 + chi - 1e-12, chi=chi, dw=v2))
    e0 = sim.energy()
    e_apex = None
    while e_apex is None:                      # flight to the body's apex (~0.22 s)
        sim.step(0.0, chi)
        if sim.record_row()[COL["dy2"]] < 0.0:
            e_apex = sim.energy()
    assert not sim.contact
    return e0 - cg_energy(sim.record_row(), m), e0 - e_apex, en.liftoff_loss(v2, m)


def test_liftoff_loss_matches_eq10_isolated_collision():
    """Eq. (10) with the leg at rest at lift-off, paper's K_G, ground damper off.

    With B_G = 0 the ground is conservative, so the only loss is the body-leg
    collision through the stop.  Measured: energy lost to the hop = 0.990 x eq.
    (10) (the ground spring still pushes the foot during the 2 ms pull-out);
    energy actually dissipated by the stop damper by the apex = 0.971 x eq. (10)
    (the rest still rings in the leg spring, undamped off the stop).
    Tolerance 5% (the issue's).
    """
    lost, dissipated, eq10 = liftoff_loss_isolated({"model.B_G": 0.0})
    assert abs(lost / eq10 - 1.0) < 0.05, lost / eq10
    assert abs(dissipated / eq10 - 1.0) < 0.05, dissipated / eq10


def test_liftoff_loss_matches_eq10_on_stiff_ground_hop():
    """A whole hop on stiff ground (K_G = 1e6, the paper's assumption).

    y2' is taken just before the spring->stop event that starts lift-off.
    Measured loss / eq. (10) = 1.019: the critically damped ground holds the foot
    for the first 0.3 ms of the collision (its damper takes ~2%).  Tolerance 5%.
    At Appendix II's K_G the foot is still rising at K_L/(K_L+K_G) = 9% of the
    body speed (-17% on eq. 10) and the ground damper holds it for 3 ms (+13%):
    the whole-hop ratio there is 0.95 by cancellation, so it is not asserted.
    """
    sim = make_sim({"model.K_G": 1e6, "model.B_G": 2000.0, "integrator.rate_hz": 20000.0,
                    "integrator.substeps": 2})
    m = sim.params.model
    sim.reset(sim.standing_state(0.3))
    chi = sim.params.actuator.chi_min
    run_until(sim, "touchdown", 1.0, chi)
    before, e_before, _ = run_until(sim, "spring->stop", 1.5, chi)
    run_until(sim, "lift-off", 1.5, chi)
    for _ in range(200):
        sim.step(0.0, chi)
    assert not sim.contact
    loss = e_before - cg_energy(sim.record_row(), m)
    eq10 = en.liftoff_loss(before.body_velocity(m)[1], m)
    assert abs(loss / eq10 - 1.0) < 0.05, loss / eq10


# --- determinism and step-size independence -------------------------------------------
def drop_record(overrides: dict, t_end: float = 3.0) -> tuple[np.ndarray, ModelParams]:
    sim = make_sim(overrides)
    sim.reset(sim.standing_state(0.3))
    n = int(round(t_end / sim.dt))
    chi = sim.params.actuator.chi_min
    return sim.run_open_loop(np.zeros(n), np.full(n, chi)), sim.params.model


def apex_heights(rec: np.ndarray, m: ModelParams) -> list[float]:
    """CG apex of every complete flight (from a mid-flight sample; exact in flight)."""
    contact = rec[:, COL["contact"]] > 0
    edges = np.flatnonzero(np.diff(contact.astype(int)))
    out = []
    for lo, td in zip(edges[::2] if contact[0] else edges[1::2],
                      edges[1::2] if contact[0] else edges[2::2]):
        out.append(cg_apex(rec[(lo + td) // 2], m))
    return out


def test_runs_are_bit_identical():
    a, _ = drop_record({})
    b, _ = drop_record({})
    assert np.array_equal(a, b)
    # tick by tick through step() is the same code path as the batch
    sim = make_sim()
    sim.reset(sim.standing_state(0.3))
    rows = []
    for _ in range(a.shape[0]):
        sim.step(0.0, sim.params.actuator.chi_min)
        rows.append(sim.record_row().copy())
    assert np.array_equal(np.array(rows), a)


def test_apex_heights_independent_of_step():
    """Apex heights of the first hops of a drop, at four step sizes.

    Tolerance 1e-4 m (the issue's).  Measured differences are 5e-9 m (CG apex
    from the exact flight parabola, so sampling does not enter): events are
    located to 1e-12 s, so only RK4 truncation remains.
    """
    ref, m = drop_record({"integrator.substeps": 4})
    apexes = apex_heights(ref, m)
    assert len(apexes) >= 3
    for over in ({"integrator.substeps": 8}, {"integrator.rate_hz": 2000.0},
                 {"integrator.rate_hz": 2000.0, "integrator.substeps": 8}):
        rec, _ = drop_record(over)
        other = apex_heights(rec, m)
        assert len(other) == len(apexes), over
        assert np.abs(np.array(other) - apexes).max() < 1e-4, over


# --- parameter validation -------------------------------------------------------------
@pytest.mark.parametrize("build, field", [
    (lambda: ModelParams(M1=-1.0), "model.M1"),
    (lambda: ModelParams(K_L=float("nan")), "model.K_L"),
    (lambda: ModelParams(I2=float("inf")), "model.I2"),
    (lambda: ModelParams(M2="heavy"), "model.M2"),
    (lambda: ModelParams(B_G=True), "model.B_G"),
    (lambda: ActuatorParams(chi_min=0.3, chi_max=0.2), "actuator.chi_min"),
    (lambda: IntegratorParams(substeps=2.5), "integrator.substeps"),
    (lambda: SimParams().with_overrides({"model.M3": 1.0}), "model.M3"),
    (lambda: SimParams().with_overrides({"model.M1": -2.0}), "model.M1"),
    (lambda: SimParams.from_ros_params({"model.M3": 1.0}), "M3"),
    (lambda: SimParams.from_ros_params({"modle": {"M1": 1.0}}), "modle"),
])
def test_bad_parameters_raise_naming_the_field(build, field):
    with pytest.raises(ParameterError, match=field.replace(".", r"\.")):
        build()


# --- blow-up detection ----------------------------------------------------------------
def assert_finite_state(state: State) -> None:
    for name, value in state.as_dict().items():
        if isinstance(value, float):
            assert math.isfinite(value), name


def _absurd_stop_sim() -> Simulator:
    """K_L2 = 1e12 N/m with one 1 ms RK4 step: h omega ~ 1e3, far beyond RK4's stability
    limit (2.8).  The parameter checks refuse it (below); the integrator's own guard is
    tested on it by setting the value past them."""
    params = SimParams().with_overrides({"integrator.substeps": 1})
    object.__setattr__(params.model, "K_L2", 1e12)
    return Simulator(params)


def test_parameters_refuse_a_spring_too_stiff_for_the_substep():
    with pytest.raises(ParameterError, match="on the stop.*too fast for rk6"):
        SimParams().with_overrides({"model.K_L2": 1e9, "integrator.substeps": 1})
    # the same spring with small enough steps is a model
    SimParams().with_overrides({"model.K_L2": 1e9, "integrator.substeps": 64})


def test_divergence_of_absurdly_stiff_stop_is_reported():
    """The first tick on the stop explodes."""
    sim = _absurd_stop_sim()
    sim.reset(sim.standing_state(0.3).replace(w=1.0 + 0.02 + 1e-6))   # on the stop, 0.5 J
    with pytest.raises(SimulationDiverged) as info:
        for _ in range(1000):
            sim.step(0.0, None)
    assert_finite_state(info.value.last_good)
    assert_finite_state(sim.state)
    with pytest.raises(SimulationDiverged):        # never continues from a bad state
        sim.step(0.0, None)


def test_divergence_is_reported_by_the_runners_step_record():
    # the runner's one-dispatch tick (step_record) reports the same divergence, and
    # writes no row for the failed tick
    sim = _absurd_stop_sim()
    sim.reset(sim.standing_state(0.3).replace(w=1.0 + 0.02 + 1e-6))
    rec = np.full((1000, len(RECORD_COLUMNS)), -7.0)
    i = 0
    with pytest.raises(SimulationDiverged) as info:
        for i in range(1000):
            sim.step_record(0.0, sim.state.chi, rec, i)
    assert_finite_state(info.value.last_good)
    assert np.all(rec[i:] == -7.0) and np.isfinite(rec[:i]).all()


def test_step_row_is_step_fast_then_record_row_bit_for_bit():
    """The sim node's one-call tick: the same rows and events as the two calls, through
    touchdowns and lift-offs, and the same divergence."""
    a, b = make_sim(), make_sim()
    start = a.standing_state(0.3).replace(theta1=0.02, dx0=0.1)   # dropped from 0.3 m
    a.reset(start)
    b.reset(start)
    events = 0
    for k in range(1500):
        tau, chi = 5.0 * math.sin(k * 1e-2), 0.01 * (k % 300 > 150)
        n = a.step_fast(tau, chi)
        events += n
        want, got = a.record_row().copy(), b.step_row(tau, chi)
        assert got.tobytes() == want.tobytes(), k
        assert a.last_events(n) == b.last_events(n)
    assert events >= 4        # a hop or more: contact events in the comparison
    sim = _absurd_stop_sim()
    sim.reset(sim.standing_state(0.3).replace(w=1.0 + 0.02 + 1e-6))
    with pytest.raises(SimulationDiverged):
        for _ in range(1000):
            sim.step_row(0.0, sim.state.chi)


def test_divergence_of_gigantic_velocity_is_reported():
    """1 km/s is 5.5e6 J of kinetic energy, beyond integrator.max_energy (1e5 J)."""
    sim = make_sim()
    with pytest.raises(SimulationDiverged) as info:
        sim.reset(sim.standing_state(0.3).replace(dy0=-1.0e3))
        for _ in range(10):
            sim.step(0.0, None)
    assert_finite_state(info.value.last_good)
    assert_finite_state(sim.state)


# --- events ---------------------------------------------------------------------------
def hopping_run(t_end: float = 6.0, pump: bool = True, substeps: int = 4):
    """Vertical hopping from a 0.3 m drop.

    ``pump``: lengthen the actuator by 5 cm after bottom and shorten it at
    lift-off (hops grow slowly); otherwise chi stays fixed and the hops decay.
    """
    sim = make_sim({"integrator.substeps": substeps})
    a = sim.params.actuator
    sim.reset(sim.standing_state(0.3))
    chi_cmd = a.chi_min
    log = []   # (state before the tick, events of the tick)
    for _ in range(int(round(t_end / sim.dt))):
        st = sim.state
        events = sim.step(0.0, chi_cmd)
        log.append((st, events))
        if not pump:
            continue
        if any(ev.kind == "lift-off" for ev in events):
            chi_cmd = a.chi_min
        elif sim.contact and sim.state.dy0 > 0.0 and sim.record_row()[COL["dy2"]] > 0.0:
            chi_cmd = a.chi_min + 0.05   # after bottom
    return sim, log


@pytest.mark.parametrize("pump, t_end", [(False, 10.0), (True, 6.0)])
def test_one_touchdown_and_one_liftoff_per_hop(pump, t_end):
    """No chatter: touchdowns and lift-offs alternate, with real stances and flights.

    The passive run's hops decay to 50 ms flights by t = 10 s, the pumped run's
    grow; a chattering foot would show as re-contacts within a few ms.
    """
    _, log = hopping_run(t_end, pump)
    ground = [(ev.t, ev.kind) for _, events in log for ev in events
              if ev.kind in ("touchdown", "lift-off")]
    kinds = [k for _, k in ground]
    assert len(kinds) >= 10
    assert kinds[0::2] == ["touchdown"] * len(kinds[0::2])
    assert kinds[1::2] == ["lift-off"] * len(kinds[1::2])
    gaps = np.diff([t for t, _ in ground])
    assert gaps[0::2].min() > 0.3      # stances 0.39-0.42 s
    assert gaps[1::2].min() > 0.03     # flights


def test_events_located_on_their_guards():
    """At each located event time the guard is zero to 1e-9 m.

    The tick containing an event is replayed from the state one tick earlier by a
    simulator whose tick ends exactly at the event time.  Between the two the RK4
    steps differ, so the check also sees the truncation error of both runs; at
    16 substeps that is ~1e-11 m (measured worst: lift-off 9e-12 m, stop->spring
    2e-11 m; at the default 4 substeps the two trajectories already differ by
    1e-9 m after 3 ms on the stiff stop).  Location itself is to event_tol =
    1e-12 s, i.e. ~1e-12 m at a few m/s.  Bound 1e-9 m (the issue's).
    """
    sim, log = hopping_run(3.0, substeps=16)
    p = sim.params
    checked = 0
    for k in range(1, len(log)):
        for ev in log[k][1]:
            start = log[k - 1][0]
            if start.dchi != 0.0 or ev.t - start.t < 1.0e-5:
                continue                 # replay needs the actuator at rest
            replay = Simulator(p.with_overrides({"integrator.rate_hz": 1.0 / (ev.t - start.t),
                                                 "integrator.substeps": 16}))
            replay.reset(start)
            replay.step(0.0, start.chi)
            st = replay.state
            assert abs(st.t - ev.t) < 1e-12
            if ev.kind in ("touchdown", "lift-off"):
                assert abs(st.y0) < 1e-9, (ev, st.y0)
            else:
                assert abs(p.model.k0 - st.w + st.chi) < 1e-9, (ev, st.w)
            checked += 1
    assert checked >= 10


# --- actuator (eq. 2) -----------------------------------------------------------------
def actuator_record(commands: list[tuple[int, float]], n: int, chi0: float | None = None):
    """chi, chi' per tick in free flight (g = 0) under a list of (tick, target)."""
    sim = make_sim({"model.g": 0.0})
    a = sim.params.actuator
    chi0 = a.chi_min if chi0 is None else chi0
    sim.reset(State(y0=5.0, w=sim.params.model.k0 + chi0, chi=chi0))
    cmd = dict(commands)
    target = chi0
    t, chi, dchi = [0.0], [chi0], [0.0]
    for k in range(n):
        target = cmd.get(k, target)
        sim.step(0.0, target)
        st = sim.state
        t.append(st.t)
        chi.append(st.chi)
        dchi.append(st.dchi)
    return sim.params.actuator, np.array(t), np.array(chi), np.array(dchi)


@pytest.mark.parametrize("target", [0.20, 0.07])
def test_actuator_follows_time_optimal_quadratic_arcs(target):
    """Eq. (2): chi = chi_0 + k t^2, accelerate then decelerate at |chi''| = 2k = accel.

    Samples are compared with the closed form to 1e-12 m (rounding only; the plan
    is evaluated analytically, not integrated).
    """
    a, t, chi, dchi = actuator_record([(0, target)], 100)
    d = target - a.chi_min
    t_move = 2.0 * math.sqrt(d / a.accel)
    half = t_move / 2.0
    expected = np.where(t <= half, a.chi_min + 0.5 * a.accel * t * t,
                        np.where(t < t_move, target - 0.5 * a.accel * (t_move - t) ** 2, target))
    assert np.abs(chi - expected).max() < 1e-12
    # a sample within rounding of the arrival time may be on either side of it
    moving = t < t_move - 1e-12
    arrived = t > t_move + 1e-12
    assert np.all(chi[moving] < target) and np.all(chi[arrived] == target)
    assert np.all(dchi[arrived] == 0.0)
    # |chi''| = accel on each arc (second differences of an exact quadratic)
    acc = np.diff(chi, 2) / np.diff(t)[:-1] ** 2
    inside = (t[2:] < half) | ((t[:-2] > half) & (t[2:] < t_move))
    assert np.abs(np.abs(acc[inside]) - a.accel).max() < 1e-6 * a.accel
    assert np.abs(acc).max() <= a.accel * (1 + 1e-6)


def test_actuator_stays_in_stroke():
    """Commands beyond the stroke, reversals at full speed, random sequences."""
    a, _, chi, _ = actuator_record([(0, 5.0), (20, -3.0), (35, 0.2), (50, 0.02)], 120)
    assert chi.min() >= a.chi_min and chi.max() <= a.chi_max
    rng = np.random.default_rng(3)
    cmds = [(int(k), float(v)) for k, v in zip(np.sort(rng.choice(2000, 150, replace=False)),
                                               rng.uniform(-0.1, 0.4, 150))]
    a, _, chi, _ = actuator_record(cmds, 2000)
    assert chi.min() >= a.chi_min and chi.max() <= a.chi_max
    assert chi.min() == a.chi_min and chi.max() == a.chi_max   # the stroke was used


def test_advance_is_a_tick_of_any_length():
    # Simulator.advance (the return map's apex inside a tick): a full tick's length
    # reproduces step() to rounding; two pieces of it reproduce it to the RK4 error
    # (one substep per piece here against two per tick, on a smooth flight arc);
    # a non-positive length is refused
    st = State(y0=0.3, theta1=0.1, theta2=-0.05, w=1.02, dx0=0.8, dy0=1.5, dtheta1=0.4,
               dtheta2=-0.2, chi=0.02)
    a, b, c = Simulator(), Simulator(), Simulator()
    for s in (a, b, c):
        s.reset(st)
    a.step(12.0, 0.02)
    b.advance(12.0, 0.02, a.dt)
    c.advance(12.0, 0.02, 0.3 * a.dt)
    c.advance(12.0, 0.02, 0.7 * a.dt)
    for k in ("y0", "theta1", "theta2", "w", "dx0", "dy0", "dtheta1", "dtheta2", "dw", "t"):
        assert getattr(b.state, k) == pytest.approx(getattr(a.state, k), abs=1e-12), k
        assert getattr(c.state, k) == pytest.approx(getattr(a.state, k), abs=1e-9), k
    with pytest.raises(ValueError):
        a.advance(0.0, 0.02, 0.0)


# --- the kernels' trig, and evaluating many hoppers in one vectorised loop -------------
def test_sincos_is_libm_to_an_ulp():
    """dynamics.sincos (arithmetic only, so that loops over hoppers vectorise) against
    libm: within one ulp of 1.0 everywhere on |x| <= 1e4 rad, and within two ulps of
    the value itself where |value| >= 1e-3 (near a zero of sin or cos the absolute
    bound is the meaningful one: there the argument's own rounding dominates)."""
    from hopper_sim.physics.dynamics import sincos
    rng = np.random.default_rng(7)
    xs = np.concatenate([
        rng.uniform(-4.0, 4.0, 40_000),              # where the hopper's angles live
        rng.uniform(-1e4, 1e4, 20_000),              # a body that has tumbled
        np.arange(-64, 65) * (math.pi / 4),          # quadrant boundaries and octants
        np.arange(-64, 65) * (math.pi / 4) + 1e-9,
        [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8],
    ])
    s = np.array([sincos(x)[0] for x in xs])
    c = np.array([sincos(x)[1] for x in xs])
    ls = np.array([math.sin(x) for x in xs])
    lc = np.array([math.cos(x) for x in xs])
    ulp1 = np.spacing(1.0)
    assert np.max(np.abs(s - ls)) <= ulp1 and np.max(np.abs(c - lc)) <= ulp1
    for got, ref in ((s, ls), (c, lc)):
        big = np.abs(ref) >= 1e-3
        assert np.all(np.abs(got[big] - ref[big]) <= 2 * np.spacing(np.abs(ref[big])))
    assert sincos(1e-300) == (1e-300, 1.0)              # sin x = x below an ulp
    for bad in (math.inf, -math.inf, math.nan):         # the blow-up check sees these
        assert all(math.isnan(v) for v in sincos(bad))


def _many_states(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n plausible hopper states (columns) and inputs, both phases, both leg modes."""
    from hopper_sim.physics import dynamics as dyn
    Y = np.empty((10, n))
    Y[dyn.IX0] = rng.uniform(-2.0, 2.0, n)
    Y[dyn.IY0] = rng.uniform(-0.01, 0.3, n)
    Y[dyn.ITH1] = rng.uniform(-0.6, 0.6, n)
    Y[dyn.ITH2] = rng.uniform(-0.6, 0.6, n)
    Y[dyn.IW] = rng.uniform(0.35, 0.6, n)
    Y[5:] = rng.normal(0.0, 1.0, (5, n))
    U = np.zeros((dyn.N_U, n))
    U[dyn.U_CHI] = rng.uniform(0.0, 0.05, n)
    U[dyn.U_DCHI] = rng.normal(0.0, 0.2, n)
    U[dyn.U_CONTACT] = rng.random(n) < 0.5
    U[dyn.U_SPRING] = rng.random(n) < 0.7
    U[dyn.U_XTD] = Y[dyn.IX0] + rng.normal(0.0, 0.01, n)
    U[dyn.U_TAU] = rng.normal(0.0, 20.0, n)
    U[dyn.U_FPX] = rng.normal(0.0, 5.0, n)
    U[dyn.U_FPY] = rng.normal(0.0, 5.0, n)
    return Y, U


def test_many_hoppers_at_once_equal_one_at_a_time_bit_for_bit():
    """accelerations_many (one loop over hoppers, vectorised) gives every hopper
    exactly what accelerations_of gives it alone: a batch engine that steps hoppers
    together would stay the same implementation as the single run."""
    from hopper_sim.physics import dynamics as dyn
    P = dyn.pack_model(ModelParams())
    Y, U = _many_states(203, np.random.default_rng(3))     # not a multiple of a vector
    out = np.empty((dyn.N_OUT, Y.shape[1]))
    dyn.accelerations_many(Y, U, P, out)
    for j in range(Y.shape[1]):
        one = dyn.accelerations_of(*Y[:, j], U[dyn.U_CHI, j], U[dyn.U_DCHI, j],
                                   bool(U[dyn.U_CONTACT, j]), bool(U[dyn.U_SPRING, j]),
                                   U[dyn.U_XTD, j], U[dyn.U_TAU, j], U[dyn.U_FPX, j],
                                   U[dyn.U_FPY, j], P)
        assert tuple(out[:, j]) == one[:5], j


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 assembly")
def test_the_loop_over_hoppers_is_vectorised():
    """The compiled loop of accelerations_many multiplies several hoppers' doubles per
    instruction (packed: mulpd, vmulpd), one packed multiply for nearly every scalar
    one of the kernel: a call left in the kernels (libm's sin, a function numba does
    not inline) would make it scalar again, silently ~9x slower (``hopper bench
    --batch`` prints the figure).  Compiled afresh: numba cannot inspect cached code."""
    import re

    from numba import njit

    from hopper_sim.physics import dynamics as dyn
    fresh = njit(error_model="numpy")(dyn.accelerations_many.py_func)
    n = 16
    fresh(np.zeros((10, n)), np.zeros((dyn.N_U, n)), dyn.pack_model(ModelParams()),
          np.zeros((dyn.N_OUT, n)))
    asm = "\n".join(fresh.inspect_asm().values())
    packed = len(re.findall(r"\bv?mulpd\b", asm))
    scalar = len(re.findall(r"\bv?mulsd\b", asm))
    # the vector body has the kernel's ~100 multiplies packed; the scalar tail that
    # finishes the last columns has them once more unpacked
    assert packed >= 50 and packed >= 0.5 * scalar, (packed, scalar)
    # With AVX-512 (the body 8 wide, in zmm registers) the remainder, all that a block
    # of fewer than 16 hoppers runs, is packed too, 4 wide in ymm (dynamics sets LLVM's
    # epilogue vectorisation): without it the remainder was scalar, and 8 or 14 hoppers
    # stepped together cost 1.6x more each
    lines = [ln for ln in asm.splitlines() if re.search(r"\bvmulpd\b", ln)]
    zmm = sum("zmm" in ln for ln in lines)
    ymm = sum("ymm" in ln and "zmm" not in ln for ln in lines)
    if zmm:
        assert ymm >= 50, (zmm, ymm)


def test_hoppers_stepped_together_are_tick_in_bit_for_bit():
    """integrator.tick_many advances a block of hoppers (different scenarios, models
    and phases in one block: flight, stance, on the stop, touchdowns and lift-offs,
    actuator moves) and leaves each exactly as tick_in leaves it, tick after tick:
    the batch engine can step hoppers together and stay the single run."""
    from hopper_sim.physics import integrator as ig
    from hopper_sim.run import runner
    from hopper_sim.run.scenario import load
    names = ("fig2", "fig5", "fig10", "fig11", "fig13", "fig7")
    runs, sims = [], []
    for k, name in enumerate(names):
        # the last with another model in the same block: a stiffer leg spring
        sc = load(name, {"model.K_L": 1.5 * load(name).sim.model.K_L} if k == 5 else None)
        r = runner.run(sc)
        sim = Simulator(sc.sim)
        sim.reset(runner.initial_state(sim, sc.initial))
        runs.append(r)
        sims.append(sim)
    n = len(sims)
    ticks = min(min(r.n for r in runs) - 1, 4000)
    Zs = np.array([s._Z for s in sims])
    Ps = np.array([s._P for s in sims])
    As = np.array([s._A for s in sims])
    Cs = np.array([s._C for s in sims])
    Zr = Zs.copy()                      # the reference: tick_in, one hopper at a time
    ev_t = np.empty(ig.MAX_EVENTS)
    ev_k = np.empty(ig.MAX_EVENTS, dtype=np.int64)
    S = np.empty((ig.S_ROWS, 10))
    TS, KA, L, idx = ig.lanes_scratch(n)
    lanes = np.arange(n)
    together = on_stop = 0
    for i in range(ticks):
        taus = np.array([r.cmd_tau[i] for r in runs])
        chis = np.array([min(max(r.cmd_chi[i], a[ig.A_MIN]), a[ig.A_MAX])
                         for r, a in zip(runs, As)])
        for j in range(n):
            ig.tick_in(Zr[j], Ps[j], As[j], Cs[j], taus[j], chis[j], 0.0, 0.0, ev_t, ev_k, S)
        if i % 2 == 0:                  # the whole block in one call
            together += ig.tick_many(Zs, Ps, As, Cs, taus, chis, lanes, n, ev_t, ev_k, S, TS,
                                     KA, L, idx)
        else:                           # those on the stop, then the others
            stop = Zs[:, ig.Z_SPRING] == 0.0
            for part, is_stop in ((lanes[stop], True), (lanes[~stop], False)):
                done = ig.tick_many(Zs, Ps, As, Cs, taus, chis, part, len(part), ev_t, ev_k,
                                    S, TS, KA, L, idx)
                together += done
                on_stop += done if is_stop else 0
        assert np.array_equal(Zs, Zr, equal_nan=True), (i, np.argwhere(Zs != Zr)[:5])
    # most ticks took the stepped-together path (else this compared tick_in with itself)
    assert together > 0.5 * n * ticks, together
    # and not only the one-step group on the spring: ticks on the stop (stop_refine
    # steps each) were stepped together too
    assert on_stop > 100, on_stop
