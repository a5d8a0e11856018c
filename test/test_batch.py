"""The batch engine (hopper_sim.run.batch) against the headless runner, bit for bit.

A batch point runs the same compiled functions as ``runner.run`` (integrator tick,
wire.row_sensed, the controller kernel) in the same order, and reduces the samples
the way metrics.hops / metrics.find_fall do (numpy's pairwise summation included),
so its hops, fall, setpoints and the sample rows at the hop events must be *equal*
to those of the full run, not close: no tolerance below.
"""
from __future__ import annotations

import numpy as np
import pytest

from hopper_sim.physics.sim import RECORD_COLUMNS, SimulationDiverged
from hopper_sim.run import batch, runner, sweep
from hopper_sim.run.batch import BatchError, _pairwise_sum, run_batch
from hopper_sim.run.metrics import hops_until
from hopper_sim.run.scenario import ScheduleEntry, load


def _short(name: str, duration: float, overrides: dict | None = None):
    sc = load(name, overrides)
    sc.duration = duration
    return sc


def _assert_point_is_the_run(sc, point) -> None:
    r = runner.run(sc)
    assert point.diverged is None
    assert point.hops == r.hops()                     # every field of every hop, exactly
    assert point.fall == r.fall()
    assert point.setpoints == r.setpoints
    assert point.t_end == r.t[-1]
    assert point.ticks == r.n
    # the states at the hop events: the full sample rows at touchdown and lift-off
    assert point.event_rows.shape == (len(r.hops()), 2, len(RECORD_COLUMNS))
    for h, rows in zip(r.hops(), point.event_rows):
        for k, t in enumerate((h.t_touchdown, h.t_liftoff)):
            i = int(np.flatnonzero(r.t == t)[0])
            expected = np.array([getattr(r, c)[i] for c in RECORD_COLUMNS], dtype=float)
            np.testing.assert_array_equal(rows[k], expected)


# Method 2 (fig10, fig11, fig12), Method 1 with gravity switched on mid-run (fig6: a model
# change in the schedule), position control (fig7), Method 3 (fig13), descent
# changes (fig5): every scenario kind of config/scenarios
CASES = [("fig10", 20.0, None), ("fig11", 20.0, None), ("fig6", 12.0, None),
         ("fig7", 20.0, None), ("fig13", 25.0, None), ("fig5", 50.0, None),
         ("fig2", 10.0, None), ("fig12", 12.0, None)]


@pytest.fixture(scope="module")
def batch_points():
    scs = [_short(*c) for c in CASES]
    return scs, run_batch(scs)


@pytest.mark.parametrize("case", range(len(CASES)), ids=[c[0] for c in CASES])
def test_batch_point_equals_the_headless_run_bit_for_bit(batch_points, case):
    scs, points = batch_points
    assert len(points[case].hops) >= 5
    _assert_point_is_the_run(scs[case], points[case])


def test_a_fall_is_the_runs_fall():
    # Fig. 13 with eq. (28) in Method 3 runs away and falls (issue 12, part 2)
    sc = _short("fig13", 30.0, {"control.method3_print": "compromise"})
    point = run_batch([sc])[0]
    assert point.fall is not None
    _assert_point_is_the_run(sc, point)


def test_hoppers_in_one_batch_do_not_interact():
    a = _short("fig10", 12.0, {"control.K1": 0.25})
    b = _short("fig13", 30.0, {"control.method3_print": "compromise"})   # falls
    c = _short("fig2", 10.0, {"integrator.max_energy": 150.0})            # diverges
    alone = run_batch([a])[0]
    for group in ([a, b, c], [c, b, a], [b, a]):
        together = run_batch(group)[group.index(a)]
        assert together.hops == alone.hops and together.fall == alone.fall
        assert together.setpoints == alone.setpoints and together.t_end == alone.t_end
        np.testing.assert_array_equal(together.event_rows, alone.event_rows)
    serial = run_batch([b, a], parallel=False)[1]
    assert serial.hops == alone.hops


def test_a_diverging_point_is_a_row_not_a_crash():
    # an energy bound below the hopping energy of Fig. 5's 2 m hip height (t = 15 s):
    # runner.run raises, the batch point says so, with the hops before it
    over = {"integrator.max_energy": 230.0}
    sc = _short("fig5", 20.0, over)
    with pytest.raises(SimulationDiverged) as exc:
        runner.run(sc)
    ok = _short("fig10", 5.0)
    bad, good = run_batch([sc, ok])
    dt = sc.sim.integrator.dt
    assert bad.diverged is not None and "energy" in bad.diverged
    # the failing tick is the one after the last good sample
    assert exc.value.t == pytest.approx(bad.t_end + dt, abs=1e-9)
    assert good.diverged is None and good.hops == runner.run(ok).hops()
    # what it computed before is the run up to its last good sample
    upto = _short("fig5", (bad.ticks) * dt, over)
    assert bad.ticks == round(upto.duration * upto.sim.integrator.rate_hz)
    assert len(bad.hops) >= 10 and bad.hops == runner.run(upto).hops()


def test_until_fall_ends_a_point_at_its_fall_with_the_runs_row():
    # Fig. 11 (speed steps at 5, 15 and 27 s): K1 0.1 falls at ~18 s, 0.35 at ~10 s,
    # 0.2 stays up; a fall before the hop buffer's first overflow (cap 3) runs again too
    scs = [load("fig11", {"control.K1": k}) for k in (0.1, 0.2, 0.35)]
    whole = run_batch(scs)
    ended = run_batch(scs, until_fall=True)
    assert [p.fall is not None for p in whole] == [True, False, True]
    assert any(t > p.fall.t for p in whole if p.fall for t, _, _ in p.setpoints)
    p0 = sweep.Point(0, "x", ())
    for w, e in zip(whole, ended):
        assert e.fall == w.fall and e.setpoints == w.setpoints     # later entries too
        assert e.diverged is None and w.diverged is None
        if w.fall is None:
            assert e.hops == w.hops and e.t_end == w.t_end and e.ticks == w.ticks
        else:
            # not a tick past the fall, and the gait before it to the bit
            assert e.t_end == w.fall.t and e.ticks == w.fall.index + 1 < w.ticks
            assert e.hops == hops_until(w.hops, w.fall.t) and len(e.hops) >= 10
        np.testing.assert_array_equal(e.event_rows, w.event_rows[:len(e.hops)])
        # the table's cells (repr: nan equals nan)
        assert [sweep.format_cell(v) for v in sweep.point_row(
            p0, e.hops, e.fall, e.setpoints, e.t_end, e.diverged).values()] == \
            [sweep.format_cell(v) for v in sweep.point_row(
                p0, w.hops, w.fall, w.setpoints, w.t_end, w.diverged).values()]
    again = batch._run(scs, True, 3, until_fall=True)
    assert [(p.hops, p.setpoints, p.ticks) for p in again] == \
        [(p.hops, p.setpoints, p.ticks) for p in ended]


def test_an_integrator_change_in_the_schedule_is_refused_before_running():
    sc = _short("fig10", 5.0)
    sc.schedule.append(ScheduleEntry(2.0, {"integrator.substeps": 4}))
    with pytest.raises(BatchError, match="integrator.substeps"):
        run_batch([_short("fig10", 5.0), sc])


def test_pairwise_sum_is_numpys_to_the_bit():
    rng = np.random.default_rng(7)
    for n in [*range(1, 300), 1000, 1025, 4097, 50001]:
        a = rng.normal(size=n + 3) * 10.0 ** rng.uniform(-3, 3)
        assert _pairwise_sum(a, 3, n) == np.add.reduce(a[3:]), n


def test_points_with_more_hops_than_the_buffer_run_again_exactly():
    # force the hop buffer to overflow (room for 3 hops): those points are run again
    # with room for every possible hop, and come out as a full run's
    a, b = _short("fig10", 8.0), _short("fig2", 6.0)
    few = batch._run([a, b], True, 3)
    for sc, point in zip((a, b), few):
        assert len(point.hops) > 3
        assert point.hops == runner.run(sc).hops()
