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

from hopper_sim.metrics import hops
from hopper_sim.runner import run
from hopper_sim.scenario import load


@functools.lru_cache(maxsize=None)
def _run(name: str, overrides: tuple = ()):
    return run(load(name, dict(overrides)))


def _hops(r):
    y0, w, th1 = r.column("y0"), r.column("w"), r.column("theta1")
    return hops(r.column("t"), r.column("contact"), y0 + w * np.cos(th1), y0,
                r.column("dx2"), r.column("theta2"))


def _stride_speed(r, t0: float, t1: float) -> float:
    """Mean body speed over the whole strides starting in [t0, t1] [m/s]."""
    hs = [h for h in _hops(r) if h.t_touchdown >= t0 and h.t_next_touchdown <= t1]
    assert len(hs) >= 3, f"fewer than 3 whole strides in [{t0}, {t1}]"
    t = r.column("t")
    x2 = r.column("x2")
    i0 = np.searchsorted(t, hs[0].t_touchdown)
    i1 = np.searchsorted(t, hs[-1].t_next_touchdown)
    return float((x2[i1] - x2[i0]) / (t[i1] - t[i0]))


def _window(r, name: str, t0: float, t1: float) -> np.ndarray:
    t = r.column("t")
    return r.column(name)[(t >= t0) & (t <= t1)]


def _fell(r) -> bool:
    """Body past 1 rad or hip below 0.3 m: the hopper has fallen."""
    hip = r.column("y0") + r.column("w") * np.cos(r.column("theta1"))
    return bool(np.abs(r.column("theta2")).max() > 1.0 or hip.min() < 0.3)


# --- Fig. 2: vertical hopping from rest ---------------------------------------------------

def _flight_apexes(r) -> np.ndarray:
    """Foot apex of every flight (lift-off to next touchdown, or the run's end) [m]."""
    c = r.column("contact") > 0
    y0 = r.column("y0")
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
    # README; test_fig2_short_stroke_takes_several_hops shows the paper's effect.
    assert abs(apex[0] / 0.4 - 1.0) < 0.05
    assert r.column("chi").max() == pytest.approx(r.scenario.sim.actuator.chi_max, abs=1e-6)


def test_fig2_short_stroke_takes_several_hops():
    # "Since the stroke of the position actuator was limited to chi_max, the energy
    # that could be injected on a single cycle was limited. A number of cycles
    # therefore was required": with an 0.06 m stroke the 4th flight gets there.
    r = _run("fig2", (("actuator.chi_max", 0.08),))
    apex = _flight_apexes(r)
    first_ok = int(np.argmax(np.abs(apex / 0.4 - 1.0) < 0.05))
    assert first_ok >= 2, apex[:6]
    assert np.all(np.abs(apex[first_ok:] / 0.4 - 1.0) < 0.05), apex


def test_stance_fraction_about_40_percent():
    # Sec. II: stance ~ 40 % of the stride at the paper's parameters (H = 0.4 m).
    # Measured here: 0.40-0.42 (stance 0.40 s: eq. (4)'s 0.314 s plus gravity sag,
    # ground compliance and the thrust; flight 0.56 s).  Band 0.35-0.45.
    hs = _hops(_run("fig2"))[2:]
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
    hs = _hops(r)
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
    hs = _hops(_run("fig5"))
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
    # 0.25 m/s"), after 10 s of settling.  Measured: [0.86, 1.12] and [-0.12, 0.09].
    r = _run("fig7")
    assert not _fell(r)
    x1 = _window(r, "x2", 12.0, 17.0)
    x0 = _window(r, "x2", 28.0, 32.0)
    assert np.all(np.abs(x1 - 1.0) < 0.15), (x1.min(), x1.max())
    assert np.all(np.abs(x0) < 0.15), (x0.min(), x0.max())


# --- Figs. 10-13: running ------------------------------------------------------------------

@pytest.mark.xfail(strict=True, reason="known deviation (fig10.yaml, README): Method 2 "
                   "settles at ~0.69 m/s and |theta2| peaks at ~0.12 rad in this model")
def test_fig10_paper_claim():
    # The paper: 0.75 m/s, body within 0.1 rad.  Mean over whole strides after 7 s of
    # settling; +-0.05 m/s is the stride-to-stride speed variation the paper calls
    # "small".
    r = _run("fig10")
    assert abs(_stride_speed(r, 8.0, 20.0) - 0.75) < 0.05
    assert np.abs(_window(r, "theta2", 8.0, 20.0)).max() < 0.1


def test_fig10_what_method2_does():
    # What the paper's gains and readings do here: a steady gait ~8 % slower than
    # x'_d (the sweep (26) regulates the hip's stance speed; the CG is slower by the
    # leg mass, the foot's touchdown impact and the body's counter-rotation), the
    # body within 0.15 rad, leaning back ~0.06 rad on average, with a slow
    # oscillation of 3-5 strides (the paper's "distinct 0.3 Hz oscillation").
    r = _run("fig10")
    assert not _fell(r)
    v = _stride_speed(r, 8.0, 20.0)
    assert 0.88 * 0.75 < v < 0.96 * 0.75, v
    th = _window(r, "theta2", 8.0, 20.0)
    assert np.abs(th).max() < 0.15
    assert -0.1 < th.mean() < 0.0


def test_fig10_printed_servo_damping():
    # Eq. (1) exactly as printed in the sweep (damping theta1', not the tracking
    # error rate): the leg lags the sweep by ~Kv theta1'/Kp ~ 0.1 rad, the foot
    # lands too far forward and the body leans back ~0.5 rad while running ~20 %
    # fast.  That is why sweep_rate_ff is on (config/hopper.yaml).
    r = _run("fig10", (("control.sweep_rate_ff", False),))
    assert _stride_speed(r, 8.0, 20.0) > 0.85
    assert float(np.mean(_window(r, "theta2", 8.0, 20.0))) < -0.3


FIG11_PLATEAUS = [(1.0, 10.0, 15.0), (2.0, 22.0, 27.0)]   # steady hops: last 5 s of each


def _check_speed_steps(r):
    assert not _fell(r)
    for v_d, t0, t1 in FIG11_PLATEAUS:
        v = _stride_speed(r, t0, t1)
        # within 10 % of x'_d over the steady hops of the plateau (Method 2 runs
        # ~8 % slow here, see test_fig10_what_method2_does)
        assert abs(v / v_d - 1.0) < 0.10, (v_d, v)
    # returns to rest: |mean speed| < 0.1 m/s over the last 3 s
    assert abs(float(np.mean(_window(r, "dx2", 37.0, 40.0)))) < 0.1


def test_fig11_speed_steps():
    r = _run("fig11")
    _check_speed_steps(r)
    # "At 2 m/s, the body deviates from vertical by about 0.3 rad": max |theta2| over
    # the 2 m/s plateau within 0.15-0.45 rad (+-50 % around 0.3).  Measured 0.28.
    exc = np.abs(_window(r, "theta2", 17.0, 27.0)).max()
    assert 0.15 < exc < 0.45, exc


def test_fig13_method3_speed_steps():
    r13 = _run("fig13")
    _check_speed_steps(r13)
    # Method 3 servoes the body upright: smaller excursion than Fig. 11 over the run.
    # Measured 0.16 rad against 0.28 rad.
    exc13 = np.abs(r13.column("theta2")).max()
    exc11 = np.abs(_run("fig11").column("theta2")).max()
    assert exc13 < exc11, (exc13, exc11)


def test_fig12_accelerates_to_2_2():
    # "accelerates from standing start to about 2.2 m/s in 10 s": mean speed over
    # t = 9-12 s within 10 % of 2.2 m/s (1.98-2.42) without falling.  Measured 2.04.
    r = _run("fig12")
    assert not _fell(r)
    v = _stride_speed(r, 9.0, 12.0)
    assert 1.98 < v < 2.42, v


# --- the printed gains -------------------------------------------------------------------

def test_printed_gains_fail_fig6():
    # Printed K1 = 0.05 (< T_st/2 ~ 0.2 s): the speed runs away and the hopper falls.
    assert _fell(_run("fig6", (("control.K1", 0.05),)))


def test_printed_gains_fail_fig7():
    # Printed K1 = 0.18: does not fall, but never reaches the 1 m step (x2 < 0.85 m
    # over t = 12-17 s) nor returns to 0.
    r = _run("fig7", (("control.K1", 0.18),))
    assert _window(r, "x2", 12.0, 17.0).max() < 0.85
    assert np.abs(_window(r, "x2", 28.0, 32.0)).min() > 0.15


def test_printed_gains_fail_fig13():
    # Printed K1 = 0.15: commanded +1 m/s, the hopper runs backwards and falls.
    r = _run("fig13", (("control.K1", 0.15),))
    assert _stride_speed(r, 6.0, 10.0) < 0.0
    assert _fell(r)
