"""The paper's figures as scenario runs (Raibert & Brown 1984, Secs. III-IV).

Each test runs a scenario of config/scenarios/ headless and checks the behaviour
the paper states for that figure.  Where the printed gains cannot reproduce a
figure in this model the scenario carries the smallest documented change and
``test_printed_gains_fail`` shows what the printed gains do; the reasons are in
each scenario file's comment and in the README ("Control: readings and
deviations").  Tolerances are stated next to each assertion with their reason.

A 40 s run takes ~0.5 s; runs are cached so that each scenario is integrated once.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from hopper_sim.model.conventions import ControllerPhase
from hopper_sim.run.runner import run
from hopper_sim.run.scenario import load


@functools.cache
def _run(name: str, overrides: tuple = ()):
    return run(load(name, dict(overrides)))


def _stride_speed(r, t0: float, t1: float) -> float:
    """Mean body speed over the whole strides starting in [t0, t1] [m/s]."""
    hs = [h for h in r.hops() if h.t_touchdown >= t0 and h.t_next_touchdown <= t1]
    assert len(hs) >= 3, f"fewer than 3 whole strides in [{t0}, {t1}]"
    t = r.t
    x2 = r.x2
    i0 = np.searchsorted(t, hs[0].t_touchdown)
    i1 = np.searchsorted(t, hs[-1].t_next_touchdown)
    return float((x2[i1] - x2[i0]) / (t[i1] - t[i0]))


def _window(r, name: str, t0: float, t1: float) -> np.ndarray:
    t = r.t
    return getattr(r, name)[(t >= t0) & (t <= t1)]


def _fell(r) -> bool:
    """Body past 1 rad or hip below 0.3 m: the hopper has fallen."""
    return bool(np.abs(r.theta2).max() > 1.0 or r.hip_y.min() < 0.3)


# --- Fig. 2: vertical hopping from rest ---------------------------------------------------

def _flight_apexes(r) -> np.ndarray:
    """Foot apex of every flight (lift-off to next touchdown, or the run's end) [m]."""
    c = r.contact > 0
    y0 = r.y0
    lo = np.flatnonzero(c[:-1] & ~c[1:]) + 1
    td = np.flatnonzero(~c[:-1] & c[1:]) + 1
    out = []
    for i in lo:
        nxt = td[td > i]
        out.append(y0[i:(nxt[0] if len(nxt) else len(y0))].max())
    return np.array(out)


def test_fig2_reaches_height_and_stays():
    r = _run("fig2")
    apex = _flight_apexes(r)
    # Steady hopping at H = 0.4 m at the foot: every flight from the third on within
    # 5 % (eq. 13 neglects the ground damping and the stop's vibration, a few % of
    # E_H; measured +3 %).  The second flight overshoots by 6.5 %: the first stance
    # starts from rest, not from a touchdown, so its BOTTOM prediction is off.
    assert np.all(np.abs(apex[2:] / 0.4 - 1.0) < 0.05), apex
    # This stroke (chi_max - chi_min = 0.18 m) is enough to reach the height on the
    # first pump: the first thrust is stroke-limited (chi hits chi_max) but the
    # 0.1 m static sag of the spring at rest stores enough energy.  Noted in the
    # README; test_fig2_short_stroke_takes_several_hops shows the paper's effect and
    # test_short_stroke_cannot_run_at_2_2 why the stroke is not shortened.
    assert abs(apex[0] / 0.4 - 1.0) < 0.05
    assert r.chi.max() == pytest.approx(r.scenario.sim.actuator.chi_max, abs=1e-6)


def test_fig2_short_stroke_takes_several_hops():
    # "Since the stroke of the position actuator was limited to chi_max, the energy
    # that could be injected on a single cycle was limited. A number of cycles
    # therefore was required": with an 0.06 m stroke the 4th flight gets there.
    r = _run("fig2", (("actuator.chi_max", 0.08),))
    apex = _flight_apexes(r)
    first_ok = int(np.argmax(np.abs(apex / 0.4 - 1.0) < 0.05))
    assert first_ok >= 2, apex[:6]
    assert np.all(np.abs(apex[first_ok:] / 0.4 - 1.0) < 0.05), apex


def test_short_stroke_cannot_run_at_2_2():
    # The thrust grows with speed (actuator length at the end of each stance: 0.041 m
    # hopping in place, 0.05 at 0.75 m/s, 0.055-0.06 at 1 m/s, 0.08 at 2 m/s) and
    # most in the strides that accelerate (+dx_max = 0.45 m/s per stride): Fig. 12
    # reaches 0.146 and 0.154 m at t = 5-6 s, while its hops still shrink to 0.17 m.
    # With the 0.06 m stroke (chi_max = 0.08) that gives Fig. 2 the paper's build-up,
    # every stance of the acceleration is stroke-limited, the hops shrink to nothing
    # (foot apex 0.21, 0.26, 0.21, 0.09, 0.005 m) and the hopper collapses at 4 s:
    # the paper's "maximum speed is limited by clearance between foot and ground"
    # comes early.  Figs. 5-7 and 13 still pass with it, Fig. 10's body swings to
    # 0.17 rad (0.14 with the full stroke) and Fig. 11 falls at 2 m/s.
    # chi_max = 0.14 is the shortest of 0.08, 0.10, 0.12, 0.14 that keeps Fig. 12.
    r = _run("fig12")
    t, chi = r.t, r.chi
    peak = [chi[(t >= h.t_touchdown) & (t < h.t_liftoff)].max() for h in r.hops()
            if 4.5 <= h.t_touchdown <= 7.0]
    assert max(peak) > 0.12, peak
    assert _fell(_run("fig12", (("actuator.chi_max", 0.08),)))


def test_stance_fraction_about_40_percent():
    # Sec. II: stance ~ 40 % of the stride at the paper's parameters (H = 0.4 m).
    # Measured here: 0.40-0.42 (stance 0.40 s: eq. (4)'s 0.314 s plus gravity sag,
    # ground compliance and the thrust; flight 0.56 s).  Band 0.35-0.45.
    hs = _run("fig2").hops()[2:]
    frac = np.array([h.stance_fraction for h in hs])
    assert np.all((frac > 0.35) & (frac < 0.45)), frac


# --- Fig. 5: height sequence ------------------------------------------------------------

FIG5_STEPS = [(0.0, 1.42), (9, 1.7), (15, 2.0), (25, 1.6), (35, 1.9), (45, 1.4), (55, 1.9),
              (65, 1.4), (80, None)]


def test_fig5_height_plateaus():
    # Plateau = the last 3 hops before the next step; hip apex height against the
    # hip_height setpoint (the paper's H of Fig. 5 read as the hip elevation at TOP,
    # see fig5.yaml).  Within 5 %: eq. (13) neglects the ground damping losses.
    r = _run("fig5")
    hs = r.hops()
    for (t0, h_set), (t1, _) in zip(FIG5_STEPS[:-1], FIG5_STEPS[1:]):
        sel = [h for h in hs if t0 <= h.t_touchdown and h.t_next_touchdown <= t1][-3:]
        assert len(sel) == 3
        for h in sel:
            assert abs(h.apex_hip / h_set - 1.0) < 0.05, (t0, h_set, h.apex_hip)


def _settle_time(hs, t0: float, target: float) -> float:
    """Time from t0 to the first hop whose hip apex is within 5 % of target."""
    for h in hs:
        if h.t_liftoff >= t0 and abs(h.apex_hip / target - 1.0) < 0.05:
            return h.t_liftoff - t0
    return float("inf")


def test_fig5_active_descent_faster_than_passive():
    # Both descents are 1.9 -> 1.4 m; t = 45 is actively damped (shorten at BOTTOM),
    # t = 65 passive (no thrust, losses only).  Measured 1.9 s against 4.6 s.
    hs = _run("fig5").hops()
    active, passive = _settle_time(hs, 45.0, 1.4), _settle_time(hs, 65.0, 1.4)
    assert active < passive < 10.0, (active, passive)


# --- Fig. 6: attitude correction with foot placement (Method 1) ---------------------------

def test_fig6_attitude_corrected():
    # 0.5 rad error; gravity on at t = 1; "State errors approached zero in about 7 s":
    # |theta2| < 0.05 rad from t = 8 s on (7 s after hopping starts).  Measured: below
    # 0.05 from t ~ 6 s.  K1 = 0.25, not the printed 0.05 (fig6.yaml).
    r = _run("fig6")
    assert not _fell(r)
    assert np.abs(_window(r, "theta2", 8.0, 12.0)).max() < 0.05
    # "the system comes to rest some distance from the origin"
    assert abs(float(np.mean(_window(r, "dx2", 10.0, 12.0)))) < 0.1


# --- Fig. 7: position steps with Method 1 and eq. (23) --------------------------------------

def test_fig7_position_steps():
    # Steps to x2_d = 1 m at t = 2 and back to 0 at t = 17.  Band +-0.15 m (15 % of the
    # step: Method 1's limit cycles in speed, "especially at forward velocities >
    # 0.25 m/s"), after 10 s of settling.  The printed K1 = 0.18, with eq. (23)'s K
    # and limit chosen by the multipliers (fig7.yaml).  Measured: [0.965, 1.086] and
    # [-0.088, -0.001].
    r = _run("fig7")
    assert not _fell(r)
    x1 = _window(r, "x2", 12.0, 17.0)
    x0 = _window(r, "x2", 28.0, 32.0)
    assert np.all(np.abs(x1 - 1.0) < 0.15), (x1.min(), x1.max())
    assert np.all(np.abs(x0) < 0.15), (x0.min(), x0.max())


# --- Figs. 10-13: running ------------------------------------------------------------------

def _flight_cg_speeds(r, t0: float, t1: float) -> np.ndarray:
    """Horizontal speed of the CG of leg and body over each flight in [t0, t1] [m/s].

    Ballistic: constant over a flight whatever the leg and body do, so this is the
    speed a stance leaves the hopper with.
    """
    xc, _ = r.system_cg(r.scenario.sim.model)
    t = r.t
    out = []
    for h in r.hops():
        if h.t_liftoff >= t0 and h.t_next_touchdown <= t1:
            i0, i1 = np.searchsorted(t, h.t_liftoff), np.searchsorted(t, h.t_next_touchdown) - 1
            out.append((xc[i1] - xc[i0]) / (t[i1] - t[i0]))
    return np.array(out)


def test_fig10_speed():
    # The paper: "Rate of travel is 0.75 m/s".  Mean over whole strides after 7 s of
    # settling; +-0.05 m/s is the stride-to-stride speed variation the paper calls
    # "small".  Measured 0.742 (theta2_d fixed as printed: 0.737; printed (27),
    # sweep_frame = hip: 0.691).
    r = _run("fig10")
    assert not _fell(r)
    assert abs(_stride_speed(r, 8.0, 20.0) - 0.75) < 0.05


def test_fig10_attitude():
    # "Body attitude was kept to within 0.1 rad of vertical", after 7 s of settling,
    # with theta2_d adapted per hop (fig10.yaml: the smallest documented change;
    # measured peak 0.063 rad, mean -0.003).  The mean within 0.02 rad is what the
    # adaptation is for: the lean of the printed reading is 0.08.
    r = _run("fig10")
    th = _window(r, "theta2", 8.0, 20.0)
    assert np.abs(th).max() < 0.1
    assert abs(th.mean()) < 0.02


# Fig. 10 as printed (theta2_d fixed); the readings below are each measured against it.
PRINTED_FIG10 = (("control.theta2_d_adapt", 0.0),)


def test_fig10_printed_gains_lean_back():
    # theta2_d fixed at 0, as printed.  In Method 2 the sweep sets the speed, so the
    # K1, K2, K3 terms of (18) only balance the body; at touchdown K1 e ~ 0 (speed
    # right) and K3 w = +4 mm (the system rotates forward in flight, 0.04 rad/s), so
    # the K2 term must supply the -2.5 mm offset from the CG-print centre that zero
    # net tipping needs: K2 theta2 = -6.5 mm, theta2 = -0.065 rad at touchdown, plus
    # the 0.064 rad counter-oscillation of each stance.  Measured: mean -0.083, peak
    # 0.139 rad -- outside the paper's 0.1 (hence fig10.yaml's theta2_d_adapt).
    r = _run("fig10", PRINTED_FIG10)
    assert not _fell(r)
    th = _window(r, "theta2", 8.0, 20.0)
    assert np.abs(th).max() > 0.1
    assert -0.1 < th.mean() < -0.05
    assert abs(_stride_speed(r, 8.0, 20.0) - 0.75) < 0.05


def test_fig10_what_method2_does():
    # The steady gait of the printed reading: the ballistic (flight) speed of the
    # whole hopper equals x'_d (measured 0.749-0.751: the sweep (26)-(27) in the CG
    # frame, sweep_frame = cg); the stride mean is 1.7 % lower (0.737) because each
    # touchdown stops the foot (0.74 m/s forward, -0.55 N s, -0.045 m/s of the
    # hopper) and the sweep re-accelerates it in stance.  (With fig10.yaml's theta2_d
    # adaptation the upright body moves the touchdowns: flights at 0.755-0.771,
    # stride mean 0.742, test_fig10_speed.)
    r = _run("fig10", PRINTED_FIG10)
    v_fl = _flight_cg_speeds(r, 8.0, 20.0)
    assert len(v_fl) >= 10
    assert np.all(np.abs(v_fl / 0.75 - 1.0) < 0.01), v_fl
    v = _stride_speed(r, 8.0, 20.0)
    assert 0.96 * 0.75 < v < 0.75, v


def test_fig10_printed_hip_sweep_runs_slow():
    # (27) as printed sweeps the *hip* by Delta x = x'_d T_st.  The stride speed is
    # the CG's, and the CG falls behind the hip in every stance by 0.04 m (the leg's
    # CG swings back 0.16 m x M1/M, the body pitches back 0.065 rad x r2 x M2/M),
    # which the ballistic flight does not give back: hip 0.78 m/s in stance, CG
    # 0.68, flight 0.70, stride 0.69 (8 % slow).  The K1 term cannot correct it:
    # Method 2's speed is set by the sweep (K1 = 0.1-0.4 all give 0.685-0.698).
    r = _run("fig10", PRINTED_FIG10 + (("control.sweep_frame", "hip"),))
    assert not _fell(r)
    v = _stride_speed(r, 8.0, 20.0)
    assert 0.88 * 0.75 < v < 0.95 * 0.75, v
    assert np.all(_flight_cg_speeds(r, 8.0, 20.0) < 0.95 * 0.75)


def test_fig10_body_cg_sweep_destabilises():
    # Sweeping the foot re the body CG with the sensed theta2(t) (sweep_frame = body)
    # gets the speed (0.756) but feeds the body angle into the leg setpoint with the
    # destabilising sign: a backward lean moves theta1_d back, the servo pushes the
    # leg back and the reaction pitches the body further back (r2/w Kp ~ 700 N m/rad,
    # against the body's own r2 M2 g = 39 N m/rad).  Fig. 10 leans to 0.48 rad; Fig. 11 falls at 2 m/s.
    r10 = _run("fig10", PRINTED_FIG10 + (("control.sweep_frame", "body"),))
    assert np.abs(_window(r10, "theta2", 8.0, 20.0)).max() > 0.3
    assert _fell(_run("fig11", (("control.sweep_frame", "body"),)))


def test_fig10_printed_servo_damping():
    # Eq. (1) exactly as printed in the sweep (damping theta1', not the tracking
    # error rate): the leg lags the sweep by ~Kv theta1'/Kp ~ 0.1 rad, the foot
    # stays too far forward and the body leans back (~0.6 rad over t = 2-6 s) while
    # running fast (~1.4 m/s), until it falls (t ~ 7.7 s).  That is why
    # sweep_rate_ff is on (config/hopper.yaml).  Measured with theta2_d fixed, as
    # printed: fig10.yaml's theta2_d adaptation rescues it (peak 0.31 rad, 0.78 m/s).
    r = _run("fig10", PRINTED_FIG10 + (("control.sweep_rate_ff", False),))
    assert float(np.mean(_window(r, "theta2", 2.0, 6.0))) < -0.3
    assert float(np.mean(_window(r, "dx2", 5.0, 7.0))) > 1.0
    assert _fell(r)


FIG11_PLATEAUS = [(1.0, 10.0, 15.0), (2.0, 22.0, 27.0)]   # steady hops: last 5 s of each


def _check_speed_steps(r, tol: float):
    assert not _fell(r)
    for v_d, t0, t1 in FIG11_PLATEAUS:
        v = _stride_speed(r, t0, t1)
        assert abs(v / v_d - 1.0) < tol, (v_d, v)
    # returns to rest: |mean speed| < 0.1 m/s over the last 3 s
    assert abs(float(np.mean(_window(r, "dx2", 37.0, 40.0)))) < 0.1


def test_fig11_speed_steps():
    r = _run("fig11")
    # within 5 % of x'_d over the steady hops of each plateau: the ballistic speed is
    # x'_d, the stride mean 1-2 % below it (touchdown impact, test_fig10_what_method2_does).
    # Measured 0.984 and 1.974 m/s (printed (27): 0.923 and 1.850).
    _check_speed_steps(r, 0.05)
    # "At 2 m/s, the body deviates from vertical by about 0.3 rad": max |theta2| over
    # the 2 m/s plateau within 0.15-0.45 rad (+-50 % around 0.3).  Measured 0.34.
    exc = np.abs(_window(r, "theta2", 17.0, 27.0)).max()
    assert 0.15 < exc < 0.45, exc


def test_fig13_method3_speed_steps():
    # The printed gains (K1 = 0.15, K2 = K3 = 0, dx_max = 0.5) with the CG print of
    # eq. (24) (fig13.yaml).  Within 10 % of x'_d: with eq. (24) the K1 term alone
    # feeds the speed back, a proportional loop whose offset (the foot a few mm off
    # the CG-print centre for zero net tipping) is a speed error of that offset over
    # K1 -- 9 % fast at 1 m/s, 6.5 % at 2.  Measured 1.092 and 2.130 m/s.
    r13 = _run("fig13")
    _check_speed_steps(r13, 0.10)
    # Method 3 servoes the body upright: smaller excursion than Fig. 11 over the run.
    # Measured 0.152 rad against 0.39 rad.
    exc13 = np.abs(r13.theta2).max()
    exc11 = np.abs(_run("fig11").theta2).max()
    assert exc13 < exc11, (exc13, exc11)
    assert exc13 < 0.2


def test_fig12_accelerates_to_2_2():
    # "accelerates from standing start to about 2.2 m/s in 10 s": mean speed over
    # the whole strides of t = 8-12 s (4 strides of ~0.8 s; 7-11 s after the start)
    # within 5 % of 2.2 m/s (2.09-2.31) without falling.  Measured 2.18 (printed
    # (27): 2.04).
    r = _run("fig12")
    assert not _fell(r)
    v = _stride_speed(r, 8.0, 12.0)
    assert 2.09 < v < 2.31, v


# --- falls ------------------------------------------------------------------------------

SCENARIOS = ("fig2", "fig5", "fig6", "fig7", "fig10", "fig11", "fig12", "fig13")


@pytest.mark.parametrize("name", SCENARIOS)
def test_no_false_fall_detection(name):
    # the fall detector (|theta2| > 1.2 rad or hip < 0.3 m) never fires in the
    # figures: they reach |theta2| 0.55 (Fig. 6's initial error) and hip 0.44 m
    # (Fig. 5's 2 m hops)
    assert int(ControllerPhase.SAFE) not in set(_run(name).phase.tolist())


def test_fall_latches_safe_and_stays_bounded():
    # Printed K1 = 0.05 in Fig. 6 falls (test_printed_gains_fail_fig6).  Without fall
    # detection the controller keeps pumping: the hopper is thrown ~9 m and 7 m
    # high.  With it, SAFE latches at the fall and the passive output lets it come
    # to rest within ~1.5 m, never above the height it fell from.
    r = _run("fig6", (("control.K1", 0.05),))
    ph = r.phase
    safe = np.flatnonzero(ph == int(ControllerPhase.SAFE))
    assert len(safe)
    i = safe[0]
    assert np.all(ph[i:] == int(ControllerPhase.SAFE))           # latched
    th2, hip = r.theta2[i], r.hip_y[i]
    assert abs(th2) > 1.2 or hip < 0.3
    x2, y2 = r.x2, r.y2
    assert np.ptp(x2[i:]) < 3.0
    assert y2[i:].max() <= y2[i] + 0.05
    assert np.all(r.cmd_chi[i + 1:] == r.scenario.sim.actuator.chi_min)
    off = _run("fig6", (("control.K1", 0.05), ("control.fall_detect", False)))
    assert np.abs(off.x2).max() > 5.0 and off.y2.max() > 4.0


# --- the printed gains -------------------------------------------------------------------

def test_printed_gains_fail_fig6():
    # Printed K1 = 0.05 (< T_st/2 ~ 0.2 s): the speed runs away and the hopper falls.
    assert _fell(_run("fig6", (("control.K1", 0.05),)))


def test_fig7_default_position_loop_too_slow():
    # The printed K1 = 0.18 with the defaults K = 0.3 1/s, x2'_d,max = 0.3 m/s (what
    # the scenario used before): does not fall, but never reaches the 1 m step (x2 <
    # 0.85 m over t = 12-17 s) nor returns to 0 -- its slowest mode decays by 0.87
    # per hop (test_stability.py::test_fig7_position_gain_from_the_multipliers).
    r = _run("fig7", (("control.K_pos", 0.3), ("control.dx_pos_max", 0.3)))
    assert _window(r, "x2", 12.0, 17.0).max() < 0.85
    assert np.abs(_window(r, "x2", 28.0, 32.0)).min() > 0.15


def test_fig13_compromise_print_runs_away():
    # Method 3 with eq. (28)'s CG print (method3_print = compromise, the reading used
    # before): the print already moves the foot by x'_d T_st / 2, so the net speed
    # feedback is K1 - T_st/2 < 0 at the printed K1 = 0.15.  Commanded +1 m/s, the
    # hopper runs backwards (-0.86 m/s over t = 6-10 s) and falls.
    r = _run("fig13", (("control.method3_print", "compromise"),))
    assert _stride_speed(r, 6.0, 10.0) < 0.0
    assert _fell(r)
