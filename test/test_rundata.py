"""hopper_sim.run.rundata.Run: one run type for the headless runner and the bag loader.

A headless run and the bag written from it, loaded back, must be the same Run: the
same arrays (to the bag's precision), the same derived quantities and the same hops.
The kinematics both the scalar State and the vectorised Run use (model.kinematics)
must agree with the simulator's own body CG and velocity.
"""
from __future__ import annotations

import numpy as np
import pytest

from hopper_sim.analysis import load_run
from hopper_sim.model.state import State
from hopper_sim.run import runner, scenario
from hopper_sim.run.bag import stamps_ns
from hopper_sim.run.rundata import TICK_FIELDS, Run

#: carried by the bag as they are (float64 or uint8 fields of some message)
AS_RECORDED = ("x0", "y0", "w", "dw", "chi", "dchi", "x2", "y2", "dtheta2", "tau", "F_K",
               "Fx", "Fy", "contact", "cmd_tau", "cmd_chi", "phase")
#: rebuilt from what the messages carry: theta2 from the /odom quaternion, theta1 and
#: dtheta1 from the hip joint (theta1 - theta2) plus theta2, dx2 and dy2 rotated back
#: from the body-frame twist
THROUGH_THE_MESSAGES = ("theta1", "theta2", "dtheta1", "dx2", "dy2")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Run, Run]:
    """fig10 (running, with a speed step at 1 s) headless, and its bag loaded back."""
    sc = scenario.load("fig10")
    sc.duration = 6.0
    sc.schedule = [e for e in sc.schedule if e.t <= sc.duration]
    run = runner.run(sc)
    path = tmp_path_factory.mktemp("rundata") / "bag"
    runner.write_bag(run, path)
    return run, load_run(path)


def _ulps(a: np.ndarray, scale: float = 1.0) -> float:
    """A bound of a few float64 rounding steps for values of the size of ``a``."""
    return 8 * np.finfo(np.float64).eps * max(scale, float(np.abs(a).max()))


def test_runner_and_loader_give_the_same_arrays(runs) -> None:
    run, back = runs
    assert back.n == run.n == 6000
    # stamps are integer ns: the same stamps, and t the nearest double to each
    np.testing.assert_array_equal(stamps_ns(back.t), stamps_ns(run.t))
    np.testing.assert_allclose(back.t, run.t, rtol=0, atol=_ulps(run.t))
    for name in AS_RECORDED:
        a, b = getattr(run, name), getattr(back, name)
        assert b.dtype == a.dtype, name
        np.testing.assert_array_equal(b, a, err_msg=name)
    # a sine / cosine / atan2 and a sum each: a few rounding steps (measured <= 2 ulp)
    for name in THROUGH_THE_MESSAGES:
        a = getattr(run, name)
        np.testing.assert_allclose(getattr(back, name), a, rtol=0, atol=_ulps(a), err_msg=name)
    assert back.setpoints == run.setpoints
    assert [s[1] for s in run.setpoints].count("speed") == 2        # the step is there
    # what the bag does not carry, and where each came from
    assert run.dx0 is not None and back.dx0 is None and back.dy0 is None
    assert run.path is None and back.path is not None and back.message_count > 7 * run.n
    assert run.scenario is not None and run.wall_s > 0 and back.scenario is None


def test_runner_and_loader_give_the_same_derived_quantities(runs) -> None:
    run, back = runs
    m = run.scenario.sim.model
    ev, ev_back = run.events, back.events
    for name in ev.NAMES:
        np.testing.assert_array_equal(getattr(ev_back, name), getattr(ev, name), err_msg=name)
    assert min(ev.counts().values()) >= 5
    derived = {
        "hip": lambda r: (r.hip_x, r.hip_y),
        "body_cg": lambda r: r.body_cg,
        "leg_cg": lambda r: r.leg_cg(m),
        "system_cg": lambda r: r.system_cg(m),
        "speed": lambda r: (r.speed,),
        "leg_cg_velocity": lambda r: r.leg_cg_velocity(m),
        "setpoint_series": lambda r: (r.setpoint_series("speed"),),
    }
    for what, f in derived.items():
        for a, b in zip(f(run), f(back)):
            np.testing.assert_allclose(b, a, rtol=0, atol=_ulps(a), err_msg=what)
    # The foot velocity: the simulator integrates it as state; the loaded run derives
    # it from the body velocity and the joint rates (kinematics.foot_velocity), so this
    # also checks that formula against the integrator: rounding of terms up to ~7 m/s
    # (measured 1.3e-15 m/s)
    for a, b in zip(run.foot_velocity(), back.foot_velocity(m)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)
    np.testing.assert_allclose(runner.record_rows(back, m), runner.record_rows(run),
                               rtol=0, atol=1e-14)
    assert run.window(1.0, 2.0) == back.window(1.0, 2.0) == slice(1000, 2001)


def test_runner_and_loader_give_the_same_hops(runs) -> None:
    run, back = runs
    hops, hops_back = run.hops(), back.hops()
    assert len(hops) >= 4 and len(hops_back) == len(hops)
    for h, hb in zip(hops, hops_back):
        for key, value in h.as_dict().items():
            # times: the nearest double to the same ns; the rest as the arrays above
            assert hb.as_dict()[key] == pytest.approx(value, rel=1e-13, abs=1e-13), key


def test_simulator_events_fall_in_the_tick_before_the_sampled_ones(runs) -> None:
    """The runner's sim_events (exact event times) and the events found from the samples
    (first sample of the new phase) are the same touchdowns and lift-offs."""
    run, _ = runs
    ev = run.events
    for kind, idx in (("touchdown", ev.touchdown), ("lift-off", ev.liftoff)):
        exact = np.array([t for t, k in run.sim_events if k == kind])
        assert len(exact) == len(idx), kind
        assert np.all((run.t[idx - 1] < exact) & (exact <= run.t[idx])), kind


def test_state_and_run_share_the_kinematics(runs) -> None:
    """State's scalar methods and Run's arrays: one set of formulas (model.kinematics),
    and both agree with the integrator's own body CG and velocity (physics.integrator)."""
    run, _ = runs
    m = run.scenario.sim.model
    x1, y1 = run.leg_cg(m)
    xc, yc = run.system_cg(m)
    for i in range(0, run.n, 97):
        st = State(**{k: float(getattr(run, k)[i]) for k in
                      ("x0", "y0", "theta1", "theta2", "w", "dx0", "dy0", "dtheta1",
                       "dtheta2", "dw")})
        # the same formula on a float and on an array: to the last bit or two
        assert st.hip() == pytest.approx((run.hip_x[i], run.hip_y[i]), rel=0, abs=1e-15)
        assert st.height() == pytest.approx(run.hip_y[i], rel=0, abs=1e-15)
        assert st.leg_cg(m) == pytest.approx((x1[i], y1[i]), rel=0, abs=1e-15)
        assert st.system_cg(m) == pytest.approx((xc[i], yc[i]), rel=0, abs=1e-14)
        # the integrator computes x2, y2, dx2, dy2 itself (numba): rounding of terms up
        # to ~7 (m, m/s)
        assert st.body_cg(m) == pytest.approx((run.x2[i], run.y2[i]), rel=0, abs=1e-14)
        assert st.body_velocity(m) == pytest.approx((run.dx2[i], run.dy2[i]), rel=0,
                                                    abs=1e-14)
        assert st.speed(m) == pytest.approx(run.speed[i], rel=0, abs=1e-14)


def test_foot_velocity_of_a_loaded_run_needs_the_model(runs) -> None:
    _, back = runs
    with pytest.raises(ValueError, match="ModelParams"):
        back.foot_velocity()
    with pytest.raises(ValueError, match="ModelParams"):
        runner.record_rows(back)


def test_ticks_slices_every_per_tick_array(runs) -> None:
    run, back = runs
    for r in (run, back):
        part = r.ticks(slice(100, 250))
        for name in TICK_FIELDS:
            full = getattr(r, name)
            if full is None:
                assert getattr(part, name) is None, name
            else:
                np.testing.assert_array_equal(getattr(part, name), full[100:250], err_msg=name)
        assert part.n == 150 and part.setpoints == [] and part.path is None


def test_fall_is_found_where_the_controller_latches_safe():
    """Fig. 6 with its printed K1 = 0.05 falls (README erratum): the run's fall is the first
    sample past the controller's limits, the tick its phase turns SAFE; fig5 does not fall."""
    import dataclasses

    from hopper_sim.model.conventions import ControllerPhase
    from hopper_sim.run import runner
    from hopper_sim.run.scenario import load
    sc = load("fig6", {"control.K1": 0.05})
    r = runner.run(sc)
    f = r.fall()
    assert f is not None
    safe = np.flatnonzero(r.phase == int(ControllerPhase.SAFE))
    assert len(safe) and safe[0] == f.index
    assert f.cause in ("theta2", "hip") and f.last_good_t < f.t
    assert "fell at t =" in f.describe()
    assert runner.run(dataclasses.replace(load("fig5"), duration=4.0)).fall() is None
